//! What `insertions.jsonl` says about each scan (PROTOCOL.md section 6).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PoseRecord {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ObjectRecord {
    pub class: String,
    pub model: String,
    pub model_sha256: String,
    pub instance: u16,
    pub pose: PoseRecord,
    /// Largest bounding-box extent after scaling (m).
    pub size_m: f64,
    /// Metres per model unit.
    pub scale: f64,
    /// Footprint half extents and height (m), in the object's frame.
    pub half_extent_m: [f64; 2],
    pub height_m: f64,
    /// Fitted ground plane z = a x + b y + c.
    pub ground: [f64; 3],
    pub points: usize,
    pub removed_scan_points: usize,
    pub attempts: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FailureRecord {
    pub class: String,
    pub model: String,
    pub reason: String,
    pub attempts: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ScanRecord {
    pub sequence: String,
    pub id: String,
    pub base_points: usize,
    pub points: usize,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
    /// sha256 of the written scan and label files (for SHA256SUMS without re-reading them).
    pub scan_sha256: String,
    pub label_sha256: String,
}
