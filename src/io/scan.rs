//! SemanticKITTI `velodyne/*.bin` (float32 x, y, z, intensity), `labels/*.label` (uint32:
//! semantic in the lower 16 bits, instance in the upper 16) and nuScenes `*.pcd.bin` sweeps
//! (float32 x, y, z, intensity, ring).

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::mapped::Mapped;

/// One LiDAR return as stored in a SemanticKITTI scan: x, y, z (m), intensity.
pub type Point = [f32; 4];

/// A scan's record, as its errors name it.
const SCAN_RECORD: &str = "point (x, y, z, intensity)";

/// One return of a raw nuScenes sweep: x, y, z, intensity, ring index.
pub type SweepPoint = [f32; 5];

/// The first point with a NaN or infinite value, if any (every reader and writer refuses it).
/// Blocks of points are checked without a branch per value (all exponent bits set is NaN or
/// infinity), and only a block that has one is searched.
pub fn first_non_finite<const N: usize>(points: &[[f32; N]]) -> Option<usize> {
    const BLOCK: usize = 64;
    let bad = |v: &f32| v.to_bits() & 0x7F80_0000 == 0x7F80_0000;
    points.chunks(BLOCK).enumerate().find_map(|(b, block)| {
        let any = block.iter().flatten().fold(false, |a, v| a | bad(v));
        any.then(|| b * BLOCK + block.iter().position(|p| p.iter().any(bad)).unwrap_or(0))
    })
}

/// A SemanticKITTI label word.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(transparent)]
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

/// Read a file of fixed-size records straight into a typed buffer, reused from file to file
/// (no allocation once it is large enough, no zeroing but for growth). A size that is not a
/// whole number of records is reported as `Err(size)`.
fn read_pod_into<T: bytemuck::Pod>(
    path: &Path,
    out: &mut Vec<T>,
) -> Result<std::result::Result<(), usize>> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = f.metadata().map_err(|e| Error::io(path, e))?.len() as usize;
    let record = std::mem::size_of::<T>();
    if !size.is_multiple_of(record) {
        return Ok(Err(size));
    }
    out.resize(size / record, T::zeroed());
    f.read_exact(bytemuck::cast_slice_mut(out))
        .map_err(|e| Error::io(path, e))?;
    // A file that grew while we read it is not the file we sized.
    let mut probe = [0u8; 1];
    if f.read(&mut probe).map_err(|e| Error::io(path, e))? != 0 {
        return Err(Error::invalid(path, "file changed while being read"));
    }
    Ok(Ok(()))
}

fn read_records<const N: usize>(path: &Path, what: &str) -> Result<Vec<[f32; N]>>
where
    [f32; N]: bytemuck::Pod,
{
    let mut out = Vec::new();
    read_records_into(path, what, &mut out)?;
    Ok(out)
}

fn read_records_into<const N: usize>(path: &Path, what: &str, out: &mut Vec<[f32; N]>) -> Result<()>
where
    [f32; N]: bytemuck::Pod,
{
    if let Err(size) = read_pod_into(path, out)? {
        return Err(not_whole_points::<N>(path, what, size));
    }
    check_points(path, what, out)
}

fn not_whole_points<const N: usize>(path: &Path, what: &str, size: usize) -> Error {
    let record = 4 * N;
    Error::invalid(
        path,
        format!("size {size} bytes is not a multiple of the {record}-byte {what} record (truncated file?)"),
    )
}

/// The checks on the points of a file, read or mapped: at least one, all finite.
fn check_points<const N: usize>(path: &Path, what: &str, points: &[[f32; N]]) -> Result<()> {
    if points.is_empty() {
        return Err(Error::invalid(path, format!("empty {what} file (0 bytes)")));
    }
    if let Some(i) = first_non_finite(points) {
        return Err(Error::invalid(
            path,
            format!("point {i} has a non-finite value {:?}", points[i]),
        ));
    }
    Ok(())
}

/// Read a SemanticKITTI-format scan.
pub fn read_scan(path: &Path) -> Result<Vec<Point>> {
    read_records::<4>(path, SCAN_RECORD)
}

/// Read a raw nuScenes `LIDAR_TOP/*.pcd.bin` sweep (5 floats per point; the fifth is the ring).
pub fn read_nuscenes_sweep(path: &Path) -> Result<Vec<SweepPoint>> {
    read_records::<5>(path, "nuScenes point (x, y, z, intensity, ring)")
}

/// Read a `.label` file.
pub fn read_labels(path: &Path) -> Result<Vec<Label>> {
    let mut out = Vec::new();
    read_labels_into(path, &mut out)?;
    Ok(out)
}

fn read_labels_into(path: &Path, out: &mut Vec<Label>) -> Result<()> {
    if let Err(size) = read_pod_into::<Label>(path, out)? {
        return Err(not_whole_labels(path, size));
    }
    check_labels(path, out)
}

fn not_whole_labels(path: &Path, size: usize) -> Error {
    Error::invalid(
        path,
        format!("size {size} bytes is not a multiple of 4 (uint32 labels; truncated file?)"),
    )
}

/// The check on the words of a label file, read or mapped: at least one.
fn check_labels(path: &Path, labels: &[Label]) -> Result<()> {
    if labels.is_empty() {
        return Err(Error::invalid(path, "empty label file (0 bytes)"));
    }
    Ok(())
}

/// Read a label-format file that must hold one entry per point of `scan` (`what` names it in
/// the error: "labels", "instance labels", "semantic predictions").
pub fn read_labels_for(path: &Path, what: &str, scan: &Path, points: usize) -> Result<Vec<Label>> {
    let mut out = Vec::new();
    read_labels_for_into(path, what, scan, points, &mut out)?;
    Ok(out)
}

fn read_labels_for_into(
    path: &Path,
    what: &str,
    scan: &Path,
    points: usize,
    out: &mut Vec<Label>,
) -> Result<()> {
    read_labels_into(path, out)?;
    check_label_count(path, what, scan, out.len(), points)
}

fn check_label_count(
    path: &Path,
    what: &str,
    scan: &Path,
    labels: usize,
    points: usize,
) -> Result<()> {
    if labels != points {
        return Err(Error::invalid(
            path,
            format!(
                "{labels} {what} but the scan {} has {points} points",
                scan.display()
            ),
        ));
    }
    Ok(())
}

/// Read a scan and its labels, checking that they describe the same points.
pub fn read_labeled_scan(scan: &Path, labels: &Path) -> Result<(Vec<Point>, Vec<Label>)> {
    let (mut points, mut l) = (Vec::new(), Vec::new());
    read_labeled_scan_into(scan, labels, &mut points, &mut l)?;
    Ok((points, l))
}

/// As `read_labeled_scan`, into buffers reused from scan to scan.
pub fn read_labeled_scan_into(
    scan: &Path,
    labels: &Path,
    points: &mut Vec<Point>,
    label_buf: &mut Vec<Label>,
) -> Result<()> {
    read_records_into(scan, SCAN_RECORD, points)?;
    read_labels_for_into(labels, "labels", scan, points.len(), label_buf)
}

/// As `read_labeled_scan`, read in place (mapped, no copy), with the same checks.
pub fn map_labeled_scan(scan: &Path, labels: &Path) -> Result<(Mapped<Point>, Mapped<Label>)> {
    let points = Mapped::<Point>::open(scan)?
        .map_err(|size| not_whole_points::<4>(scan, SCAN_RECORD, size))?;
    check_points(scan, SCAN_RECORD, &points)?;
    let l = Mapped::<Label>::open(labels)?.map_err(|size| not_whole_labels(labels, size))?;
    check_labels(labels, &l)?;
    check_label_count(labels, "labels", scan, l.len(), points.len())?;
    Ok((points, l))
}

// The file formats are little-endian; on such hosts the in-memory layout is the file layout.
#[cfg(not(target_endian = "little"))]
compile_error!(
    "lidar-ood reads and writes little-endian files by viewing memory; port scan.rs first"
);

/// The bytes of a scan as written to disk (a view, no copy).
pub fn scan_bytes(points: &[Point]) -> &[u8] {
    bytemuck::cast_slice(points)
}

/// The bytes of a label file as written to disk (a view, no copy).
pub fn label_bytes(labels: &[Label]) -> &[u8] {
    bytemuck::cast_slice(labels)
}

/// Write a scan atomically. Refuses non-finite coordinates (they would poison every reader).
pub fn write_scan(path: &Path, points: &[Point]) -> Result<()> {
    if let Some(i) = first_non_finite(points) {
        return Err(Error::invalid(
            path,
            format!(
                "refusing to write point {i} with a non-finite value {:?}",
                points[i]
            ),
        ));
    }
    write_atomic(path, |w: &mut dyn Write| w.write_all(scan_bytes(points)))
}

/// Write labels atomically.
pub fn write_labels(path: &Path, labels: &[Label]) -> Result<()> {
    write_atomic(path, |w: &mut dyn Write| w.write_all(label_bytes(labels)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_non_finite_finds_the_first_nan_or_infinity_anywhere() {
        let finite = [
            0.0,
            -0.0,
            1.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
        ];
        let clean: Vec<Point> = (0..300).map(|i| [finite[i % 8], 1.0, -2.0, 0.5]).collect();
        assert_eq!(first_non_finite(&clean), None);
        for bad in [f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, 1, 62, 63, 64, 65, 127, 128, 255, 299] {
                for coord in 0..4 {
                    let mut p = clean.clone();
                    p[at][coord] = bad;
                    p[299.min(at + 7)][3] = bad; // a later one does not hide the first
                    let want = p.iter().position(|q| q.iter().any(|v| !v.is_finite()));
                    assert_eq!(first_non_finite(&p), want, "{bad} at {at}.{coord}");
                }
            }
        }
        // nuScenes records (5 floats) and single values (scores), each across blocks.
        let sweep: Vec<[f32; 5]> = (0..300)
            .map(|i| [finite[i % 8], 1.0, -2.0, 0.5, 3.0])
            .collect();
        assert_eq!(first_non_finite(&sweep), None);
        for at in [0, 50, 51, 52, 102, 103, 299] {
            for coord in 0..5 {
                let mut p = sweep.clone();
                p[at][coord] = f32::NAN;
                assert_eq!(first_non_finite(&p), Some(at), "sweep {at}.{coord}");
            }
        }
        let scores: Vec<[f32; 1]> = (0..1000).map(|i| [finite[i % 8]]).collect();
        for at in [0, 255, 256, 257, 511, 999] {
            let mut v = scores.clone();
            v[at][0] = f32::NEG_INFINITY;
            assert_eq!(first_non_finite(&v), Some(at), "score {at}");
        }
    }

    #[test]
    fn label_packs_semantic_low_instance_high() {
        let l = Label::new(40, 7);
        assert_eq!(l.0, (7 << 16) | 40);
        assert_eq!((l.semantic(), l.instance()), (40, 7));
    }
}
