//! `lidar-ood generate`: one split of an OoD dataset from a base dataset and ModelNet40.
//!
//! `scan::generate_scan` is the protocol for one scan, stage by stage; this module runs it
//! over a split (threads, shards, resume, the run identity, the dataset-level files). The
//! stages a user may want on their own (draws, placement geometry, projection, records, the
//! random streams, the mesh cache) are public; the rest is the generator's inside.

pub(crate) mod azimuth;
pub(crate) mod beams;
pub(crate) mod firing;
pub(crate) mod grid;
pub(crate) mod index;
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
pub mod sample;
pub(crate) mod scan;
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
    INSERTIONS, SHA256SUMS, STATE_DIR,
};
use crate::error::{Error, Result};
use crate::io::{read_labeled_scan_into, write_atomic_bytes, write_atomic_hashed, Label, Point};
use crate::layout::{list_scans, require_sequences, ScanRef};
use crate::manifest::{hex, Manifest, SamplingMode};
use crate::modelnet::ModelIndex;

use label::OutputScan;
use models::MeshCache;
use project::Projection;
use record::ScanRecord;
use scan::{generate_scan, Context, Workspace};

/// Which 1/N of the scans this process handles: scan i belongs to shard i mod N.
#[derive(Debug, Clone, Copy)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (k, n) = s.split_once('/').ok_or("expected K/N, e.g. 0/4")?;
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
            sequences: sequences(opts),
            limit: opts.limit,
        },
        shards: opts.shard.map_or(1, |s| s.count),
    }
}

/// What generate writes into an output folder; `--force` removes exactly these.
const OUTPUTS: [&str; 5] = [STATE_DIR, "sequences", DATASET_JSON, INSERTIONS, SHA256SUMS];

/// Make `out` this run's folder, or check that it already is. A folder another run made is
/// refused, naming what differs, without touching it (`force` starts it over); a non-empty
/// folder that no run made is always refused.
fn claim_folder(out: &Path, identity: &RunIdentity, force: bool) -> Result<()> {
    let recorded = RunIdentity::read(out)?;
    match recorded {
        Some(r) if r == *identity => return Ok(()),
        Some(r) if !force => {
            return Err(Error::invalid(
                out,
                format!(
                    "this folder holds another run ({}); nothing was touched. Use another \
                     --out, the same options, or --force to start the folder over",
                    r.differences(identity).join("; ")
                ),
            ))
        }
        Some(_) => {
            for name in OUTPUTS {
                let p = out.join(name);
                let gone = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else {
                    std::fs::remove_file(&p)
                };
                match gone {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(Error::io(&p, e))
                    }
                    _ => {}
                }
            }
        }
        None => {
            if let Ok(mut entries) = std::fs::read_dir(out) {
                if let Some(e) = entries.next() {
                    let name = e.map_err(|e| Error::io(out, e))?.file_name();
                    return Err(Error::invalid(
                        out,
                        format!(
                            "not empty and not made by lidar-ood generate (it holds {:?}, and \
                             no {STATE_DIR}/run.json); nothing was touched. Choose an empty \
                             or new --out",
                            name
                        ),
                    ));
                }
            }
        }
    }
    write_atomic_bytes(&RunIdentity::path(out), identity.to_json().as_bytes())
}

fn record_path(out: &Path, s: &ScanRef) -> PathBuf {
    out.join(STATE_DIR)
        .join("records")
        .join(&s.sequence)
        .join(format!("{}.json", s.id))
}

fn output_paths(out: &Path, s: &ScanRef) -> (PathBuf, PathBuf) {
    let (bin, label) = relative_output_paths(&s.sequence, &s.id);
    (out.join(bin), out.join(label))
}

fn read_record(path: &Path) -> Result<ScanRecord> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::invalid(path, format!("corrupt scan record: {e}")))
}

/// What every scan of a run shares: the stages' context and the key of the random streams.
struct RunContext<'a> {
    ctx: Context<'a>,
    seed: u64,
    dataset: &'a str,
    split: &'a str,
}

/// Load what a run of (`manifest`, `split`) needs from `modelnet`, then call `f` with it.
fn with_run_context<T>(
    m: &Manifest,
    split: &str,
    seed: u64,
    sampling: SamplingMode,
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
    f(&RunContext {
        ctx: Context {
            split: rules,
            rules: &m.file.placement,
            surfaces: &surfaces,
            classes: &m.classes,
            models: &models,
            projection: Projection::new(&m.file.sensor),
            sampling,
            anomaly_label: m.file.anomaly_label,
        },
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
    let claim = || claim_folder(&opts.out, &identity, opts.force);
    let outcomes: Vec<(ScanRecord, bool)> = with_run_context(
        m,
        &opts.split,
        identity.identity.seed,
        opts.sampling,
        &opts.modelnet,
        claim,
        |run| {
            mine.par_iter()
                .map(|s| {
                    let rec_path = record_path(&opts.out, s);
                    let (bin, label) = output_paths(&opts.out, s);
                    let result = if rec_path.exists() && bin.exists() && label.exists() {
                        (read_record(&rec_path)?, true)
                    } else {
                        let record = process_scan(run, s, Some((&bin, &label)))?;
                        // The record is written last: its presence means the scan is finished.
                        write_atomic_bytes(
                            &rec_path,
                            serde_json::to_string(&record)
                                .expect("record serialises")
                                .as_bytes(),
                        )?;
                        (record, false)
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
        let p = record_path(&opts.out, s);
        if p.exists() {
            records.push(read_record(&p)?);
        } else {
            missing += 1;
        }
    }
    if missing == 0 {
        finalize(opts, &identity, &records)?;
        remove_stale_temporaries(&opts.out, &scans)?;
    }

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
        missing_scans: missing,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Generate `scans` of the run described by (`manifest`, `split`, `seed`, `sampling`) again,
/// in memory, and return each one's record with the sha256 of the bytes it would write
/// (`verify`).
pub fn regenerate(
    manifest: &Manifest,
    split: &str,
    seed: u64,
    sampling: SamplingMode,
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

/// Write `insertions.jsonl`, `dataset.json` and `SHA256SUMS` from the records of all scans.
fn finalize(opts: &Options, identity: &RunIdentity, records: &[ScanRecord]) -> Result<()> {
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
    write_atomic_bytes(&opts.out.join(INSERTIONS), jsonl.as_bytes())?;
    write_atomic_bytes(&DatasetJson::path(&opts.out), ds_text.as_bytes())?;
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
    write_atomic_bytes(&opts.out.join(SHA256SUMS), text.as_bytes())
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

/// A process killed mid-write leaves its temporary file (`io::atomic` names them
/// `.lidar-ood-*.tmp`); once every scan is done, none of them is needed.
fn remove_stale_temporaries(out: &Path, scans: &[ScanRef]) -> Result<()> {
    let mut dirs: Vec<PathBuf> = vec![out.to_path_buf(), out.join(STATE_DIR)];
    let mut seqs: Vec<&str> = scans.iter().map(|s| s.sequence.as_str()).collect();
    seqs.dedup();
    for seq in seqs {
        let d = out.join("sequences").join(seq);
        dirs.extend([d.join("velodyne"), d.join("labels")]);
        dirs.push(out.join(STATE_DIR).join("records").join(seq));
    }
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries {
            let e = e.map_err(|e| Error::io(&d, e))?;
            let name = e.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(crate::io::TEMP_PREFIX) && name.ends_with(crate::io::TEMP_SUFFIX) {
                let p = e.path();
                std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            }
        }
    }
    Ok(())
}

/// Paths of a scan's output files relative to the dataset root, as SHA256SUMS lists them.
pub fn relative_output_paths(sequence: &str, id: &str) -> (String, String) {
    (
        format!("sequences/{sequence}/velodyne/{id}.bin"),
        format!("sequences/{sequence}/labels/{id}.label"),
    )
}
