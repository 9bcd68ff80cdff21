//! One file per subcommand, each thin over the library: parse, call, print.

pub mod bench;
pub mod demo;
pub mod generate;
pub mod inspect;
pub mod score;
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
    let p = dataset.join("dataset.json");
    let text = std::fs::read_to_string(&p).map_err(|e| lidar_ood::Error::io(&p, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| lidar_ood::Error::invalid(&p, e.to_string()))?;
    let st = &v["statistics"];
    let mut s = String::new();
    if let Some(classes) = st["objects_per_class"].as_object() {
        let cells: Vec<String> = classes.iter().map(|(k, n)| format!("{k} {n}")).collect();
        for row in cells.chunks(8) {
            s += &format!("  {}\n", row.join(" | "));
        }
    }
    s += &format!(
        "  total {} objects in {} scans ({} with objects), {:.3} objects/scan\n",
        st["objects"],
        st["scans"],
        st["scans_with_objects"],
        st["objects_per_scan"].as_f64().unwrap_or(0.0)
    );
    Ok(s)
}
