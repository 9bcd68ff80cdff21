//! One file per subcommand, each thin over the library: parse, call, print.

pub mod bench;
pub mod demo;
pub mod generate;
pub mod inspect;
pub mod score;
pub mod verify;
pub mod visualize;

/// Run `f` on a rayon pool of `jobs` threads (all cores when None).
pub fn with_jobs<T: Send>(
    jobs: Option<usize>,
    f: impl FnOnce() -> lidar_ood::Result<T> + Send,
) -> lidar_ood::Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| lidar_ood::Error::usage(format!("thread pool: {e}")))?;
    pool.install(f)
}

/// The paper's Table 5 for a generated dataset: objects per class, total, objects per scan.
pub fn stats_table(dataset: &std::path::Path) -> lidar_ood::Result<String> {
    let st = lidar_ood::dataset::DatasetJson::read(dataset)?.statistics;
    let mut s = String::new();
    let cells: Vec<String> = st
        .objects_per_class
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    for row in cells.chunks(8) {
        s += &format!("  {}\n", row.join(" | "));
    }
    s += &format!(
        "  total {} objects in {} scans ({} with objects), {:.3} objects/scan\n",
        st.objects, st.scans, st.scans_with_objects, st.objects_per_scan
    );
    Ok(s)
}
