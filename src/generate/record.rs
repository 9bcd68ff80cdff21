//! What `insertions.jsonl` says about each scan (PROTOCOL.md section 6).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseRecord {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct FailureRecord {
    pub class: String,
    pub model: String,
    /// The reason of the last attempt.
    pub reason: Rejection,
    /// Attempts made (fewer than the manifest's limit when no attempt could succeed).
    pub attempts: usize,
}

/// Why a placement attempt failed, as `insertions.jsonl` spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rejection {
    NoAllowedSurface,
    OutsideRadius,
    TooFewSupportPoints,
    TooSteep,
    Collision,
    OverlapsObject,
    TooFewVisiblePoints,
    OccludesObject,
}

impl Rejection {
    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::NoAllowedSurface => "no-allowed-surface",
            Rejection::OutsideRadius => "outside-radius",
            Rejection::TooFewSupportPoints => "too-few-support-points",
            Rejection::TooSteep => "too-steep",
            Rejection::Collision => "collision",
            Rejection::OverlapsObject => "overlaps-object",
            Rejection::TooFewVisiblePoints => "too-few-visible-points",
            Rejection::OccludesObject => "occludes-object",
        }
    }
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_serialise_as_their_names() {
        use Rejection::*;
        for r in [
            NoAllowedSurface,
            OutsideRadius,
            TooFewSupportPoints,
            TooSteep,
            Collision,
            OverlapsObject,
            TooFewVisiblePoints,
            OccludesObject,
        ] {
            let json = serde_json::to_string(&r).unwrap();
            assert_eq!(json, format!("\"{}\"", r.as_str()));
            assert_eq!(serde_json::from_str::<Rejection>(&json).unwrap(), r);
        }
        assert!(serde_json::from_str::<Rejection>("\"bogus\"").is_err());
    }
}
