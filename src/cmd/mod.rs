//! One file per subcommand, each thin over the library: parse, call, print.

pub mod generate;
pub mod inspect;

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
