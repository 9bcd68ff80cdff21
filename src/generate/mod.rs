//! `lidar-ood generate`: one split of an OoD dataset from a base dataset and ModelNet40.
//!
//! `scan::generate_scan` is the protocol for one scan, stage by stage; this module runs it
//! over a split (threads, shards, resume, the run identity, the dataset-level files). The
//! stages a user may want on their own (draws, placement geometry, projection, records, the
//! random streams, the mesh cache) are public; the rest is the generator's inside.

pub(crate) mod azimuth;
pub(crate) mod beams;
pub(crate) mod firing;
pub mod folder;
pub(crate) mod grid;
pub(crate) mod index;
pub mod inserter;
pub(crate) mod label;
pub(crate) mod layer;
pub mod models;
pub(crate) mod native;
pub(crate) mod occlude;
mod order;
pub mod place;
pub mod project;
pub mod record;
pub mod rng;
pub(crate) mod row_firings;
pub mod sample;
pub(crate) mod scan;
pub(crate) mod sensor_view;
pub(crate) mod shade;
pub(crate) mod surface;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::dataset::{
    DatasetIdentity, DatasetJson, RecordedTables, RunIdentity, Statistics, DATASET_JSON,
    INSERTIONS, SHA256SUMS,
};
use crate::effects::SensorEffects;
use crate::error::{Error, Result};
use crate::io::{read_labeled_scan_into, write_atomic_hashed, Label, Point};
use crate::layout::{list_scans, require_sequences, ScanRef};
use crate::manifest::{hex, Manifest, SamplingMode};
use crate::modelnet::ModelIndex;

pub use inserter::{DrawKey, Inserter, InserterOptions, Insertion, MeshSource};

use folder::{Finalization, RunFolder};
use label::OutputScan;
use models::MeshCache;
use record::ScanRecord;
use scan::{generate_scan, Context, Workspace};

/// Which 1/N of the scans this process handles: scan i belongs to shard i mod N.
#[derive(Debug, Clone, Copy)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The shard of a SLURM job array's task (`sbatch --array=0-N`): K is SLURM_ARRAY_TASK_ID
    /// less SLURM_ARRAY_TASK_MIN, N is SLURM_ARRAY_TASK_COUNT; `var` reads the environment. An
    /// array that is not one contiguous range of step 1 is refused: its task ids are not 0..N.
    pub fn from_slurm(var: impl Fn(&str) -> Option<String>) -> std::result::Result<Self, String> {
        let num = |name: &str| -> std::result::Result<Option<i64>, String> {
            match var(name) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| format!("--shard slurm: {name}={v:?} is not a number")),
            }
        };
        let id = num("SLURM_ARRAY_TASK_ID")?.ok_or(
            "--shard slurm: SLURM_ARRAY_TASK_ID is not set (run it as a task of `sbatch --array`)",
        )?;
        let count = num("SLURM_ARRAY_TASK_COUNT")?
            .ok_or("--shard slurm: SLURM_ARRAY_TASK_COUNT is not set")?;
        let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
        let max = num("SLURM_ARRAY_TASK_MAX")?;
        if step != 1 || max.is_some_and(|m| m - min + 1 != count) {
            return Err(format!(
                "--shard slurm: the job array is not one range of step 1 (min {min}, max {}, \
                 step {step}, {count} tasks); submit it as --array=0-{}",
                max.map_or("?".into(), |m| m.to_string()),
                count - 1
            ));
        }
        let index = id - min;
        if count <= 0 || index < 0 || index >= count {
            return Err(format!(
                "--shard slurm: task {id} is not one of the {count} tasks from {min}"
            ));
        }
        Ok(Shard {
            index: index as usize,
            count: count as usize,
        })
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "slurm" {
            return Shard::from_slurm(|name| std::env::var(name).ok());
        }
        let (k, n) = s
            .split_once('/')
            .ok_or("expected K/N (e.g. 0/4) or slurm")?;
        let (index, count) = (
            k.parse().map_err(|_| "K is not a number")?,
            n.parse().map_err(|_| "N is not a number")?,
        );
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 <= K < N"));
        }
        Ok(Shard { index, count })
    }
}

pub struct Options {
    pub manifest: Manifest,
    pub split: String,
    pub base: PathBuf,
    pub modelnet: PathBuf,
    pub out: PathBuf,
    pub seed: Option<u64>,
    /// How objects are sampled (default: the manifest's `[sampling] mode`).
    pub sampling: SamplingMode,
    /// Sensor effects on the objects (default: none, the paper's).
    pub sensor_effects: SensorEffects,
    pub shard: Option<Shard>,
    pub limit: Option<usize>,
    /// Replace the manifest's sequence list (e.g. a synthetic base set).
    pub sequences: Option<Vec<String>>,
    /// Start over a folder that an earlier run with another identity made (its outputs are
    /// removed first; nothing is ever blended).
    pub force: bool,
    /// Called once per finished scan (progress bars).
    pub on_scan: Option<Box<dyn Fn() + Sync>>,
}

impl Options {
    /// A run of `split` of `manifest` from `base` and `modelnet` into `out`, with the
    /// manifest's seed, all scans, no shard.
    pub fn new(manifest: Manifest, split: &str, base: &Path, modelnet: &Path, out: &Path) -> Self {
        Options {
            sampling: manifest.file.sampling.mode,
            sensor_effects: SensorEffects::None,
            manifest,
            split: split.to_string(),
            base: base.to_path_buf(),
            modelnet: modelnet.to_path_buf(),
            out: out.to_path_buf(),
            seed: None,
            shard: None,
            limit: None,
            sequences: None,
            force: false,
            on_scan: None,
        }
    }
}

/// What a run did (`generate --json` prints it).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scans: usize,
    pub scans_processed: usize,
    pub scans_resumed: usize,
    pub objects: usize,
    pub failures: usize,
    pub failures_by_reason: BTreeMap<String, usize>,
    pub median_points_per_object: Option<usize>,
    /// false when other shards still have scans to do.
    pub finalized: bool,
    /// Another process (host.pid) was writing the dataset files when this one would have.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finalized_by: Option<String>,
    pub missing_scans: usize,
    pub seconds: f64,
}

fn sequences(opts: &Options) -> Vec<String> {
    opts.sequences
        .clone()
        .unwrap_or_else(|| opts.manifest.file.base.sequences.clone())
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} scans ({} generated, {} resumed), {} objects placed, {} failed",
            self.scans, self.scans_processed, self.scans_resumed, self.objects, self.failures
        )?;
        if !self.failures_by_reason.is_empty() {
            let reasons: Vec<String> = self
                .failures_by_reason
                .iter()
                .map(|(r, n)| format!("{r} {n}"))
                .collect();
            write!(f, " ({})", reasons.join(", "))?;
        }
        match self.median_points_per_object {
            Some(m) => write!(f, ", median {m} points/object")?,
            None => write!(f, ", median - points/object")?,
        }
        write!(f, ", {:.2} s", self.seconds)?;
        if let Some(holder) = &self.finalized_by {
            write!(
                f,
                "; the dataset files are being written by process {holder} (if it is gone, \
                 run again: a dead process's lock is taken over, on another host after 15 \
                 minutes)"
            )?;
        }
        if !self.finalized {
            write!(
                f,
                "; {} scans of other shards still missing, not finalized",
                self.missing_scans
            )?;
        }
        Ok(())
    }
}

/// The list of scans this run covers (before sharding), in stable sorted order.
pub fn scan_list(opts: &Options) -> Result<Vec<ScanRef>> {
    let seqs = sequences(opts);
    let base = &opts.manifest.file.base;
    require_sequences(&opts.base, base.layout, &seqs, base.subset_hint.as_deref())?;
    let mut scans = list_scans(&opts.base, base.layout, Some(&seqs))?;
    if let Some(n) = opts.limit {
        scans.truncate(n);
    }
    if scans.is_empty() {
        return Err(Error::invalid(
            &opts.base,
            "no scans found for the listed sequences",
        ));
    }
    Ok(scans)
}

/// How many scans of the list this process handles (all of them, or its shard's).
pub fn scans_of_this_process(opts: &Options, scans: usize) -> usize {
    match opts.shard {
        Some(s) => (0..scans).filter(|i| i % s.count == s.index).count(),
        None => scans,
    }
}

/// The identity of the run `opts` describes.
pub fn run_identity(opts: &Options) -> RunIdentity {
    let m = &opts.manifest;
    RunIdentity {
        identity: DatasetIdentity {
            tool: "lidar-ood".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            dataset: m.file.name.clone(),
            manifest_sha256: m.sha256.clone(),
            split: opts.split.clone(),
            seed: opts.seed.unwrap_or(m.file.seed),
            sampling: opts.sampling,
            sensor_effects: opts.sensor_effects,
            sequences: sequences(opts),
            limit: opts.limit,
        },
        shards: opts.shard.map_or(1, |s| s.count),
        source_sha256: crate::dataset::SOURCE_SHA256.into(),
    }
}

/// What every scan of a run shares: the stages' context and the key of the random streams.
struct RunContext<'a> {
    ctx: Context<'a>,
    seed: u64,
    dataset: &'a str,
    split: &'a str,
}

/// How a run makes its objects' points: the sampling mode and the sensor effects.
#[derive(Debug, Clone, Copy)]
pub struct ObjectSampling {
    pub mode: SamplingMode,
    pub effects: SensorEffects,
}

/// Load what a run of (`manifest`, `split`) needs from `modelnet`, then call `f` with it.
fn with_run_context<T>(
    m: &Manifest,
    split: &str,
    seed: u64,
    sampling: ObjectSampling,
    modelnet: &Path,
    before_work: impl FnOnce() -> Result<()>,
    f: impl FnOnce(&RunContext) -> Result<T>,
) -> Result<T> {
    let rules = m.split(split)?;
    let index = ModelIndex::scan(modelnet, &m.classes)?;
    index.require_complete()?;
    before_work()?;
    let models = MeshCache::new(index);
    let surfaces = grid::AllowedSurfaces::new(&rules.surfaces, &m.labels);
    let real_objects = crate::real_objects::RealObjects::of(m)?;
    f(&RunContext {
        ctx: Context::of_run(
            m,
            rules,
            &surfaces,
            &m.classes,
            &models,
            &real_objects,
            sampling,
        ),
        seed,
        dataset: &m.file.name,
        split,
    })
}

/// Run the generator. Scans whose record already exists in `out` are not redone.
pub fn run(opts: &Options) -> Result<Summary> {
    let t0 = Instant::now();
    let m = &opts.manifest;
    let scans = scan_list(opts)?;
    let identity = run_identity(opts);
    let mine: Vec<&ScanRef> = scans
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.shard.is_none_or(|s| i % s.count == s.index))
        .map(|(_, s)| s)
        .collect();
    // Every input is read and checked before the folder is claimed.
    let folder = std::cell::OnceCell::new();
    let claim = || {
        let _ = folder.set(RunFolder::claim(&opts.out, &identity, opts.force)?);
        Ok(())
    };
    let outcomes: Vec<(ScanRecord, bool)> = with_run_context(
        m,
        &opts.split,
        identity.identity.seed,
        ObjectSampling {
            mode: opts.sampling,
            effects: opts.sensor_effects,
        },
        &opts.modelnet,
        claim,
        |run| {
            let folder = folder.get().expect("claimed before the work");
            mine.par_iter()
                .map(|s| {
                    let result = match folder.finished(s)? {
                        Some(record) => (record, true),
                        None => {
                            let (bin, label) = folder.outputs(s);
                            let record = process_scan(run, s, Some((&bin, &label)))?;
                            // The record is written last: its presence means the scan is done.
                            folder.record_finished(s, &record)?;
                            (record, false)
                        }
                    };
                    if let Some(f) = &opts.on_scan {
                        f();
                    }
                    Ok(result)
                })
                .collect()
        },
    )?;

    // Finalize only when every scan of the run has its record (the last shard, or a re-run).
    // This run's records are in memory; only other shards' scans are read back from disk.
    let folder = folder.get().expect("claimed");
    let mut ours: std::collections::HashMap<(&str, &str), &ScanRecord> = outcomes
        .iter()
        .map(|(r, _)| ((r.sequence.as_str(), r.id.as_str()), r))
        .collect();
    let mut records = Vec::with_capacity(scans.len());
    let mut missing = 0;
    for s in &scans {
        if let Some(r) = ours.remove(&(s.sequence.as_str(), s.id.as_str())) {
            records.push(r.clone());
            continue;
        }
        match folder.record(s)? {
            Some(r) => records.push(r),
            None => missing += 1,
        }
    }
    let finalized_by = if missing == 0 {
        let files = dataset_files(opts, &identity, &records);
        let files: Vec<(&str, &[u8])> = files.iter().map(|(n, t)| (*n, t.as_bytes())).collect();
        match folder.finalize(&files, &scans)? {
            Finalization::Done { .. } => None,
            Finalization::ByOther(holder) => Some(holder),
        }
    } else {
        None
    };

    let mut per_object: Vec<usize> = outcomes
        .iter()
        .flat_map(|(r, _)| r.objects.iter().map(|o| o.points))
        .collect();
    per_object.sort_unstable();
    let mut failures_by_reason = BTreeMap::new();
    for (r, _) in &outcomes {
        for f in &r.failures {
            *failures_by_reason.entry(f.reason.to_string()).or_insert(0) += 1;
        }
    }
    Ok(Summary {
        scans: scans.len(),
        scans_processed: outcomes.iter().filter(|(_, resumed)| !resumed).count(),
        scans_resumed: outcomes.iter().filter(|(_, resumed)| *resumed).count(),
        objects: per_object.len(),
        failures: failures_by_reason.values().sum(),
        failures_by_reason,
        median_points_per_object: (!per_object.is_empty())
            .then(|| per_object[per_object.len() / 2]),
        finalized: missing == 0,
        finalized_by,
        missing_scans: missing,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Generate `scans` of the run described by (`manifest`, `split`, `seed`, `sampling`,
/// `sensor_effects`) again,
/// in memory, and return each one's record with the sha256 of the bytes it would write
/// (`verify`).
pub fn regenerate(
    manifest: &Manifest,
    split: &str,
    seed: u64,
    sampling: ObjectSampling,
    modelnet: &Path,
    scans: &[ScanRef],
) -> Result<Vec<ScanRecord>> {
    with_run_context(
        manifest,
        split,
        seed,
        sampling,
        modelnet,
        || Ok(()),
        |run| {
            scans
                .par_iter()
                .map(|s| process_scan(run, s, None))
                .collect()
        },
    )
}

thread_local! {
    /// Each thread reads into, and works in, the same memory scan after scan.
    static BUFFERS: RefCell<(Vec<Point>, Vec<Label>, Workspace)> = RefCell::default();
}

/// One scan through the protocol; its output is written to `files` (scan, labels), or only
/// hashed when None.
fn process_scan(
    run: &RunContext,
    s: &ScanRef,
    files: Option<(&Path, &Path)>,
) -> Result<ScanRecord> {
    BUFFERS.with_borrow_mut(|(points, labels, ws)| -> Result<_> {
        read_labeled_scan_into(&s.scan, &s.labels, points, labels)?;
        let mut rng = rng::scan_stream(run.seed, run.dataset, run.split, &s.sequence, &s.id);
        let g = generate_scan(&run.ctx, points, labels, s.tag.as_deref(), ws, &mut rng)
            .map_err(|e| e.in_scan(&s.scan))?;
        let out = OutputScan::new(points, labels, &g.removed, &g.object_points, &g.slots);
        let (scan_sha256, label_sha256) = match files {
            Some((bin, label)) => (
                write_atomic_hashed(bin, |w| out.write_points(w))?,
                write_atomic_hashed(label, |w| out.write_labels(w))?,
            ),
            None => (
                sha256_of(|w| out.write_points(w)),
                sha256_of(|w| out.write_labels(w)),
            ),
        };
        Ok(ScanRecord {
            sequence: s.sequence.clone(),
            id: s.id.clone(),
            base_points: points.len(),
            points: out.len(),
            objects: g.objects,
            failures: g.failures,
            intensity_resolution: g.intensity_resolution,
            scan_sha256: hex(&scan_sha256),
            label_sha256: hex(&label_sha256),
        })
    })
}

/// sha256 of what `fill` writes.
fn sha256_of(fill: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>) -> [u8; 32] {
    let mut h = Sha256::new();
    fill(&mut h).expect("hashing does not fail");
    h.finalize().into()
}

/// `insertions.jsonl`, `dataset.json` and `SHA256SUMS` from the records of all scans.
fn dataset_files(
    opts: &Options,
    identity: &RunIdentity,
    records: &[ScanRecord],
) -> [(&'static str, String); 3] {
    let m = &opts.manifest;
    let mut jsonl = String::new();
    for r in records {
        jsonl.push_str(&serde_json::to_string(&r.insertion_line()).expect("serialises"));
        jsonl.push('\n');
    }
    let ds = DatasetJson {
        identity: identity.identity.clone(),
        anomaly_label: m.file.anomaly_label,
        manifest: m.text.clone(),
        tables: RecordedTables {
            label_table: m.label_text.clone(),
            class_table: m.class_text.clone(),
            reflectivity: m.refl_text.clone(),
        },
        statistics: statistics(m, records),
    };
    let ds_text = ds.to_json();
    let mut sums: Vec<(String, String)> = vec![
        (
            DATASET_JSON.into(),
            hex(&Sha256::digest(ds_text.as_bytes())),
        ),
        (INSERTIONS.into(), hex(&Sha256::digest(jsonl.as_bytes()))),
    ];
    for r in records {
        let (bin, label) = relative_output_paths(&r.sequence, &r.id);
        sums.push((label, r.label_sha256.clone()));
        sums.push((bin, r.scan_sha256.clone()));
    }
    sums.sort();
    let text: String = sums.iter().map(|(p, h)| format!("{h}  {p}\n")).collect();
    // In this order: SHA256SUMS, written last, lists the other two.
    [
        (INSERTIONS, jsonl),
        (DATASET_JSON, ds_text),
        (SHA256SUMS, text),
    ]
}

/// The paper's Table 5 and the failures, over all scans of the run.
fn statistics(m: &Manifest, records: &[ScanRecord]) -> Statistics {
    let mut per_class: BTreeMap<String, usize> = m
        .classes
        .classes
        .iter()
        .map(|c| (c.name.clone(), 0))
        .collect();
    let mut failures_by_reason = BTreeMap::new();
    let mut pts: Vec<usize> = Vec::new();
    for r in records {
        for o in &r.objects {
            *per_class.get_mut(&o.class).expect("class from table") += 1;
            pts.push(o.points);
        }
        for f in &r.failures {
            *failures_by_reason.entry(f.reason.to_string()).or_insert(0) += 1;
        }
    }
    let mut intensity_resolution = BTreeMap::new();
    for r in records {
        if let Some(res) = &r.intensity_resolution {
            *intensity_resolution.entry(res.clone()).or_insert(0) += 1;
        }
    }
    pts.sort_unstable();
    let objects = pts.len();
    Statistics {
        scans: records.len(),
        scans_with_objects: records.iter().filter(|r| !r.objects.is_empty()).count(),
        objects,
        objects_per_scan: objects as f64 / records.len().max(1) as f64,
        objects_per_class: per_class,
        failures: failures_by_reason.values().sum(),
        failures_by_reason,
        points_per_object_median: (!pts.is_empty()).then(|| pts[pts.len() / 2]),
        intensity_resolution,
    }
}

/// Paths of a scan's output files relative to the dataset root, as SHA256SUMS lists them.
pub fn relative_output_paths(sequence: &str, id: &str) -> (String, String) {
    (
        format!("sequences/{sequence}/velodyne/{id}.bin"),
        format!("sequences/{sequence}/labels/{id}.label"),
    )
}

#[cfg(test)]
mod tests {
    use super::Shard;

    fn slurm(vars: &[(&str, &str)]) -> Result<(usize, usize), String> {
        Shard::from_slurm(|name| {
            (vars.iter())
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        })
        .map(|s| (s.index, s.count))
    }

    #[test]
    fn a_slurm_array_task_is_its_shard() {
        let task = |id| {
            slurm(&[
                ("SLURM_ARRAY_TASK_ID", id),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
                ("SLURM_ARRAY_TASK_MIN", "0"),
                ("SLURM_ARRAY_TASK_MAX", "3"),
            ])
        };
        assert_eq!(task("0"), Ok((0, 4)));
        assert_eq!(task("3"), Ok((3, 4)));
        // --array=1-4: task ids from 1.
        let from_one = slurm(&[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "4"),
        ]);
        assert_eq!(from_one, Ok((0, 4)));
        let outside = task("7").unwrap_err();
        assert!(outside.contains("task 7"), "{outside}");
        let unset = slurm(&[]).unwrap_err();
        assert!(unset.contains("SLURM_ARRAY_TASK_ID is not set"), "{unset}");
        // --array=0-6:2 (4 tasks, step 2): not 0..N.
        let stepped = slurm(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "6"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ])
        .unwrap_err();
        assert!(stepped.contains("--array=0-3"), "{stepped}");
        assert_eq!(
            "2/5".parse::<Shard>().map(|s| (s.index, s.count)),
            Ok((2, 5))
        );
    }
}
