//! The on-disk contract of a generated dataset: `dataset.json`, `insertions.jsonl` and the
//! run identity `.lidar-ood/run.json`. Every reader and writer of those files (generate, score,
//! visualize, verify, the tests) goes through these types, and a record that does not fit them
//! is an error naming the file and the line, never a default.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::effects::SensorEffects;
use crate::error::{Error, Result};
use crate::manifest::{LabelTable, Manifest, ManifestFile, SamplingMode};

pub const DATASET_JSON: &str = "dataset.json";
pub const INSERTIONS: &str = "insertions.jsonl";
pub const SHA256SUMS: &str = "SHA256SUMS";
/// Where a run keeps its own state (identity, per-scan records) inside the output folder.
pub const STATE_DIR: &str = ".lidar-ood";

/// The JSON file at `p` as a `T`, None if there is no file; a file that does not fit is an
/// error naming it (`what` says what it should have been).
fn read_json_if_present<T: serde::de::DeserializeOwned>(p: &Path, what: &str) -> Result<Option<T>> {
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| Error::invalid(p, format!("{what}: {e}")))
}

/// What a dataset is: everything its bytes depend on besides the input files. Recorded in
/// `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetIdentity {
    pub tool: String,
    pub version: String,
    pub dataset: String,
    /// sha256 over the manifest text and every table it uses.
    pub manifest_sha256: String,
    pub split: String,
    pub seed: u64,
    pub sampling: SamplingMode,
    /// `--sensor-effects` (absent: none, the paper's; so older datasets read the same).
    #[serde(default, skip_serializing_if = "SensorEffects::is_none")]
    pub sensor_effects: SensorEffects,
    /// The sequences the run covers (the manifest's list, or `--sequences`).
    pub sequences: Vec<String>,
    /// `--limit`: only the first N scans of the list.
    pub limit: Option<usize>,
}

/// What makes two runs the same run: a folder is only ever resumed by a run with the same
/// identity, so its scans can never come from two different configurations. The shard count
/// is part of it (every shard of a run shares the folder) but not of the dataset's bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunIdentity {
    pub identity: DatasetIdentity,
    /// The N of `--shard K/N` (1 without sharding).
    pub shards: usize,
    /// The source the generating build was made from ([`SOURCE_SHA256`]): a folder begun by
    /// one build is not resumed by another, whose scans could differ though its version is the
    /// same. Not in `dataset.json`, whose bytes stay those of the dataset. Absent (an older
    /// tool's folder): empty, so it differs from every build's.
    #[serde(default)]
    pub source_sha256: String,
}

/// SHA-256 of this build's source (`src/`, `manifests/`, `reflectivity.toml`, `Cargo.toml`,
/// `Cargo.lock`; `build.rs`).
pub const SOURCE_SHA256: &str = env!("LIDAR_OOD_SOURCE_SHA256");

impl RunIdentity {
    pub fn path(out: &Path) -> PathBuf {
        out.join(STATE_DIR).join("run.json")
    }

    /// The identity recorded in `out`, if the folder has one.
    pub fn read(out: &Path) -> Result<Option<RunIdentity>> {
        read_json_if_present(&Self::path(out), "corrupt run identity")
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("serialises") + "\n"
    }

    /// Each field that differs, as "field: folder value in the folder, this run value".
    pub fn differences(&self, this_run: &RunIdentity) -> Vec<String> {
        let fields = |r: &RunIdentity| {
            let mut v = serde_json::to_value(&r.identity).expect("serialises");
            let m = v.as_object_mut().expect("struct");
            m.insert("shards".into(), r.shards.into());
            m.insert("source_sha256".into(), r.source_sha256.clone().into());
            // A field left out at its default is that default.
            m.entry("sensor_effects").or_insert("none".into());
            m.clone()
        };
        let (a, b) = (fields(self), fields(this_run));
        a.iter()
            .filter(|(k, v)| b.get(*k) != Some(v))
            .map(|(k, v)| {
                let theirs = b.get(k).map_or("nothing".to_string(), |t| t.to_string());
                format!("{k}: {v} in the folder, {theirs} in this run")
            })
            .collect()
    }
}

/// The tables a manifest used, verbatim, so the dataset can be scored, viewed and re-generated
/// without the files it was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedTables {
    pub label_table: String,
    pub class_table: String,
    pub reflectivity: String,
}

/// The paper's Table 5 for this dataset, and the failures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Statistics {
    pub scans: usize,
    pub scans_with_objects: usize,
    pub objects: usize,
    pub objects_per_scan: f64,
    pub objects_per_class: BTreeMap<String, usize>,
    pub failures: usize,
    pub failures_by_reason: BTreeMap<String, usize>,
    pub points_per_object_median: Option<usize>,
    /// Scans that drew objects, by the resolution of their intensities the objects were
    /// written at (§5: `1/100` for SemanticKITTI, `1` for 0-255 sensors, `continuous`).
    #[serde(default)]
    pub intensity_resolution: BTreeMap<String, usize>,
}

/// `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetJson {
    pub identity: DatasetIdentity,
    pub anomaly_label: u16,
    /// The manifest text as read.
    pub manifest: String,
    pub tables: RecordedTables,
    pub statistics: Statistics,
}

impl DatasetJson {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join(DATASET_JSON)
    }

    /// `dataset.json` of `dir`, or None when the folder has none (not a generated dataset).
    pub fn read_if_present(dir: &Path) -> Result<Option<DatasetJson>> {
        read_json_if_present(&Self::path(dir), "not a lidar-ood dataset.json")
    }

    pub fn read(dir: &Path) -> Result<DatasetJson> {
        Self::read_if_present(dir)?
            .ok_or_else(|| Error::invalid(Self::path(dir), "missing: not a generated dataset"))
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("serialises") + "\n"
    }

    pub fn labels(&self, dir: &Path) -> Result<LabelTable> {
        toml::from_str(&self.tables.label_table)
            .map_err(|e| Error::invalid(Self::path(dir), format!("label table: {e}")))
    }

    pub fn manifest_file(&self, dir: &Path) -> Result<ManifestFile> {
        toml::from_str(&self.manifest)
            .map_err(|e| Error::invalid(Self::path(dir), format!("manifest: {e}")))
    }

    /// The manifest the dataset was generated with, rebuilt from the recorded texts; its hash
    /// must be the recorded one.
    pub fn manifest(&self, dir: &Path) -> Result<Manifest> {
        let m = Manifest::from_texts(
            &self.manifest,
            &self.tables.label_table,
            &self.tables.class_table,
            &self.tables.reflectivity,
            &Self::path(dir),
        )?;
        if m.sha256 != self.identity.manifest_sha256 {
            return Err(Error::invalid(
                Self::path(dir),
                format!(
                    "the recorded manifest and tables hash to {}, but the run identity says {}",
                    m.sha256, self.identity.manifest_sha256
                ),
            ));
        }
        Ok(m)
    }
}

/// One line of `insertions.jsonl`: what was done to one scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertionLine {
    /// `<sequence>/<id>`.
    pub scan: String,
    pub base_points: usize,
    pub points: usize,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
}

impl InsertionLine {
    /// (sequence, id) of the scan.
    pub fn sequence_and_id(&self) -> (&str, &str) {
        self.scan.split_once('/').unwrap_or(("", &self.scan))
    }
}

/// Every line of `insertions.jsonl` in `dir`; a line that is not a record is an error naming
/// the file and the line.
pub fn read_insertions(dir: &Path) -> Result<Vec<InsertionLine>> {
    let p = dir.join(INSERTIONS);
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            let line: InsertionLine = serde_json::from_str(l)
                .map_err(|e| Error::invalid(&p, format!("line {}: {e}", i + 1)))?;
            if !line.scan.contains('/') {
                return Err(Error::invalid(
                    &p,
                    format!(
                        "line {}: scan {:?} is not <sequence>/<id>",
                        i + 1,
                        line.scan
                    ),
                ));
            }
            Ok(line)
        })
        .collect()
}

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
    /// Every reason, in declaration order.
    pub const ALL: [Rejection; 8] = [
        Rejection::NoAllowedSurface,
        Rejection::OutsideRadius,
        Rejection::TooFewSupportPoints,
        Rejection::TooSteep,
        Rejection::Collision,
        Rejection::OverlapsObject,
        Rejection::TooFewVisiblePoints,
        Rejection::OccludesObject,
    ];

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

#[cfg(test)]
mod record_tests {
    use super::*;

    #[test]
    fn reasons_serialise_as_their_names() {
        for r in Rejection::ALL {
            let json = serde_json::to_string(&r).unwrap();
            assert_eq!(json, format!("\"{}\"", r.as_str()));
            assert_eq!(serde_json::from_str::<Rejection>(&json).unwrap(), r);
        }
        assert!(serde_json::from_str::<Rejection>("\"bogus\"").is_err());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity() -> DatasetIdentity {
        DatasetIdentity {
            tool: "lidar-ood".into(),
            version: "0.1.0".into(),
            dataset: "SemanticKITTI-OoD".into(),
            manifest_sha256: "ab".into(),
            split: "single".into(),
            seed: 1,
            sampling: SamplingMode::RangeImage,
            sensor_effects: SensorEffects::None,
            sequences: vec!["08".into()],
            limit: None,
        }
    }

    #[test]
    fn differences_name_each_field() {
        let a = RunIdentity {
            identity: identity(),
            shards: 1,
            source_sha256: "ab12".into(),
        };
        assert!(a.differences(&a).is_empty());
        let b = RunIdentity {
            identity: DatasetIdentity {
                split: "multi".into(),
                seed: 2,
                ..identity()
            },
            shards: 3,
            source_sha256: "cd34".into(),
        };
        let d = a.differences(&b);
        assert_eq!(d.len(), 4, "{d:?}");
        assert!(d
            .iter()
            .any(|l| l == "source_sha256: \"ab12\" in the folder, \"cd34\" in this run"));
        assert!(d
            .iter()
            .any(|l| l.starts_with("shards: 1 in the folder, 3 in this run")));
        assert!(d
            .iter()
            .any(|l| l.starts_with("seed: 1 in the folder, 2 in this run")));
        assert!(d.iter().any(|l| l.starts_with("split:")));
    }

    #[test]
    fn corrupt_or_unknown_lines_are_errors_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let good = r#"{"scan":"08/000000","base_points":3,"points":3,"objects":[],"failures":[]}"#;
        for (bad, what) in [
            ("{\"scan\":\"08/000001\"", "truncated"),
            (
                r#"{"scan":"08/000001","base_points":3,"points":3,"objects":[],"failures":[],"x":1}"#,
                "unknown field",
            ),
            (
                r#"{"scan":"08/000001","base_points":3,"points":3,"objects":[],"failures":[{"class":"bed","model":"m","reason":"bogus","attempts":1}]}"#,
                "unknown reason",
            ),
        ] {
            std::fs::write(dir.path().join(INSERTIONS), format!("{good}\n{bad}\n")).unwrap();
            let e = read_insertions(dir.path()).unwrap_err().to_string();
            assert!(
                e.contains("insertions.jsonl") && e.contains("line 2"),
                "{what}: {e}"
            );
        }
        std::fs::write(dir.path().join(INSERTIONS), format!("{good}\n")).unwrap();
        assert_eq!(
            read_insertions(dir.path()).unwrap()[0].sequence_and_id(),
            ("08", "000000")
        );
    }
}
