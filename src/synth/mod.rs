//! Built-in synthetic stand-ins for the base datasets and ModelNet40 (demo, tests, benchmarks).

pub mod geometry;
pub mod meshes;
pub mod scene;
pub mod sensor;

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sha2::{Digest, Sha256};

use crate::error::Result;
use crate::io::{write_labels, write_scan, Label, Point};
use crate::manifest::BaseLayout;

pub use sensor::{Imperfections, SensorProfile};

/// A random stream keyed by the SHA-256 of `parts`, in order: portable and independent of
/// everything else drawn.
pub(crate) fn keyed_stream(parts: &[&[u8]]) -> ChaCha8Rng {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p);
    }
    ChaCha8Rng::from_seed(h.finalize().into())
}

fn stream(seed: u64, what: &str, index: usize) -> ChaCha8Rng {
    keyed_stream(&[
        b"lidar-ood/synth/v1",
        &seed.to_le_bytes(),
        what.as_bytes(),
        &(index as u64).to_le_bytes(),
    ])
}

/// One synthetic scan (scene `index` of the seed), scanned with `profile`.
pub fn synthetic_scan(
    profile: &SensorProfile,
    seed: u64,
    index: usize,
) -> Result<(Vec<Point>, Vec<Label>)> {
    let (points, labels, _) = synthetic_scan_grid(profile, seed, index)?;
    Ok((points, labels))
}

/// [`synthetic_scan`] with its tag grid as SemanticPOSS stores it: one byte per cell of the
/// lasers × azimuth steps image, row-major, 1 where the cell holds a point (the points are the
/// set cells' points, in that order).
pub fn synthetic_scan_grid(
    profile: &SensorProfile,
    seed: u64,
    index: usize,
) -> Result<(Vec<Point>, Vec<Label>, Vec<u8>)> {
    let mut rng = stream(seed, &profile.sequence, index);
    let scene = scene::street(&mut rng, profile.mount_height_m);
    let (points, labels, cells) = sensor::scan(profile, &scene, &mut rng)?;
    let mut tag = vec![0u8; profile.lasers().len() * profile.azimuth_steps];
    for c in cells {
        tag[c as usize] = 1;
    }
    Ok((points, labels, tag))
}

/// Write `scans` synthetic scans in the profile's on-disk layout under `root`.
pub fn write_base_dataset(
    root: &Path,
    profile: &SensorProfile,
    scans: usize,
    seed: u64,
) -> Result<PathBuf> {
    // nuscenes2kitti writes one folder per scene at the top; the others use sequences/.
    let seq_dir = match profile.layout {
        BaseLayout::SceneFolders => root.join(&profile.sequence),
        _ => root.join("sequences").join(&profile.sequence),
    };
    (0..scans).into_par_iter().try_for_each(|i| {
        let (points, labels, tag) = synthetic_scan_grid(profile, seed, i)?;
        let id = format!("{i:06}");
        write_scan(&seq_dir.join("velodyne").join(format!("{id}.bin")), &points)?;
        write_labels(&seq_dir.join("labels").join(format!("{id}.label")), &labels)?;
        if profile.layout == BaseLayout::Semanticposs {
            // POSS ships a tag file per scan: its 40 x 1800 grid, where the points came from.
            crate::io::write_atomic_bytes(&seq_dir.join("tag").join(format!("{id}.tag")), &tag)?;
        }
        Ok(())
    })?;
    Ok(root.to_path_buf())
}
