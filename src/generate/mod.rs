//! `lidar-ood generate`: one split of an OoD dataset from a base dataset and ModelNet40.

pub mod index;
pub mod label;
pub mod models;
pub mod occlude;
pub mod place;
pub mod project;
pub mod record;
pub mod rng;
pub mod sample;
pub mod scan;
pub mod shade;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::io::{read_labeled_scan_into, write_atomic_bytes, write_atomic_hashed, Label, Point};
use crate::layout::{list_scans, ScanRef};
use crate::manifest::{hex, Manifest};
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
    pub shard: Option<Shard>,
    pub limit: Option<usize>,
    /// Replace the manifest's sequence list (e.g. a synthetic base set).
    pub sequences: Option<Vec<String>>,
    /// Called once per finished scan (progress bars).
    pub on_scan: Option<Box<dyn Fn() + Sync>>,
}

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

/// The list of scans this run covers (before sharding), in stable sorted order.
pub fn scan_list(opts: &Options) -> Result<Vec<ScanRef>> {
    let seqs = opts
        .sequences
        .clone()
        .unwrap_or_else(|| opts.manifest.file.base.sequences.clone());
    let mut scans = list_scans(&opts.base, opts.manifest.file.base.layout, Some(&seqs))?;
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

fn record_path(out: &Path, s: &ScanRef) -> PathBuf {
    out.join(".lidar-ood")
        .join("records")
        .join(&s.sequence)
        .join(format!("{}.json", s.id))
}

fn output_paths(out: &Path, s: &ScanRef) -> (PathBuf, PathBuf) {
    let seq = out.join("sequences").join(&s.sequence);
    (
        seq.join("velodyne").join(format!("{}.bin", s.id)),
        seq.join("labels").join(format!("{}.label", s.id)),
    )
}

fn read_record(path: &Path) -> Result<ScanRecord> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::invalid(path, format!("corrupt scan record: {e}")))
}

/// Run the generator. Scans whose record already exists in `out` are not redone.
pub fn run(opts: &Options) -> Result<Summary> {
    let t0 = Instant::now();
    let m = &opts.manifest;
    let split = m.split(&opts.split)?;
    let seed = opts.seed.unwrap_or(m.file.seed);
    if m.file.sampling.mode != crate::manifest::SamplingMode::RangeImage {
        return Err(Error::usage(
            "sampling mode \"raycast\" is reserved and not implemented yet; use \"range-image\"",
        ));
    }
    let scans = scan_list(opts)?;
    let index = ModelIndex::scan(&opts.modelnet, &m.classes)?;
    index.require_complete()?;
    let models = MeshCache::new(index);
    let surfaces = place::AllowedSurfaces::new(&split.surfaces, &m.labels);
    let ctx = Context {
        split,
        rules: &m.file.placement,
        surfaces: &surfaces,
        classes: &m.classes,
        models: &models,
        projection: Projection::new(&m.file.sensor),
        anomaly_label: m.file.anomaly_label,
    };
    let mine: Vec<&ScanRef> = scans
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.shard.is_none_or(|s| i % s.count == s.index))
        .map(|(_, s)| s)
        .collect();

    let outcomes: Vec<(ScanRecord, bool)> = mine
        .par_iter()
        .map(|s| {
            let rec_path = record_path(&opts.out, s);
            let (bin, label) = output_paths(&opts.out, s);
            let done = if rec_path.exists() && bin.exists() && label.exists() {
                Some(read_record(&rec_path)?)
            } else {
                None
            };
            let result = match done {
                Some(r) => (r, true),
                None => (
                    process_scan(&ctx, m, &opts.split, seed, s, &bin, &label, &rec_path)?,
                    false,
                ),
            };
            if let Some(f) = &opts.on_scan {
                f();
            }
            Ok(result)
        })
        .collect::<Result<_>>()?;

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
        finalize(opts, seed, &records)?;
    }

    let mut per_object: Vec<usize> = outcomes
        .iter()
        .flat_map(|(r, _)| r.objects.iter().map(|o| o.points))
        .collect();
    per_object.sort_unstable();
    let mut failures_by_reason = BTreeMap::new();
    for (r, _) in &outcomes {
        for f in &r.failures {
            *failures_by_reason.entry(f.reason.clone()).or_insert(0) += 1;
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

thread_local! {
    /// Each thread reads into, and works in, the same memory scan after scan.
    static BUFFERS: RefCell<(Vec<Point>, Vec<Label>, Workspace)> = RefCell::default();
}

#[allow(clippy::too_many_arguments)]
fn process_scan(
    ctx: &Context,
    m: &Manifest,
    split: &str,
    seed: u64,
    s: &ScanRef,
    bin: &Path,
    label: &Path,
    rec_path: &Path,
) -> Result<ScanRecord> {
    let record = BUFFERS.with_borrow_mut(|(points, labels, ws)| -> Result<_> {
        read_labeled_scan_into(&s.scan, &s.labels, points, labels)?;
        let mut rng = rng::scan_stream(seed, &m.file.name, split, &s.sequence, &s.id);
        let g = generate_scan(ctx, points, labels, ws, &mut rng)?;
        let out = OutputScan::new(points, labels, &g.removed, &g.object_points);
        let scan_sha256 = write_atomic_hashed(bin, |w| out.write_points(w))?;
        let label_sha256 = write_atomic_hashed(label, |w| out.write_labels(w))?;
        Ok(ScanRecord {
            sequence: s.sequence.clone(),
            id: s.id.clone(),
            base_points: points.len(),
            points: out.len(),
            objects: g.objects,
            failures: g.failures,
            scan_sha256: hex(&scan_sha256),
            label_sha256: hex(&label_sha256),
        })
    })?;
    // The record is written last: its presence means the scan is finished.
    write_atomic_bytes(
        rec_path,
        serde_json::to_string(&record)
            .expect("record serialises")
            .as_bytes(),
    )?;
    Ok(record)
}

#[derive(Serialize)]
struct Statistics {
    scans: usize,
    scans_with_objects: usize,
    objects: usize,
    objects_per_scan: f64,
    objects_per_class: BTreeMap<String, usize>,
    failures: usize,
    failures_by_reason: BTreeMap<String, usize>,
    points_per_object_median: Option<usize>,
}

#[derive(Serialize)]
struct DatasetJson<'a> {
    tool: &'static str,
    version: &'static str,
    dataset: &'a str,
    split: &'a str,
    seed: u64,
    anomaly_label: u16,
    sequences: Vec<String>,
    manifest_sha256: &'a str,
    manifest: &'a str,
    label_table: &'a str,
    statistics: Statistics,
}

/// Write `insertions.jsonl`, `dataset.json` and `SHA256SUMS` from the records of all scans.
fn finalize(opts: &Options, seed: u64, records: &[ScanRecord]) -> Result<()> {
    let m = &opts.manifest;
    let mut jsonl = String::new();
    for r in records {
        jsonl.push_str(&serde_json::to_string(&InsertionLine::from(r)).expect("serialises"));
        jsonl.push('\n');
    }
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
            *failures_by_reason.entry(f.reason.clone()).or_insert(0) += 1;
        }
    }
    pts.sort_unstable();
    let objects = pts.len();
    let mut sequences: Vec<String> = records.iter().map(|r| r.sequence.clone()).collect();
    sequences.dedup();
    let ds = DatasetJson {
        tool: "lidar-ood",
        version: env!("CARGO_PKG_VERSION"),
        dataset: &m.file.name,
        split: &opts.split,
        seed,
        anomaly_label: m.file.anomaly_label,
        sequences,
        manifest_sha256: &m.sha256,
        manifest: &m.text,
        label_table: &m.label_text,
        statistics: Statistics {
            scans: records.len(),
            scans_with_objects: records.iter().filter(|r| !r.objects.is_empty()).count(),
            objects,
            objects_per_scan: objects as f64 / records.len().max(1) as f64,
            objects_per_class: per_class,
            failures: failures_by_reason.values().sum(),
            failures_by_reason,
            points_per_object_median: (!pts.is_empty()).then(|| pts[pts.len() / 2]),
        },
    };
    let ds_text = serde_json::to_string_pretty(&ds).expect("serialises") + "\n";
    let ins_path = opts.out.join("insertions.jsonl");
    let ds_path = opts.out.join("dataset.json");
    write_atomic_bytes(&ins_path, jsonl.as_bytes())?;
    write_atomic_bytes(&ds_path, ds_text.as_bytes())?;
    let mut sums: Vec<(String, String)> = vec![
        (
            "dataset.json".into(),
            hex(&Sha256::digest(ds_text.as_bytes())),
        ),
        (
            "insertions.jsonl".into(),
            hex(&Sha256::digest(jsonl.as_bytes())),
        ),
    ];
    for r in records {
        let seq = format!("sequences/{}", r.sequence);
        sums.push((
            format!("{seq}/labels/{}.label", r.id),
            r.label_sha256.clone(),
        ));
        sums.push((
            format!("{seq}/velodyne/{}.bin", r.id),
            r.scan_sha256.clone(),
        ));
    }
    sums.sort();
    let text: String = sums.iter().map(|(p, h)| format!("{h}  {p}\n")).collect();
    write_atomic_bytes(&opts.out.join("SHA256SUMS"), text.as_bytes())
}

/// One line of `insertions.jsonl` (the record without the file hashes, which live in SHA256SUMS).
#[derive(Serialize)]
struct InsertionLine<'a> {
    scan: String,
    base_points: usize,
    points: usize,
    objects: &'a [record::ObjectRecord],
    failures: &'a [record::FailureRecord],
}

impl<'a> From<&'a ScanRecord> for InsertionLine<'a> {
    fn from(r: &'a ScanRecord) -> Self {
        InsertionLine {
            scan: format!("{}/{}", r.sequence, r.id),
            base_points: r.base_points,
            points: r.points,
            objects: &r.objects,
            failures: &r.failures,
        }
    }
}

/// Read back `insertions.jsonl` of a generated dataset.
pub fn read_insertions(dir: &Path) -> Result<Vec<serde_json::Value>> {
    let p = dir.join("insertions.jsonl");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| Error::invalid(&p, format!("line {}: {e}", i + 1)))
        })
        .collect()
}
