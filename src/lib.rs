//! lidar-ood: regenerate, score and visualize 3D LiDAR anomaly segmentation benchmarks.
//!
//! What it implements is `PROTOCOL.md` (the code cites its sections as §N); dataset differences
//! live in `manifests/`.

pub mod audit;
pub mod baselines;
pub mod dataset;
pub mod effects;
pub mod error;
pub mod fidelity;
pub mod generate;
pub mod inspect;
pub mod intensity;
pub mod io;
pub mod layout;
pub mod manifest;
pub mod math;
pub mod mesh;
pub mod modelnet;
pub mod real_objects;
pub mod rings;
pub mod score;
pub mod stats;
pub mod synth;
pub mod verify;
#[cfg(feature = "rerun")]
pub mod viz;

pub use error::{Error, Result};

/// Run `f` on a rayon pool of `threads` threads (all cores when None). Outputs never depend on
/// the count (§7).
pub fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> Result<T> + Send,
) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::usage(format!("thread pool: {e}")))?;
    pool.install(f)
}
