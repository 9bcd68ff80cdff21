//! A base dataset of real scans, for the tests and for `examples/score_floor.rs` (which takes
//! this file in by path): nothing of the test harness in here.

use std::path::{Path, PathBuf};

/// A base of `n` scans under `root/base`, in `sequence`, cycling the two labelled real
/// SemanticKITTI scans of `real`, each copy under its own id (so with its own draws).
pub fn cycled_real_base(
    real: &Path,
    root: &Path,
    sequence: &str,
    n: usize,
) -> std::io::Result<PathBuf> {
    let from = real.join("semantickitti/sequences/00");
    let base = root.join("base");
    for (sub, ext) in [("velodyne", "bin"), ("labels", "label")] {
        let dir = base.join("sequences").join(sequence).join(sub);
        std::fs::create_dir_all(&dir)?;
        for i in 0..n {
            let name = |k: usize| format!("{k:06}.{ext}");
            std::fs::copy(from.join(sub).join(name(i % 2)), dir.join(name(i)))?;
        }
    }
    Ok(base)
}
