//! The record of a finished scan under `.lidar-ood/records/` (§6): its insertion line and the
//! hashes of its two files. The record types of `insertions.jsonl` itself are the on-disk
//! contract's (`crate::dataset`).

use serde::{Deserialize, Serialize};

pub use crate::dataset::{FailureRecord, ObjectRecord, PoseRecord, Rejection};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScanRecord {
    pub sequence: String,
    pub id: String,
    pub base_points: usize,
    pub points: usize,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
    /// The resolution object intensities were written at (§5), for a scan that drew objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intensity_resolution: Option<String>,
    /// sha256 of the written scan and label files (for SHA256SUMS without re-reading them).
    pub scan_sha256: String,
    pub label_sha256: String,
}

impl ScanRecord {
    /// The line of `insertions.jsonl` for this scan (the file hashes live in SHA256SUMS).
    pub fn insertion_line(&self) -> crate::dataset::InsertionLine {
        crate::dataset::InsertionLine {
            scan: format!("{}/{}", self.sequence, self.id),
            base_points: self.base_points,
            points: self.points,
            objects: self.objects.clone(),
            failures: self.failures.clone(),
        }
    }
}
