//! `lidar-ood verify`: prove a generated dataset is what it claims to be. Every file against
//! `SHA256SUMS`, every scan's labels against its points and against what `insertions.jsonl`
//! records, and, given the inputs, every base scan present and a sample of scans re-generated
//! to the same bytes. Problems are collected, not stopped at.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::dataset::{read_insertions, DatasetJson, InsertionLine, SHA256SUMS};
use crate::error::{Error, Result};
use crate::generate::record::ScanRecord;
use crate::io::read_labeled_scan;
use crate::layout::{list_scans, ScanRef};
use crate::manifest::{hex, BaseLayout};

pub struct VerifyOptions<'a> {
    pub dataset: &'a Path,
    /// The base dataset and ModelNet root the dataset was generated from.
    pub inputs: Option<(&'a Path, &'a Path)>,
    /// How many scans to re-generate (with `inputs`).
    pub sample: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub dataset: PathBuf,
    pub scans: usize,
    pub objects: usize,
    pub files_hashed: usize,
    pub regenerated: usize,
    pub problems: Vec<String>,
}

impl Report {
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for p in &self.problems {
            writeln!(f, "problem: {p}")?;
        }
        let verdict = if self.ok() {
            "ok".to_string()
        } else {
            format!("{} problems", self.problems.len())
        };
        write!(
            f,
            "{}: {verdict}: {} scans, {} objects, {} files hashed, {} scans re-generated",
            self.dataset.display(),
            self.scans,
            self.objects,
            self.files_hashed,
            self.regenerated
        )
    }
}

/// Check the dataset; an `Err` only when it cannot be read as a dataset at all.
pub fn verify(o: &VerifyOptions) -> Result<Report> {
    let dir = o.dataset;
    let ds = DatasetJson::read(dir)?;
    let mut problems = Vec::new();
    let manifest = match ds.manifest(dir) {
        Ok(m) => Some(m),
        Err(e) => {
            problems.push(e.to_string());
            None
        }
    };
    let (files_hashed, sums) = check_sums(dir, &mut problems)?;
    let lines = match read_insertions(dir) {
        Ok(l) => l,
        Err(e) => {
            problems.push(e.to_string());
            Vec::new()
        }
    };

    // Every scan on disk has a line, and every line a scan.
    let on_disk = list_scans(dir, BaseLayout::Semantickitti, None).unwrap_or_default();
    let on_disk_keys: BTreeSet<String> = on_disk.iter().map(|s| s.key()).collect();
    let line_keys: BTreeSet<String> = lines.iter().map(|l| l.scan.clone()).collect();
    if line_keys.len() != lines.len() {
        problems.push(format!(
            "{}: a scan is listed twice",
            crate::dataset::INSERTIONS
        ));
    }
    for k in on_disk_keys.difference(&line_keys) {
        problems.push(format!("scan {k} is on disk but not in insertions.jsonl"));
    }
    for k in line_keys.difference(&on_disk_keys) {
        problems.push(format!("scan {k} is in insertions.jsonl but not on disk"));
    }
    let seqs: BTreeSet<&str> = lines.iter().map(|l| l.sequence_and_id().0).collect();
    let recorded: BTreeSet<&str> = ds.identity.sequences.iter().map(String::as_str).collect();
    if !seqs.is_subset(&recorded) {
        problems.push(format!(
            "insertions.jsonl has sequences {seqs:?}, the run identity only {recorded:?}"
        ));
    }

    let anomaly = ds.anomaly_label;
    let scan_problems: Vec<Vec<String>> = lines
        .par_iter()
        .filter(|l| on_disk_keys.contains(&l.scan))
        .map(|l| check_scan(dir, l, anomaly))
        .collect();
    problems.extend(scan_problems.into_iter().flatten());

    let mut regenerated = 0;
    if let (Some((base, modelnet)), Some(m)) = (o.inputs, &manifest) {
        let layout = m.file.base.layout;
        let mut base_scans = list_scans(base, layout, Some(&ds.identity.sequences))?;
        if let Some(n) = ds.identity.limit {
            base_scans.truncate(n);
        }
        let base_keys: BTreeSet<String> = base_scans.iter().map(|s| s.key()).collect();
        for k in base_keys.difference(&line_keys) {
            problems.push(format!("base scan {k} is missing from the dataset"));
        }
        for k in line_keys.difference(&base_keys) {
            problems.push(format!("scan {k} is not a scan of the base dataset"));
        }
        let by_key: BTreeMap<String, &InsertionLine> =
            lines.iter().map(|l| (l.scan.clone(), l)).collect();
        let sample = sample_scans(&base_scans, &by_key, o.sample);
        let again = crate::generate::regenerate(
            m,
            &ds.identity.split,
            ds.identity.seed,
            crate::generate::ObjectSampling {
                mode: ds.identity.sampling,
                effects: ds.identity.sensor_effects,
            },
            modelnet,
            &sample,
        )?;
        for (s, r) in sample.iter().zip(&again) {
            problems.extend(compare_regenerated(s, r, &sums, by_key.get(&s.key())));
        }
        regenerated = again.len();
    }

    Ok(Report {
        dataset: dir.to_path_buf(),
        scans: lines.len(),
        objects: lines.iter().map(|l| l.objects.len()).sum(),
        files_hashed,
        regenerated,
        problems,
    })
}

/// Recompute `SHA256SUMS`: every listed file exists with its hash, and every file of the
/// dataset is listed. Returns how many files were hashed and the listed hashes by path.
fn check_sums(dir: &Path, problems: &mut Vec<String>) -> Result<(usize, BTreeMap<String, String>)> {
    let p = dir.join(SHA256SUMS);
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    let mut sums = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        match line.split_once("  ") {
            Some((h, path)) if h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()) => {
                sums.insert(path.to_string(), h.to_string());
            }
            _ => problems.push(format!(
                "{}: line {} is not '<sha256>  <path>'",
                p.display(),
                i + 1
            )),
        }
    }
    let hashed: Vec<Option<String>> = sums
        .par_iter()
        .map(|(path, want)| match std::fs::read(dir.join(path)) {
            Err(e) => Some(format!("{path}: listed in SHA256SUMS but unreadable: {e}")),
            Ok(bytes) => {
                let got = hex(&Sha256::digest(&bytes));
                (got != *want).then(|| format!("{path}: sha256 {got}, SHA256SUMS says {want}"))
            }
        })
        .collect();
    problems.extend(hashed.into_iter().flatten());
    for f in dataset_files(dir)? {
        if !sums.contains_key(&f) {
            problems.push(format!("{f}: not listed in SHA256SUMS"));
        }
    }
    Ok((sums.len(), sums))
}

/// The files a dataset consists of, relative to its root.
fn dataset_files(dir: &Path) -> Result<Vec<String>> {
    let mut out: Vec<String> = [crate::dataset::DATASET_JSON, crate::dataset::INSERTIONS]
        .iter()
        .filter(|f| dir.join(f).exists())
        .map(|f| f.to_string())
        .collect();
    let seqs = dir.join("sequences");
    if let Ok(entries) = std::fs::read_dir(&seqs) {
        for seq in entries {
            let seq = seq.map_err(|e| Error::io(&seqs, e))?.path();
            for sub in ["velodyne", "labels"] {
                let d = seq.join(sub);
                let Ok(files) = std::fs::read_dir(&d) else {
                    continue;
                };
                for f in files {
                    let f = f.map_err(|e| Error::io(&d, e))?.path();
                    if let Ok(rel) = f.strip_prefix(dir) {
                        out.push(rel.to_string_lossy().replace('\\', "/"));
                    }
                }
            }
        }
    }
    Ok(out)
}

/// One scan's points and labels against its line: equal counts, the anomaly points exactly
/// the recorded objects (instance by instance, with their point counts), fresh instance ids.
fn check_scan(dir: &Path, line: &InsertionLine, anomaly: u16) -> Vec<String> {
    let (seq, id) = line.sequence_and_id();
    let root = dir.join("sequences").join(seq);
    let (bin, label) = (
        root.join("velodyne").join(format!("{id}.bin")),
        root.join("labels").join(format!("{id}.label")),
    );
    let mut problems = Vec::new();
    let (points, labels) = match read_labeled_scan(&bin, &label) {
        Ok(x) => x,
        Err(e) => return vec![e.to_string()],
    };
    let scan = &line.scan;
    if points.len() != line.points {
        problems.push(format!(
            "scan {scan}: {} points, insertions.jsonl records {}",
            points.len(),
            line.points
        ));
    }
    let object_points: usize = line.objects.iter().map(|o| o.points).sum();
    let removed: usize = line.objects.iter().map(|o| o.removed_scan_points).sum();
    if line.base_points + object_points < removed
        || line.points != line.base_points - removed + object_points
    {
        problems.push(format!(
            "scan {scan}: {} points recorded, but {} base points - {removed} removed + \
             {object_points} object points",
            line.points, line.base_points
        ));
    }
    // Object points stand where the sensor would have written them (§6), among the scan's.
    let mut found: BTreeMap<u16, usize> = BTreeMap::new();
    let mut max_other = 0u16;
    for l in &labels {
        if l.semantic() == anomaly {
            *found.entry(l.instance()).or_insert(0) += 1;
        } else {
            max_other = max_other.max(l.instance());
        }
    }
    let recorded: BTreeMap<u16, usize> = line
        .objects
        .iter()
        .map(|o| (o.instance, o.points))
        .collect();
    if recorded.len() != line.objects.len() {
        problems.push(format!("scan {scan}: two objects share an instance id"));
    }
    if found != recorded {
        problems.push(format!(
            "scan {scan}: anomaly points by instance {found:?}, insertions.jsonl records {recorded:?}"
        ));
    }
    for o in &line.objects {
        if o.instance <= max_other {
            problems.push(format!(
                "scan {scan}: object instance {} is not fresh (the scan already uses up to {max_other})",
                o.instance
            ));
        }
    }
    problems
}

/// Up to `n` scans spread evenly over the run, those with objects first (they exercise every
/// stage), then scans without objects if there is room.
fn sample_scans(
    base: &[ScanRef],
    lines: &BTreeMap<String, &InsertionLine>,
    n: usize,
) -> Vec<ScanRef> {
    let (with, without): (Vec<&ScanRef>, Vec<&ScanRef>) = base
        .iter()
        .filter(|s| lines.contains_key(&s.key()))
        .partition(|s| !lines[&s.key()].objects.is_empty());
    let spread = |v: &[&ScanRef], k: usize| -> Vec<ScanRef> {
        (0..k).map(|i| v[i * v.len() / k].clone()).collect()
    };
    let k_with = n.min(with.len());
    let mut out = spread(&with, k_with);
    out.extend(spread(&without, (n - k_with).min(without.len())));
    out.sort();
    out
}

fn compare_regenerated(
    s: &ScanRef,
    again: &ScanRecord,
    sums: &BTreeMap<String, String>,
    line: Option<&&InsertionLine>,
) -> Vec<String> {
    let key = s.key();
    let (bin, label) = crate::generate::relative_output_paths(&s.sequence, &s.id);
    let mut out = Vec::new();
    for (path, got) in [(&bin, &again.scan_sha256), (&label, &again.label_sha256)] {
        if sums.get(path) != Some(got) {
            out.push(format!(
                "scan {key}: re-generated {path} hashes to {got}, SHA256SUMS says {}",
                sums.get(path).map_or("nothing", String::as_str)
            ));
        }
    }
    if let Some(line) = line {
        if again.insertion_line() != **line {
            out.push(format!(
                "scan {key}: re-generated record differs from insertions.jsonl"
            ));
        }
    }
    out
}
