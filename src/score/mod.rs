//! `lidar-ood score`: STU-compatible point-level, range-binned, object-level and semantic
//! metrics for one or more methods (§8).

mod buckets;
pub mod cluster;
pub mod curve;
mod huge_pages;
pub mod miou;
pub mod object;
pub mod predictions;
pub mod table;
mod text_scores;

use std::ops::Range;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::io::{map_labeled_scan, read_labeled_scan, read_labels_for, Label, Point};
use crate::layout::{list_scans, ScanRef};
use crate::manifest::{BaseLayout, LabelTable};

use buckets::Buckets;
use cluster::{cluster, Clustering, ThresholdRule};
use curve::{bucketed_metrics, key, tag, PointMetrics};
use miou::{Confusion, SemanticMetrics};
use object::{match_scan, object_metrics, ObjectCounts, ObjectMetrics};
use predictions::{read_scores, scan_scores, Method};

pub const MIN_RANGE_M: f32 = 2.5;
pub const MAX_RANGE_M: f32 = 50.0;
/// A scan is scored only with at least this many anomaly points (STU), and instances under
/// it are not counted as FN/FP.
pub const MIN_POINTS: u64 = 5;
pub const RANGE_BINS: [(f32, f32); 5] = [
    (2.5, 10.0),
    (10.0, 20.0),
    (20.0, 30.0),
    (30.0, 40.0),
    (40.0, 50.0),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// Skip scans with fewer than 5 anomaly points in range (the STU script).
    Stu,
    /// Score every scan.
    AllScans,
}

impl std::str::FromStr for Protocol {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "stu" => Ok(Protocol::Stu),
            "all-scans" => Ok(Protocol::AllScans),
            _ => Err(Error::usage(format!(
                "protocol {s:?}: expected \"stu\" or \"all-scans\""
            ))),
        }
    }
}

/// The dataset side of scoring.
pub struct Dataset {
    pub root: PathBuf,
    pub anomaly_label: u16,
    pub scans: Vec<ScanRef>,
    pub labels: LabelTable,
}

impl Dataset {
    /// A generated OoD folder (anomaly label and sequences from its `dataset.json`), or any
    /// SemanticKITTI-layout folder with an explicit anomaly label.
    /// `labels` is used unless the dataset records its own label table.
    pub fn open(root: &Path, anomaly_label: Option<u16>, mut labels: LabelTable) -> Result<Self> {
        let (label, sequences) = match crate::dataset::DatasetJson::read_if_present(root)? {
            Some(ds) => {
                labels = ds.labels(root)?;
                (
                    anomaly_label.unwrap_or(ds.anomaly_label),
                    Some(ds.identity.sequences),
                )
            }
            None => {
                let l = anomaly_label.ok_or_else(|| {
                    Error::invalid(
                        root,
                        "no dataset.json here: pass --anomaly-label (2 for STU and SemanticKITTI-OoD)",
                    )
                })?;
                (l, None)
            }
        };
        let scans = list_scans(root, BaseLayout::Semantickitti, sequences.as_deref())?;
        if scans.is_empty() {
            return Err(Error::invalid(root, "dataset has no scans"));
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            anomaly_label: label,
            scans,
            labels,
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RangeBin {
    pub range_m: [f32; 2],
    /// null where the bin holds no anomaly point.
    pub ap: Option<f64>,
    pub positives: u64,
    pub negatives: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    pub name: String,
    pub path: PathBuf,
    #[serde(flatten)]
    pub point: PointMetrics,
    pub range_ap: Vec<RangeBin>,
    pub object: Option<ObjectMetrics>,
    /// Where the object level's instances came from.
    pub instances: Option<InstanceSource>,
    pub semantic: Option<SemanticMetrics>,
    pub scans_scored: usize,
}

/// The predicted instances the object-level metrics used.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "from", rename_all = "kebab-case")]
pub enum InstanceSource {
    /// Instance label files (`--instances`).
    Files { path: PathBuf },
    /// Clustered from the point scores (`--instances-from-scores`), at this threshold.
    Scores {
        #[serde(flatten)]
        clustering: Clustering,
        threshold: f64,
    },
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub dataset: PathBuf,
    pub anomaly_label: u16,
    pub protocol: Protocol,
    pub scans: usize,
    pub methods: Vec<MethodResult>,
}

/// A whole `score` call: the dataset, each method's predictions (and instance folders, paired
/// in order), how instances are made from scores for the others. The CLI and the Python
/// package both score through it.
pub struct ScoreRequest {
    pub dataset: PathBuf,
    pub predictions: Vec<PathBuf>,
    pub instances: Vec<PathBuf>,
    pub clustering: Option<Clustering>,
    pub protocol: Protocol,
    /// Overrides the dataset's (needed for a folder without `dataset.json`).
    pub anomaly_label: Option<u16>,
    /// The label table of a folder without `dataset.json`.
    pub labels: LabelTable,
}

impl ScoreRequest {
    pub fn run(&self) -> Result<Report> {
        if self.instances.len() > self.predictions.len() {
            return Err(Error::usage("more --instances than --predictions"));
        }
        let ds = Dataset::open(&self.dataset, self.anomaly_label, self.labels.clone())?;
        let methods = self
            .predictions
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let mut m = Method::new(p, self.instances.get(k).cloned())?;
                m.clustering = self.clustering;
                Ok(m)
            })
            .collect::<Result<Vec<_>>>()?;
        score(&ds, &methods, self.protocol)
    }
}

/// What one scan contributes to one method, beside its points.
struct Partial {
    objects: Option<ObjectCounts>,
    confusion: Option<Confusion>,
    scored: bool,
}

/// A worker's share of the scans: its point pools, one per method, filled in place (a pool is
/// a multiset: which worker pooled a point, in which order, changes nothing once it is
/// sorted), and the other counts of each of its scans, by scan index.
struct Share {
    pools: Vec<PointPools>,
    scans: Vec<(usize, Vec<Partial>)>,
    buf: ScanBuffers,
}

impl Share {
    fn new(methods: usize) -> Self {
        Share {
            pools: (0..methods).map(|_| PointPools::new()).collect(),
            scans: Vec::new(),
            buf: ScanBuffers::default(),
        }
    }

    fn join(mut self, other: Share) -> Share {
        for (mine, theirs) in self.pools.iter_mut().zip(other.pools) {
            mine.append(theirs);
        }
        self.scans.extend(other.scans);
        self
    }
}

/// Score every method on the dataset in one streaming pass over the scans.
pub fn score(ds: &Dataset, methods: &[Method], protocol: Protocol) -> Result<Report> {
    if methods.is_empty() {
        return Err(Error::usage("no --predictions given"));
    }
    for m in methods {
        m.check_files(&ds.scans)?;
    }
    let n_learning = ds.labels.learning_classes.len();
    let share = ds
        .scans
        .par_iter()
        .enumerate()
        .try_fold(
            || Share::new(methods.len()),
            |mut share, (i, s)| {
                let parts = score_scan(
                    ds,
                    s,
                    methods,
                    protocol,
                    n_learning,
                    &mut share.pools,
                    &mut share.buf,
                )?;
                share.scans.push((i, parts));
                Ok(share)
            },
        )
        .try_reduce(|| Share::new(methods.len()), |a, b| Ok(a.join(b)))?;
    let Share {
        pools: method_pools,
        mut scans,
        ..
    } = share;
    // Object and confusion sums in scan order, independent of scheduling.
    scans.sort_unstable_by_key(|(i, _)| *i);

    let mut results = Vec::new();
    for (k, (m, pools)) in methods.iter().zip(method_pools).enumerate() {
        let mut objects = m.instances.as_ref().map(|_| ObjectCounts::default());
        let mut confusion = m.has_semantics.then(|| Confusion::new(n_learning));
        let mut scored = 0;
        for (_, parts) in &scans {
            let p = &parts[k];
            scored += p.scored as usize;
            if let (Some(o), Some(po)) = (objects.as_mut(), &p.objects) {
                o.merge(po);
            }
            if let (Some(c), Some(pc)) = (confusion.as_mut(), &p.confusion) {
                c.merge(pc);
            }
        }
        let (point, range_ap) = pools.metrics();
        let mut instances = m
            .instances
            .as_ref()
            .map(|p| InstanceSource::Files { path: p.clone() });
        if let (None, Some(c)) = (&m.instances, &m.clustering) {
            let threshold = match c.rule {
                ThresholdRule::Fixed(t) => Some(t),
                ThresholdRule::AtFpr95 => point.threshold,
            };
            if let Some(t) = threshold {
                objects = Some(objects_from_scores(ds, m, protocol, c, t)?);
                instances = Some(InstanceSource::Scores {
                    clustering: *c,
                    threshold: t,
                });
            }
        }
        results.push(MethodResult {
            name: m.name.clone(),
            path: m.root.clone(),
            point,
            range_ap,
            object: objects.as_ref().map(object_metrics),
            instances,
            semantic: confusion.map(|c| c.metrics(&ds.labels.learning_classes)),
            scans_scored: scored,
        });
    }
    Ok(Report {
        dataset: ds.root.clone(),
        anomaly_label: ds.anomaly_label,
        protocol,
        scans: ds.scans.len(),
        methods: results,
    })
}

/// Object counts of a method whose instances are clustered from its scores: per scored scan,
/// the points with score above `threshold` (>= for the FPR@95 rule, > for a fixed one, as
/// STU's script) within 2.5–50 m are clustered, then matched as instance files would be.
fn objects_from_scores(
    ds: &Dataset,
    m: &Method,
    protocol: Protocol,
    c: &Clustering,
    threshold: f64,
) -> Result<ObjectCounts> {
    let per_scan: Vec<ObjectCounts> = ds
        .scans
        .par_iter()
        .map(|s| -> Result<ObjectCounts> {
            let (points, labels) = read_labeled_scan(&s.scan, &s.labels)?;
            let Some(bin) = evaluated_bins(
                points.len(),
                |k| stu_range(&points[k]),
                |k| labels[k].semantic(),
                ds.anomaly_label,
                protocol,
            ) else {
                return Ok(ObjectCounts::default());
            };
            let in_range = |k: usize| range_bin(stu_range(&points[k])) != NOT_EVALUATED;
            let evaluated = |k: usize| bin[k] != NOT_EVALUATED;
            let anomaly = |k: usize| labels[k].semantic() == ds.anomaly_label;
            let scores = read_scores(&m.score_path(s)?, points.len())?;
            let above = |k: usize| match c.rule {
                ThresholdRule::Fixed(_) => scores[k] as f64 > threshold,
                ThresholdRule::AtFpr95 => scores[k] as f64 >= threshold,
            };
            let members: Vec<usize> = (0..points.len())
                .filter(|&k| in_range(k) && above(k))
                .collect();
            let xyz: Vec<[f32; 3]> = members
                .iter()
                .map(|&k| [points[k][0], points[k][1], points[k][2]])
                .collect();
            let mut instance = vec![0u32; points.len()];
            for (&k, l) in members.iter().zip(cluster(&xyz, c.radius_m, c.min_points)) {
                instance[k] = l;
            }
            let idx: Vec<usize> = (0..points.len()).filter(|&k| evaluated(k)).collect();
            let ga: Vec<bool> = idx.iter().map(|&k| anomaly(k)).collect();
            let gi: Vec<u32> = idx.iter().map(|&k| labels[k].instance() as u32).collect();
            let pa: Vec<bool> = idx.iter().map(|&k| instance[k] != 0).collect();
            let pi: Vec<u32> = idx.iter().map(|&k| instance[k]).collect();
            Ok(match_scan(&ga, &gi, &pa, &pi, MIN_POINTS))
        })
        .collect::<Result<_>>()?;
    let mut total = ObjectCounts::default();
    for c in &per_scan {
        total.merge(c);
    }
    Ok(total)
}

/// The STU evaluation of one scan of `n` points: each point's `RANGE_BINS` index, or
/// `NOT_EVALUATED` for an unlabelled point or one outside 2.5–50 m; None when the protocol skips
/// the scan (fewer than 5 evaluated anomaly points under `stu`). Ranges are asked for only as
/// needed (a skipped scan needs its anomaly points' alone).
pub fn evaluated_bins(
    n: usize,
    range: impl Fn(usize) -> f32,
    semantic: impl Fn(usize) -> u16,
    anomaly_label: u16,
    protocol: Protocol,
) -> Option<Vec<u8>> {
    is_scored(n, &range, &semantic, anomaly_label, protocol).then(|| bins(n, range, semantic))
}

/// Each of `n` points' `evaluated_bin`.
fn bins(n: usize, range: impl Fn(usize) -> f32, semantic: impl Fn(usize) -> u16) -> Vec<u8> {
    (0..n)
        .map(|k| evaluated_bin(range(k), semantic(k)))
        .collect()
}

/// Whether the protocol scores a scan of `n` points: under `stu`, only with at least 5
/// evaluated anomaly points (the ranges of its anomaly points alone are asked for).
fn is_scored(
    n: usize,
    range: impl Fn(usize) -> f32,
    semantic: impl Fn(usize) -> u16,
    anomaly_label: u16,
    protocol: Protocol,
) -> bool {
    let n_anomaly = (0..n)
        .filter(|&k| semantic(k) == anomaly_label && range_bin(range(k)) != NOT_EVALUATED)
        .count() as u64;
    protocol != Protocol::Stu || n_anomaly >= MIN_POINTS
}

/// A point's `RANGE_BINS` index, or `NOT_EVALUATED` (unlabelled, or outside 2.5–50 m).
#[inline]
fn evaluated_bin(range: f32, semantic: u16) -> u8 {
    if semantic == 0 {
        NOT_EVALUATED
    } else {
        range_bin(range)
    }
}

/// The point-level pool of one method: the float32 score key of each evaluated point with its
/// tag (anomaly or not, range bin), 4 bytes a point, kept by the bucket of the curve's sort
/// (`buckets::Buckets`). `score`, `audit` and the Python `PointMetrics` all pool through it.
#[derive(Debug, Clone, Default)]
pub struct PointPools {
    /// The points, in parts: points are added to the last, and a pool appended brings its
    /// own parts along, so that joining the workers' pools copies no point.
    parts: Vec<Buckets>,
    /// How many points carry each tag.
    per_tag: [u64; 16],
}

impl PointPools {
    pub fn new() -> Self {
        Self::default()
    }

    /// One scan's points, with their bins from [`evaluated_bins`] and their scores.
    pub fn add(&mut self, bin: &[u8], anomaly: impl Fn(usize) -> bool, scores: &[f32]) {
        self.add_blocks(bin.len().min(scores.len()), |r, keys, tags| {
            for (i, k) in r.enumerate() {
                keys[i] = key(scores[k]);
                tags[i] = tag(anomaly(k), bin[k]);
            }
        });
    }

    /// One scan's points with their labels and scores, each point's bin worked out as it is
    /// pooled (the loop `score` runs on every point of a scored scan: no bin vector, no
    /// per-point closure, no branch; the compiler runs it four points at a time).
    pub fn add_scan(
        &mut self,
        points: &[Point],
        labels: &[Label],
        anomaly_label: u16,
        scores: &[f32],
    ) {
        let edges = squared_edges();
        let n = points.len().min(labels.len()).min(scores.len());
        self.add_blocks(n, |r, keys, tags| {
            let (p, l, s) = (&points[r.clone()], &labels[r.clone()], &scores[r]);
            for i in 0..p.len() {
                let semantic = l[i].semantic();
                let bin = edges.bin(stu_range_squared(&p[i]));
                let bin = if semantic == 0 { NOT_EVALUATED } else { bin };
                keys[i] = key(s[i]);
                tags[i] = tag(semantic == anomaly_label, bin);
            }
        });
    }

    /// Points already tagged, `tags[k]` the tag of `keys[k]` (those tagged `NOT_EVALUATED`
    /// left out, as [`PointPools::add`] leaves them).
    pub fn add_tagged(&mut self, keys: &[u32], tags: &[u8]) {
        assert_eq!(keys.len(), tags.len(), "a tag a key");
        self.add_blocks(keys.len(), |r, k, t| {
            k.copy_from_slice(&keys[r.clone()]);
            t.copy_from_slice(&tags[r]);
        });
    }

    /// Pool `n` points a block at a time: `fill(range, keys, tags)` writes the key and tag of
    /// each point of the range (a point not evaluated is tagged `tag(side, NOT_EVALUATED)`,
    /// which is `NOT_EVALUATED`: all its bits are set) in a loop the compiler can vectorise,
    /// then the evaluated ones are moved to the front of the block, each written there and the
    /// front moved past it only if it is evaluated (no branch, one cursor in a register), and
    /// put in their buckets.
    #[inline(always)]
    fn add_blocks(&mut self, n: usize, mut fill: impl FnMut(Range<usize>, &mut [u32], &mut [u8])) {
        const BLOCK: usize = 2048;
        let (mut block_keys, mut block_tags) = ([0u32; BLOCK], [0u8; BLOCK]);
        if self.parts.is_empty() {
            self.parts.push(Buckets::default());
        }
        let last = self.parts.last_mut().expect("a part");
        for from in (0..n).step_by(BLOCK) {
            let m = BLOCK.min(n - from);
            let (bk, bt) = (&mut block_keys[..m], &mut block_tags[..m]);
            fill(from..from + m, bk, bt);
            let mut end = 0;
            for i in 0..m {
                let (k, t) = (bk[i], bt[i]);
                bk[end] = k;
                bt[end] = t;
                end += usize::from(t != NOT_EVALUATED);
            }
            last.extend(&bk[..end], &bt[..end]);
            count_tags(&bt[..end], &mut self.per_tag);
        }
    }

    /// Move another's points in, its buffers and not copies of them (a pool is a multiset:
    /// the order of appends changes nothing).
    pub fn append(&mut self, other: PointPools) {
        self.parts.extend(other.parts);
        for (a, b) in self.per_tag.iter_mut().zip(other.per_tag) {
            *a += b;
        }
    }

    /// The pooled metrics and the AP of each range bin, from one sort of all the pool's keys
    /// (the pool stays as it is: more points may be added afterwards).
    pub fn metrics(&self) -> (PointMetrics, Vec<RangeBin>) {
        let bins = RANGE_BINS.len();
        let parts: Vec<&Buckets> = self.parts.iter().collect();
        let (pooled, bin_ap) = bucketed_metrics(&parts, &self.per_tag, bins);
        let range_ap = (0..bins)
            .zip(bin_ap)
            .map(|(b, ap)| RangeBin {
                range_m: [RANGE_BINS[b].0, RANGE_BINS[b].1],
                ap,
                positives: self.per_tag[tag(true, b as u8) as usize],
                negatives: self.per_tag[tag(false, b as u8) as usize],
            })
            .collect();
        (pooled, range_ap)
    }
}

/// Add how many of `tags` carry each tag to `per_tag`: four counts in turn, so that a run of
/// one tag (neighbouring points share a bin) is not one chain of increments of one counter.
fn count_tags(tags: &[u8], per_tag: &mut [u64; 16]) {
    let mut counts = [[0u64; 16]; 4];
    let mut quads = tags.chunks_exact(4);
    for q in &mut quads {
        for (c, &t) in counts.iter_mut().zip(q) {
            c[usize::from(t & 15)] += 1;
        }
    }
    for &t in quads.remainder() {
        counts[0][usize::from(t & 15)] += 1;
    }
    for c in counts {
        for (a, b) in per_tag.iter_mut().zip(c) {
            *a += b;
        }
    }
}

pub(crate) const NOT_EVALUATED: u8 = u8::MAX;

/// Where the range bins after the first start.
const BIN_STARTS_M: [f32; 4] = [10.0, 20.0, 30.0, 40.0];

/// The `RANGE_BINS` index of a range, or `NOT_EVALUATED` outside [2.5, 50] m (and for NaN).
/// Counted rather than branched: neighbouring points of a scan fall in different bins.
#[inline]
fn range_bin(r: f32) -> u8 {
    let inside = (MIN_RANGE_M..=MAX_RANGE_M).contains(&r);
    let bin = BIN_STARTS_M.iter().map(|&e| u8::from(r >= e)).sum::<u8>();
    if inside {
        bin
    } else {
        NOT_EVALUATED
    }
}

/// ‖xyz‖ in float32 as numpy computes it for the STU script.
#[inline]
pub fn stu_range(p: &Point) -> f32 {
    stu_range_squared(p).sqrt()
}

/// ‖xyz‖², the float32 whose square root is [`stu_range`].
#[inline]
fn stu_range_squared(p: &Point) -> f32 {
    p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
}

/// [`range_bin`]'s edges as squared ranges: `bin(x)` is `range_bin(x.sqrt())` for every
/// float32 x, without the square root (the pooling loop's slowest step). Float32's square root
/// is correctly rounded, so it never decreases as x grows, and "its root is at least r" holds
/// from one float32 on: the edge, found by bisection on the bits with the same square root.
struct SquaredEdges {
    /// The least x whose root is at least 2.5 m.
    min: f32,
    /// The least x whose root is above 50 m.
    beyond_max: f32,
    /// The least x whose root is at least 10, 20, 30 and 40 m.
    bins: [f32; 4],
}

impl SquaredEdges {
    #[inline]
    fn bin(&self, x: f32) -> u8 {
        let bin = self.bins.iter().map(|&e| u8::from(x >= e)).sum::<u8>();
        // NaN is neither: not evaluated, as range_bin has it.
        if x >= self.min && x < self.beyond_max {
            bin
        } else {
            NOT_EVALUATED
        }
    }
}

fn squared_edges() -> &'static SquaredEdges {
    static EDGES: std::sync::OnceLock<SquaredEdges> = std::sync::OnceLock::new();
    EDGES.get_or_init(|| {
        // The least non-negative float32 x for which `holds(x.sqrt())`, a property that
        // once true stays true as x grows.
        let least = |holds: &dyn Fn(f32) -> bool| {
            let (mut lo, mut hi) = (0u32, f32::INFINITY.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if holds(f32::from_bits(mid).sqrt()) {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            f32::from_bits(lo)
        };
        SquaredEdges {
            min: least(&|r| r >= MIN_RANGE_M),
            beyond_max: least(&|r| r > MAX_RANGE_M),
            bins: BIN_STARTS_M.map(|e| least(&|r| r >= e)),
        }
    })
}

/// A worker's buffer for parsed scores, reused from scan to scan: no allocation, zeroing or
/// page faults per scan (scans, labels and `.bin` scores are read in place).
#[derive(Default)]
struct ScanBuffers {
    scores: Vec<f32>,
}

fn score_scan(
    ds: &Dataset,
    s: &ScanRef,
    methods: &[Method],
    protocol: Protocol,
    n_learning: usize,
    pools: &mut [PointPools],
    buf: &mut ScanBuffers,
) -> Result<Vec<Partial>> {
    let (points, labels) = map_labeled_scan(&s.scan, &s.labels)?;
    let (points, labels): (&[Point], &[Label]) = (&points, &labels);
    let anomaly = |l: &Label| l.semantic() == ds.anomaly_label;
    let range = |k: usize| stu_range(&points[k]);
    let semantic = |k: usize| labels[k].semantic();
    let scored = is_scored(points.len(), range, semantic, ds.anomaly_label, protocol);
    // Instances are matched on the evaluated points: their bins, once for all methods.
    let bin: Vec<u8> = if scored && methods.iter().any(|m| m.instances.is_some()) {
        bins(points.len(), range, semantic)
    } else {
        Vec::new()
    };
    let evaluated = |k: usize| bin[k] != NOT_EVALUATED;

    let mut out = Vec::with_capacity(methods.len());
    for (m, pools) in methods.iter().zip(pools.iter_mut()) {
        let path = m.score_path(s)?;
        // A skipped scan's scores are read and checked too (count, parse, finiteness): a bad
        // file is an error whichever scan it belongs to.
        let scores = scan_scores(&path, points.len(), &mut buf.scores)?;
        if scored {
            pools.add_scan(points, labels, ds.anomaly_label, &scores);
        }
        let mut objects = None;
        if let Some(p) = m.instance_path(s) {
            let pred = read_labels_for(&p, "instance labels", &s.scan, points.len())?;
            if scored {
                let idx: Vec<usize> = (0..points.len()).filter(|&k| evaluated(k)).collect();
                let ga: Vec<bool> = idx.iter().map(|&k| anomaly(&labels[k])).collect();
                let gi: Vec<u32> = idx.iter().map(|&k| labels[k].instance() as u32).collect();
                let pa: Vec<bool> = idx.iter().map(|&k| pred[k].semantic() == 1).collect();
                let pi: Vec<u32> = idx.iter().map(|&k| pred[k].instance() as u32).collect();
                objects = Some(match_scan(&ga, &gi, &pa, &pi, MIN_POINTS));
            } else {
                objects = Some(ObjectCounts::default());
            }
        }
        let confusion = if m.has_semantics {
            let p = m.semantic_path(s);
            let pred = read_labels_for(&p, "semantic predictions", &s.scan, points.len())?;
            let mut c = Confusion::new(n_learning);
            for (pl, gl) in pred.iter().zip(labels) {
                c.add(
                    ds.labels.learning(pl.semantic()),
                    ds.labels.learning(gl.semantic()),
                );
            }
            Some(c)
        } else {
            None
        };
        out.push(Partial {
            objects,
            confusion,
            scored,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pools' metrics are those of the evaluated points' keys gathered into plain runs by
    /// bin and side: scans pooled three ways, one pool appended to another, past the arena's
    /// first growths (3.3 M points).
    #[test]
    fn pooled_points_score_as_their_runs_by_bin_and_side() {
        let mut next = crate::score::curve::tests::xorshift(0x9e37_79b9_7f4a_7c15);
        let (mut pos, mut neg) = (vec![Vec::new(); 5], vec![Vec::new(); 5]);
        let (mut a, mut b) = (PointPools::new(), PointPools::new());
        for scan in 0..13 {
            let n = 250_000 + scan * 7;
            let points: Vec<Point> = (0..n)
                .map(|_| {
                    let r = (next() % 60_000) as f32 / 1000.0; // 0-60 m: some out of range
                    [r * 0.6, r * 0.8, 0.0, 0.0]
                })
                .collect();
            let labels: Vec<Label> = (0..n)
                .map(|_| match next() % 100 {
                    0..=4 => Label(0),         // unlabelled: not evaluated
                    5..=7 => Label::new(2, 1), // anomaly
                    _ => Label(40),
                })
                .collect();
            let scores: Vec<f32> = (0..n).map(|_| (next() % 4096) as f32 / 4096.0).collect();
            let bins = bins(n, |k| stu_range(&points[k]), |k| labels[k].semantic());
            for k in 0..n {
                if bins[k] != NOT_EVALUATED {
                    let side = if labels[k].semantic() == 2 {
                        &mut pos
                    } else {
                        &mut neg
                    };
                    side[bins[k] as usize].push(key(scores[k]));
                }
            }
            let pool = if scan % 2 == 0 { &mut a } else { &mut b };
            match scan % 4 {
                0 => pool.add_scan(&points, &labels, 2, &scores),
                1 | 2 => pool.add(&bins, |k| labels[k].semantic() == 2, &scores),
                _ => {
                    let keys: Vec<u32> = scores.iter().map(|&v| key(v)).collect();
                    let tags: Vec<u8> = (0..n)
                        .map(|k| tag(labels[k].semantic() == 2, bins[k]))
                        .collect();
                    pool.add_tagged(&keys, &tags);
                }
            }
        }
        a.append(b);
        let p: Vec<&[u32]> = pos.iter().map(Vec::as_slice).collect();
        let n: Vec<&[u32]> = neg.iter().map(Vec::as_slice).collect();
        let (want, want_ap) = curve::point_metrics_by_run(&p, &n, true);
        let (got, bins) = a.metrics();
        assert_eq!(got, want);
        for (k, bin) in bins.iter().enumerate() {
            assert_eq!(
                bin.ap.map(f64::to_bits),
                want_ap[k].map(f64::to_bits),
                "bin {k}"
            );
            assert_eq!(bin.positives, pos[k].len() as u64, "bin {k}");
            assert_eq!(bin.negatives, neg[k].len() as u64, "bin {k}");
        }
    }

    #[test]
    fn range_bin_is_the_range_bins_table() {
        let by_table = |r: f32| {
            RANGE_BINS
                .iter()
                .position(|&(lo, hi)| r >= lo && (r < hi || (hi == MAX_RANGE_M && r <= hi)))
                .map_or(NOT_EVALUATED, |b| b as u8)
        };
        let mut rs = vec![f32::NAN, -1.0, 0.0, 2.4999, 50.0001, 1e9];
        for &(lo, hi) in &RANGE_BINS {
            for r in [lo, hi, (lo + hi) / 2.0] {
                rs.extend([
                    r,
                    f32::from_bits(r.to_bits() - 1),
                    f32::from_bits(r.to_bits() + 1),
                ]);
            }
        }
        for r in rs {
            assert_eq!(range_bin(r), by_table(r), "range {r}");
        }
    }

    #[test]
    fn a_squared_range_falls_in_the_bin_of_its_root() {
        let edges = squared_edges();
        let mut xs = vec![
            0.0,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::MAX,
            f32::MIN_POSITIVE,
        ];
        // Every float32 within 100,000 steps of each edge's square, where a root rounds onto
        // or off the edge.
        for r in [MIN_RANGE_M, MAX_RANGE_M].iter().chain(&BIN_STARTS_M) {
            let bits = (r * r).to_bits();
            xs.extend((bits - 100_000..bits + 100_000).map(f32::from_bits));
        }
        // And squared ranges from 0 to 60 m, at random.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        xs.extend((0..1_000_000).map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 3600.0
        }));
        for x in xs {
            assert_eq!(
                edges.bin(x),
                range_bin(x.sqrt()),
                "x {x}, root {}",
                x.sqrt()
            );
        }
        // The edges are not the plain squares: some float32 below 10² has a root of 10.
        assert!(edges.bins[0] < 100.0, "{}", edges.bins[0]);
    }
}
