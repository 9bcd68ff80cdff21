//! SemanticKITTI `velodyne/*.bin` (float32 x, y, z, intensity), `labels/*.label` (uint32:
//! semantic in the lower 16 bits, instance in the upper 16) and nuScenes `*.pcd.bin` sweeps
//! (float32 x, y, z, intensity, ring).

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

/// One LiDAR return as stored in a SemanticKITTI scan: x, y, z (m), intensity.
pub type Point = [f32; 4];
/// One return of a raw nuScenes sweep: x, y, z, intensity, ring index.
pub type SweepPoint = [f32; 5];

/// A SemanticKITTI label word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Label(pub u32);

impl Label {
    pub fn new(semantic: u16, instance: u16) -> Self {
        Label(((instance as u32) << 16) | semantic as u32)
    }
    pub fn semantic(self) -> u16 {
        (self.0 & 0xFFFF) as u16
    }
    pub fn instance(self) -> u16 {
        (self.0 >> 16) as u16
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

fn read_records<const N: usize>(path: &Path, what: &str) -> Result<Vec<[f32; N]>> {
    let bytes = read_file(path)?;
    let record = 4 * N;
    if bytes.is_empty() {
        return Err(Error::invalid(path, format!("empty {what} file (0 bytes)")));
    }
    if bytes.len() % record != 0 {
        return Err(Error::invalid(
            path,
            format!(
                "size {} bytes is not a multiple of the {record}-byte {what} record (truncated file?)",
                bytes.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(bytes.len() / record);
    for (i, chunk) in bytes.chunks_exact(record).enumerate() {
        let mut p = [0f32; N];
        for (k, v) in p.iter_mut().enumerate() {
            *v = f32::from_le_bytes(chunk[4 * k..4 * k + 4].try_into().unwrap());
        }
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(
                path,
                format!("point {i} has a non-finite value {p:?}"),
            ));
        }
        out.push(p);
    }
    Ok(out)
}

/// Read a SemanticKITTI-format scan.
pub fn read_scan(path: &Path) -> Result<Vec<Point>> {
    read_records::<4>(path, "point (x, y, z, intensity)")
}

/// Read a raw nuScenes `LIDAR_TOP/*.pcd.bin` sweep (5 floats per point; the fifth is the ring).
pub fn read_nuscenes_sweep(path: &Path) -> Result<Vec<SweepPoint>> {
    read_records::<5>(path, "nuScenes point (x, y, z, intensity, ring)")
}

/// Read a `.label` file.
pub fn read_labels(path: &Path) -> Result<Vec<Label>> {
    let bytes = read_file(path)?;
    if bytes.is_empty() {
        return Err(Error::invalid(path, "empty label file (0 bytes)"));
    }
    if bytes.len() % 4 != 0 {
        return Err(Error::invalid(
            path,
            format!(
                "size {} bytes is not a multiple of 4 (uint32 labels; truncated file?)",
                bytes.len()
            ),
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| Label(u32::from_le_bytes(c.try_into().unwrap())))
        .collect())
}

/// Read a scan and its labels, checking that they describe the same points.
pub fn read_labeled_scan(scan: &Path, labels: &Path) -> Result<(Vec<Point>, Vec<Label>)> {
    let points = read_scan(scan)?;
    let labels_v = read_labels(labels)?;
    if points.len() != labels_v.len() {
        return Err(Error::invalid(
            labels,
            format!(
                "{} labels but the scan {} has {} points",
                labels_v.len(),
                scan.display(),
                points.len()
            ),
        ));
    }
    Ok((points, labels_v))
}

pub fn scan_bytes(points: &[Point]) -> Vec<u8> {
    let mut out = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

pub fn label_bytes(labels: &[Label]) -> Vec<u8> {
    let mut out = Vec::with_capacity(labels.len() * 4);
    for l in labels {
        out.extend_from_slice(&l.0.to_le_bytes());
    }
    out
}

/// Write a scan atomically. Refuses non-finite coordinates (they would poison every reader).
pub fn write_scan(path: &Path, points: &[Point]) -> Result<()> {
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(
            path,
            format!(
                "refusing to write point {i} with a non-finite value {:?}",
                points[i]
            ),
        ));
    }
    let bytes = scan_bytes(points);
    write_atomic(path, |w: &mut dyn Write| w.write_all(&bytes))
}

/// Write labels atomically.
pub fn write_labels(path: &Path, labels: &[Label]) -> Result<()> {
    let bytes = label_bytes(labels);
    write_atomic(path, |w: &mut dyn Write| w.write_all(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_packs_semantic_low_instance_high() {
        let l = Label::new(40, 7);
        assert_eq!(l.0, (7 << 16) | 40);
        assert_eq!((l.semantic(), l.instance()), (40, 7));
    }
}
