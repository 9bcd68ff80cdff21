//! `lidar-ood audit`: how well a rule of one line finds a dataset's anomalies from what the
//! sensor writes alone (values, order, spacing, smoothness), not from shape. A benchmark is only
//! as valid as the hardest way to solve it: each detector here is a method anyone could submit,
//! scored by the code that scores every method (`score::PointPools`, the STU protocol), so its
//! row reads beside a published method's.
//!
//! Each detector sees one output scan at a time, its points in file order, and gives every
//! point a score; higher = more anomalous in the detector's own direction. A rule may work
//! either way round (an inserted point may be too regular or too irregular), so each is scored
//! both ways and the better one is reported, with its sign.
//!
//! With a base (`audit_objects`), each object is also compared with the real objects of the
//! same base scans by what the sensor did to it (`objects`, `compare`).

pub mod compare;
pub mod figures;
pub mod interval;
pub mod objects;

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use rayon::prelude::*;
use serde::Serialize;

use crate::error::Result;
use crate::io::{read_labeled_scan, write_atomic_hashed, Label, Point};
use crate::rings::SweepMotion;
use crate::score::curve::PointMetrics;
use crate::score::curve::{is_positive, key, tag};
use crate::score::{evaluated_bins, stu_range, Dataset, PointPools, Protocol};

/// One trivial detector: its name, the rule in words, and the rule.
pub struct Detector {
    pub name: &'static str,
    pub rule: &'static str,
    score: Rule,
}

/// What a rule reads of a scan.
#[derive(Clone, Copy)]
enum Rule {
    /// Its points alone.
    Points(fn(&[Point]) -> Vec<f32>),
    /// Its points and the sweep's motion read off them (`ScanMotion`).
    WithMotion(fn(&[Point], &ScanMotion) -> Vec<f32>),
}

impl Rule {
    fn score(self, points: &[Point], motion: &ScanMotion) -> Vec<f32> {
        match self {
            Rule::Points(f) => f(points),
            Rule::WithMotion(f) => f(points, motion),
        }
    }
}

/// The sweep's motion as a method would read it from one scan's file alone (the rings of its
/// point order, `rings::sweep_motion`), where it explains the rings: fitted once per scan
/// (about 30 ms) for every rule that reads it, each rule being its own pass over the scans.
struct ScanMotion<'a> {
    points: &'a [Point],
    fitted: &'a OnceLock<Option<SweepMotion>>,
}

impl ScanMotion<'_> {
    fn get(&self) -> Option<&SweepMotion> {
        self.fitted
            .get_or_init(|| {
                let sensor = crate::rings::estimate(self.points).ok()?;
                crate::rings::sweep_motion(self.points, &sensor).filter(|m| m.explains_the_rings())
            })
            .as_ref()
    }
}

/// The detectors `audit` runs, each of one line of thought.
pub fn detectors() -> Vec<Detector> {
    vec![
        Detector {
            name: "intensity-rarity",
            rule: "1 / how many points of the scan share this exact intensity value",
            score: Rule::Points(intensity_rarity),
        },
        Detector {
            name: "file-position",
            rule: "position in the file / its length",
            score: Rule::Points(file_position),
        },
        Detector {
            name: "azimuth-gap-regularity",
            rule: "-| gap to the next point's azimuth - gap from the previous one | (file order)",
            score: Rule::Points(azimuth_gap_regularity),
        },
        Detector {
            name: "half-step",
            rule: "no file-order neighbour half a step away in azimuth (0.3-0.7 of the scan's \
                   median gap): real rings fire at half steps now and then",
            score: Rule::Points(no_half_step),
        },
        Detector {
            name: "step-and-a-half",
            rule: "a file-order neighbour a step and a half away in azimuth (1.3-1.7 of the \
                   scan's median gap): real rings almost never show one",
            score: Rule::Points(step_and_a_half),
        },
        Detector {
            name: "smoothness",
            rule: "-distance from the chord of its two file-order neighbours",
            score: Rule::Points(smoothness),
        },
        Detector {
            name: "zero-intensity",
            rule: "intensity is not exactly 0",
            score: Rule::Points(nonzero_intensity),
        },
        Detector {
            name: "intensity-for-range",
            rule: "| intensity - the scan's median intensity at that range (1 m bins) |",
            score: Rule::Points(intensity_for_range),
        },
        Detector {
            name: "low-elevation",
            rule: "-elevation angle: geometry, not an artifact (objects stand on the ground, \
                   where the lower beams look); the floor for file position",
            score: Rule::Points(low_elevation),
        },
        Detector {
            name: "ring-residual",
            rule: "|elevation - the nearest of the rings read off the file| (its point order, \
                   the sweep's motion): how far off the sensor's beams a point lies",
            score: Rule::WithMotion(ring_residual),
        },
        Detector {
            name: "firing-order",
            rule: "a file-order neighbour a quarter step or more back along the turn, in the \
                   azimuth the sensor fired at (seen from where it was, the sweep's motion): \
                   a sensor writes its returns as it fires them",
            score: Rule::WithMotion(steps_back_in_firing_order),
        },
        Detector {
            name: "depth-edge-gap",
            rule: "a file-order neighbour more than 1 m nearer or farther under 0.75 of a step \
                   away, in the azimuth the sensor fired at (seen from where it was): at a \
                   depth edge a sensor's next return comes its own step on",
            score: Rule::WithMotion(close_depth_edge),
        },
        Detector {
            name: "intensity-step",
            rule: "distance of the intensity from the nearest multiple of the smallest step \
                   between the values holding 90 % of the scan's points",
            score: Rule::Points(intensity_off_step),
        },
    ]
}

fn intensity_rarity(points: &[Point]) -> Vec<f32> {
    let mut count: HashMap<u32, u32> = HashMap::new();
    for p in points {
        *count.entry(p[3].to_bits()).or_insert(0) += 1;
    }
    points
        .iter()
        .map(|p| 1.0 / count[&p[3].to_bits()] as f32)
        .collect()
}

fn file_position(points: &[Point]) -> Vec<f32> {
    let n = points.len().max(1) as f64;
    (0..points.len()).map(|i| (i as f64 / n) as f32).collect()
}

fn azimuth(p: &Point) -> f64 {
    (p[1] as f64).atan2(p[0] as f64)
}

/// The signed azimuth step from `a` to `b`, within (-π, π].
fn step(a: f64, b: f64) -> f64 {
    let d = (b - a).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

/// Each inner point with its two file-order neighbours; an end point scores as its neighbour.
fn with_neighbours(points: &[Point], f: impl Fn(&Point, &Point, &Point) -> f64) -> Vec<f32> {
    let n = points.len();
    if n < 3 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| {
            let b = i.clamp(1, n - 2);
            f(&points[b - 1], &points[b], &points[b + 1]) as f32
        })
        .collect()
}

fn azimuth_gap_regularity(points: &[Point]) -> Vec<f32> {
    with_neighbours(points, |a, b, c| {
        let (g1, g2) = (step(azimuth(a), azimuth(b)), step(azimuth(b), azimuth(c)));
        -(g2 - g1).abs()
    })
}

fn no_half_step(points: &[Point]) -> Vec<f32> {
    (neighbour_steps_in(points, 0.3, 0.7).into_iter())
        .map(|h| if h { 0.0 } else { 1.0 })
        .collect()
}

fn step_and_a_half(points: &[Point]) -> Vec<f32> {
    (neighbour_steps_in(points, 1.3, 1.7).into_iter())
        .map(|h| if h { 1.0 } else { 0.0 })
        .collect()
}

/// Whether a point has a file-order neighbour `lo`-`hi` native steps away in azimuth, the
/// native step the median gap between file-order neighbours (a scan stored ring by ring fires
/// about once a step).
fn neighbour_steps_in(points: &[Point], lo: f64, hi: f64) -> Vec<bool> {
    let gaps: Vec<f64> = (points.windows(2))
        .map(|w| step(azimuth(&w[0]), azimuth(&w[1])).abs())
        .collect();
    let native = if gaps.is_empty() {
        0.0
    } else {
        let mut sorted = gaps.clone();
        let mid = sorted.len() / 2;
        *sorted.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    if native <= 1e-9 {
        return vec![false; points.len()];
    }
    let within = |g: &f64| (lo..=hi).contains(&(g / native));
    (0..points.len())
        .map(|i| (i > 0 && within(&gaps[i - 1])) || gaps.get(i).is_some_and(within))
        .collect()
}

fn smoothness(points: &[Point]) -> Vec<f32> {
    with_neighbours(points, |a, b, c| {
        let m = |k: usize| (a[k] as f64 + c[k] as f64) / 2.0 - b[k] as f64;
        -(m(0) * m(0) + m(1) * m(1) + m(2) * m(2)).sqrt()
    })
}

fn nonzero_intensity(points: &[Point]) -> Vec<f32> {
    points
        .iter()
        .map(|p| if p[3] != 0.0 { 1.0 } else { 0.0 })
        .collect()
}

fn low_elevation(points: &[Point]) -> Vec<f32> {
    points
        .iter()
        .map(|p| -((p[2] as f64).atan2((p[0] as f64).hypot(p[1] as f64)) as f32))
        .collect()
}

fn ring_residual(points: &[Point], motion: &ScanMotion) -> Vec<f32> {
    // The rings as a method would read them from the file alone, seen from where the sensor
    // was where the sweep's motion explains them; a scan whose rings cannot be read gives
    // every point the same score.
    let still = match motion.get() {
        Some(_) => None,
        None => match crate::rings::estimate(points) {
            Ok(s) => Some(s),
            Err(_) => return vec![0.0; points.len()],
        },
    };
    points
        .iter()
        .map(|p| {
            let r = match (motion.get(), &still) {
                (Some(m), _) => m.residual_deg(p),
                (None, Some(s)) => s.residual_deg(p),
                (None, None) => f64::NAN,
            };
            // A no-return at the origin has no elevation.
            if r.is_finite() {
                r as f32
            } else {
                0.0
            }
        })
        .collect()
}

/// The azimuth steps between file-order neighbours as the sensor fired them (seen from where it
/// was, where the sweep's motion explains the rings; else from the frame's origin), and the
/// turn's own signed step: the median of the steps within a few degrees (a step across a
/// ring's seam is a new turn). None if no step is that small.
fn fired_steps(points: &[Point], motion: &ScanMotion) -> Option<(Vec<f64>, f64)> {
    let fired: Vec<f64> = match motion.get() {
        Some(m) => points
            .iter()
            .map(|p| azimuth(&m.seen_from_sensor(p)))
            .collect(),
        None => points.iter().map(azimuth).collect(),
    };
    let steps: Vec<f64> = fired.windows(2).map(|w| step(w[0], w[1])).collect();
    let mut within: Vec<f64> = (steps.iter().copied())
        .filter(|d| d.abs() < NEAR_STEP_RAD)
        .collect();
    if within.is_empty() {
        return None;
    }
    let mid = within.len() / 2;
    let turn = *within.select_nth_unstable_by(mid, f64::total_cmp).1;
    Some((steps, turn))
}

/// A step of the fired azimuth at most this large is along the turn (5°).
const NEAR_STEP_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// For each point, how many of its steps to and from its file-order neighbours satisfy
/// `marked(i, step)` (`i` the step's first point): 0, 1 or 2.
fn mark_steps(n: usize, steps: &[f64], marked: impl Fn(usize, f64) -> bool) -> Vec<f32> {
    (0..n)
        .map(|i| {
            let before = i > 0 && marked(i - 1, steps[i - 1]);
            let after = steps.get(i).is_some_and(|&d| marked(i, d));
            before as u8 as f32 + after as u8 as f32
        })
        .collect()
}

fn steps_back_in_firing_order(points: &[Point], motion: &ScanMotion) -> Vec<f32> {
    let Some((steps, turn)) = fired_steps(points, motion) else {
        return vec![0.0; points.len()];
    };
    let back = |d: f64| d.abs() < NEAR_STEP_RAD && d * turn.signum() < -0.25 * turn.abs();
    // Marked or not: a point that steps back both ways is no more out of order.
    let mut marked = mark_steps(points.len(), &steps, |_, d| back(d));
    marked.iter_mut().for_each(|m| *m = m.min(1.0));
    marked
}

/// A depth edge: file-order neighbours more than this far apart in horizontal range (m).
const DEPTH_EDGE_M: f64 = 1.0;

fn close_depth_edge(points: &[Point], motion: &ScanMotion) -> Vec<f32> {
    let Some((steps, turn)) = fired_steps(points, motion) else {
        return vec![0.0; points.len()];
    };
    let range = |p: &Point| (p[0] as f64).hypot(p[1] as f64);
    mark_steps(points.len(), &steps, |i, d| {
        (range(&points[i]) - range(&points[i + 1])).abs() > DEPTH_EDGE_M
            && d.abs() < 0.75 * turn.abs()
    })
}

fn intensity_for_range(points: &[Point]) -> Vec<f32> {
    let bin = |p: &Point| (stu_range(p) as usize).min(200);
    let mut by_bin: Vec<Vec<f32>> = vec![Vec::new(); 201];
    for p in points {
        by_bin[bin(p)].push(p[3]);
    }
    let medians: Vec<f32> = by_bin
        .iter_mut()
        .map(|v| {
            if v.is_empty() {
                return 0.0;
            }
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, f32::total_cmp).1
        })
        .collect();
    points
        .iter()
        .map(|p| (p[3] - medians[bin(p)]).abs())
        .collect()
}

fn intensity_off_step(points: &[Point]) -> Vec<f32> {
    // The step is read off the values most of the scan uses (those holding 90 % of its
    // points), so a few off-step values do not hide it.
    let mut count: HashMap<u32, usize> = HashMap::new();
    for p in points {
        *count.entry(p[3].to_bits()).or_insert(0) += 1;
    }
    let mut by_count: Vec<(usize, f32)> = count
        .iter()
        .map(|(&b, &c)| (c, f32::from_bits(b)))
        .collect();
    by_count.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    let (mut covered, mut values) = (0, Vec::new());
    for (c, v) in by_count {
        if covered * 10 >= points.len() * 9 {
            break;
        }
        covered += c;
        values.push(v as f64);
    }
    values.sort_by(f64::total_cmp);
    let gap = values
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 1e-6)
        .fold(f64::INFINITY, f64::min);
    if !gap.is_finite() {
        return vec![0.0; points.len()];
    }
    points
        .iter()
        .map(|p| {
            let s = p[3] as f64 / gap;
            ((s - s.round()).abs() * gap) as f32
        })
        .collect()
}

/// One detector's result, in the better of its two directions.
#[derive(Debug, Clone, Serialize)]
pub struct DetectorResult {
    pub name: String,
    pub rule: String,
    /// +1: the rule as written; -1: its opposite scored better.
    pub direction: i8,
    #[serde(flatten)]
    pub metrics: PointMetrics,
    /// The AUROC's 95 % interval over resamples of the scans (`interval`); absent for fewer
    /// than `interval::MIN_BLOCKS` scored scans.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auroc_interval: Option<interval::AurocInterval>,
    /// Per inserted class (a generated dataset's `insertions.jsonl`), the same rule, the same
    /// way round, with only that class's points as the positives, against every negative: what
    /// the rule finds, class by class (the AUROC is their average weighted by points).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub by_class: Vec<ClassAuroc>,
}

/// One inserted class's points as a rule's only positives.
#[derive(Debug, Clone, Serialize)]
pub struct ClassAuroc {
    pub class: String,
    /// Its reflectivity in the dataset's recorded class table (§5; absent for `(unlisted)`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rho: Option<f64>,
    /// Its objects with an evaluated point in a scored scan.
    pub objects: usize,
    /// Their evaluated points.
    pub points: u64,
    pub auroc: f64,
}

/// An anomaly point whose instance `insertions.jsonl` does not list is of this class.
const UNLISTED: &str = "(unlisted)";

/// The inserted objects' classes, read from `insertions.jsonl`: a positive point's group is its
/// instance's class (the classes in name order, then `UNLISTED`).
struct InsertedClasses {
    names: Vec<String>,
    /// Each name's ρ in the recorded class table.
    rho: Vec<Option<f64>>,
    /// The table's ρ̄ (§5), with `dataset.json`.
    rho_mean: Option<f64>,
    /// Per scan (`<sequence>/<id>`): instance → class index.
    of_scan: HashMap<String, HashMap<u16, usize>>,
}

impl InsertedClasses {
    /// `None` for a folder without `insertions.jsonl` (not a generated dataset).
    fn read(root: &Path) -> Result<Option<Self>> {
        if !root.join(crate::dataset::INSERTIONS).exists() {
            return Ok(None);
        }
        let lines = crate::dataset::read_insertions(root)?;
        let names: Vec<String> = (lines.iter().flat_map(|l| &l.objects))
            .map(|o| o.class.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let index = |class: &str| names.iter().position(|n| n == class).expect("listed");
        let of_scan = (lines.iter())
            .map(|l| {
                let objects = l.objects.iter().map(|o| (o.instance, index(&o.class)));
                (l.scan.clone(), objects.collect())
            })
            .collect();
        let table = match crate::dataset::DatasetJson::read_if_present(root)? {
            Some(ds) => Some(ds.manifest(root)?.classes),
            None => None,
        };
        let rho = (names.iter())
            .map(|n| Some(table.as_ref()?.classes.iter().find(|c| &c.name == n)?.rho))
            .collect();
        Ok(Some(InsertedClasses {
            names,
            rho,
            rho_mean: table.map(|t| t.rho_mean),
            of_scan,
        }))
    }

    fn groups(&self) -> usize {
        self.names.len() + 1
    }

    fn name(&self, g: usize) -> &str {
        self.names.get(g).map_or(UNLISTED, String::as_str)
    }
}

/// What `audit` found in a dataset.
#[derive(Debug, Clone, Serialize)]
pub struct AuditReport {
    pub dataset: String,
    pub scans: usize,
    pub scans_scored: usize,
    /// The AP of a rule that knows nothing: the anomaly share of the evaluated points (%).
    pub chance_ap: f64,
    pub detectors: Vec<DetectorResult>,
    /// ρ̄ of the dataset's recorded class table (§5), beside the classes' ρ in `by_class`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rho_mean: Option<f64>,
    /// With a base: the objects against the real ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objects: Option<ObjectAudit>,
}

/// The inserted objects of a dataset against the real objects of its base scans.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectAudit {
    pub base: String,
    /// Learning classes whose instances are the real objects.
    pub real_classes: Vec<String>,
    /// Objects of fewer points are left out.
    pub min_points: usize,
    pub range_bin_m: f64,
    pub inserted: usize,
    pub real: usize,
    /// Inserted objects in a range bin without a real object: left out of the comparison.
    pub inserted_unmatched: usize,
    pub cues: Vec<compare::CueComparison>,
    pub combined: compare::Combined,
    /// The trivial rules again, on the base scans with their real objects as the positives:
    /// what each gets on objects that are real (a rule that finds those as well takes no
    /// shortcut of the generator's).
    pub real_object_rules: RealObjectRules,
    pub objects: Vec<objects::ObjectCues>,
}

/// The trivial rules on the base scans, the real objects as the positives.
#[derive(Debug, Clone, Serialize)]
pub struct RealObjectRules {
    pub scans_scored: usize,
    /// The real objects' share of the evaluated points (%).
    pub chance_ap: f64,
    pub detectors: Vec<DetectorResult>,
}

/// Compare the inserted objects of the generated dataset `dataset` with the real objects of
/// its base scans in `base`: those of `real_classes` (learning-class names), or by default the
/// classes `manifests/real-objects.toml` names for the dataset's label table.
pub fn audit_objects(
    dataset: &Path,
    base: &Path,
    real_classes: Option<Vec<String>>,
) -> Result<ObjectAudit> {
    let classes = match real_classes {
        Some(c) => c,
        None => {
            let table = crate::dataset::DatasetJson::read(dataset)?
                .manifest_file(dataset)?
                .label_table;
            crate::real_objects::real_object_classes(&table).ok_or_else(|| {
                crate::error::Error::usage(format!(
                    "manifests/real-objects.toml names no real-object classes for the label \
                     table {table}: pass --real-objects with its classes"
                ))
            })?
        }
    };
    let all = objects::dataset_objects(dataset, base, &classes)?;
    let real_object_rules = rules_on_real_objects(dataset, base, &classes)?;
    let weights = compare::range_weights(&all);
    let inserted = all.iter().filter(|o| o.inserted).count();
    let inserted_unmatched = (all.iter().zip(&weights))
        .filter(|(o, w)| o.inserted && **w == 0.0)
        .count();
    Ok(ObjectAudit {
        base: base.display().to_string(),
        real_classes: classes,
        min_points: objects::MIN_OBJECT_POINTS,
        range_bin_m: compare::RANGE_BIN_M,
        inserted,
        real: all.len() - inserted,
        inserted_unmatched,
        cues: compare::compare_cues(&all, &weights),
        combined: compare::combined(&all, &weights),
        real_object_rules,
        objects: all,
    })
}

/// Every trivial rule on the base scans of `dataset` (those `insertions.jsonl` lists), with
/// the real objects of `classes` as the positives and any point already on the anomaly label
/// left unlabelled.
fn rules_on_real_objects(
    dataset: &Path,
    base: &Path,
    classes: &[String],
) -> Result<RealObjectRules> {
    let ds = crate::dataset::DatasetJson::read(dataset)?;
    let manifest = ds.manifest(dataset)?;
    let real = crate::real_objects::real_object_labels(&manifest.labels, classes)
        .map_err(|m| crate::error::Error::usage(format!("--real-objects: {m}")))?;
    let listed: std::collections::BTreeSet<String> = (crate::dataset::read_insertions(dataset)?)
        .into_iter()
        .map(|l| l.scan)
        .collect();
    let scans = crate::layout::list_scans(base, manifest.file.base.layout, None)?
        .into_iter()
        .filter(|s| listed.contains(&s.key()))
        .collect();
    let anomaly = ds.anomaly_label;
    let on_base = Dataset {
        root: base.to_path_buf(),
        anomaly_label: anomaly,
        scans,
        labels: manifest.labels,
    };
    let relabel = |labels: &mut [Label]| {
        for l in labels {
            if real.contains(&l.semantic()) {
                *l = Label::new(anomaly, l.instance());
            } else if l.semantic() == anomaly {
                *l = Label::new(0, l.instance());
            }
        }
    };
    let (detectors, scans_scored, chance_ap) = every_rule(&on_base, None, None, relabel)?;
    Ok(RealObjectRules {
        scans_scored,
        chance_ap,
        detectors,
    })
}

/// Run every detector over `root` (a generated dataset, or any SemanticKITTI-layout folder
/// given its `dataset.json`-less manifest through `labels`), STU protocol. With
/// `predictions`, each detector's scores are also written there as a method folder
/// (`<predictions>/<detector>/sequences/<seq>/scores/<id>.bin`) that `lidar-ood score` reads.
pub fn audit(ds: &Dataset, predictions: Option<&Path>) -> Result<AuditReport> {
    let classes = InsertedClasses::read(&ds.root)?;
    let (detectors, scans_scored, chance_ap) =
        every_rule(ds, predictions, classes.as_ref(), |_| {})?;
    Ok(AuditReport {
        dataset: ds.root.display().to_string(),
        scans: ds.scans.len(),
        scans_scored,
        chance_ap,
        detectors,
        rho_mean: classes.and_then(|c| c.rho_mean),
        objects: None,
    })
}

/// Every detector over `ds`, each scan's labels rewritten by `relabel` first (which points are
/// the positives): the results (by inserted class too, given `classes`), how many scans were
/// scored, and the chance AP. One detector at a time, each a pass over the scans: the pools of
/// every point of the dataset are held for one rule (both ways round) at once, not for eight,
/// so the memory is what `score` needs for two methods.
fn every_rule(
    ds: &Dataset,
    predictions: Option<&Path>,
    classes: Option<&InsertedClasses>,
    relabel: impl Fn(&mut [Label]) + Sync,
) -> Result<(Vec<DetectorResult>, usize, f64)> {
    let (mut scans_scored, mut chance_ap) = (0, 0.0);
    let mut results = Vec::new();
    let motions: Vec<OnceLock<Option<SweepMotion>>> =
        ds.scans.iter().map(|_| OnceLock::new()).collect();
    for d in detectors() {
        let (result, scored, chance) = audit_one(ds, &d, predictions, classes, &relabel, &motions)?;
        (scans_scored, chance_ap) = (scored, chance);
        results.push(result);
    }
    Ok((results, scans_scored, chance_ap))
}

/// One scored scan of one rule: the keys of its evaluated points both ways round and their
/// tags, in point order; the class index of each of its evaluated anomaly points, in the same
/// order; and its objects.
struct ScoredScan {
    keys: [Vec<u32>; 2],
    tags: Vec<u8>,
    groups: Vec<usize>,
    objects: Vec<(usize, u16)>,
}

/// One detector over every scan, scored both ways round: its result, how many scans were
/// scored, and the chance AP. With `predictions`, its scores are written there too.
fn audit_one(
    ds: &Dataset,
    d: &Detector,
    predictions: Option<&Path>,
    classes: Option<&InsertedClasses>,
    relabel: impl Fn(&mut [Label]) + Sync,
    motions: &[OnceLock<Option<SweepMotion>>],
) -> Result<(DetectorResult, usize, f64)> {
    let unlisted = classes.map_or(0, |c| c.groups() - 1);
    let per_scan: Vec<Option<ScoredScan>> = (ds.scans.par_iter().zip(motions))
        .map(|(s, fitted)| -> Result<Option<ScoredScan>> {
            let (points, mut labels) = read_labeled_scan(&s.scan, &s.labels)?;
            relabel(&mut labels);
            let motion = ScanMotion {
                points: &points,
                fitted,
            };
            let sc = d.score.score(&points, &motion);
            if let Some(dir) = predictions {
                let p = dir
                    .join(d.name)
                    .join("sequences")
                    .join(&s.sequence)
                    .join("scores")
                    .join(format!("{}.bin", s.id));
                write_atomic_hashed(&p, |w| w.write_all(bytemuck::cast_slice(&sc)))?;
            }
            let Some(bins) = evaluated_bins(
                points.len(),
                |k| stu_range(&points[k]),
                |k| labels[k].semantic(),
                ds.anomaly_label,
                Protocol::Stu,
            ) else {
                return Ok(None);
            };
            // The evaluated points in point order, and the class of each anomaly among them.
            let of_instance = classes.and_then(|c| c.of_scan.get(&s.key()));
            let (mut keys, mut tags) = ([Vec::new(), Vec::new()], Vec::new());
            let (mut groups, mut objects) = (Vec::new(), Vec::new());
            let evaluated = bins.len().min(labels.len()).min(sc.len());
            for ((&b, l), &v) in bins[..evaluated].iter().zip(&labels).zip(&sc) {
                if b == crate::score::NOT_EVALUATED {
                    continue;
                }
                let anomaly = l.semantic() == ds.anomaly_label;
                keys[0].push(key(v));
                keys[1].push(key(-v));
                tags.push(tag(anomaly, b));
                if anomaly {
                    let g = (of_instance.and_then(|o| o.get(&l.instance()).copied()))
                        .unwrap_or(unlisted);
                    groups.push(g);
                    objects.push((g, l.instance()));
                }
            }
            objects.sort_unstable();
            objects.dedup();
            Ok(Some(ScoredScan {
                keys,
                tags,
                groups,
                objects,
            }))
        })
        .collect::<Result<_>>()?;
    let scans_scored = per_scan.iter().flatten().count();
    let scored: Vec<&ScoredScan> = per_scan.iter().flatten().collect();
    let groups = classes.map_or(1, InsertedClasses::groups);
    let counts = interval::pair_counts(scored.len(), groups, |s| {
        let mut group = scored[s].groups.iter();
        (scored[s].keys[0].iter().zip(&scored[s].tags)).map(move |(&k, &t)| {
            (
                k,
                is_positive(t).then(|| *group.next().expect("a class a positive")),
            )
        })
    });
    let plus_interval = interval::auroc_interval(&counts);
    let mut objects = vec![0usize; groups];
    for (g, _) in scored.iter().flat_map(|s| &s.objects) {
        objects[*g] += 1;
    }
    drop(scored);
    let [mut plus, mut minus] = [PointPools::new(), PointPools::new()];
    for ScoredScan { keys, tags, .. } in per_scan.into_iter().flatten() {
        plus.add_tagged(&keys[0], &tags);
        minus.add_tagged(&keys[1], &tags);
    }
    let (p, _) = plus.metrics();
    let (m, _) = minus.metrics();
    let total = (p.positives + p.negatives).max(1) as f64;
    let chance_ap = 100.0 * p.positives as f64 / total;
    let better_minus = m.auroc.unwrap_or(0.0) > p.auroc.unwrap_or(0.0);
    let result = DetectorResult {
        name: d.name.into(),
        rule: d.rule.into(),
        direction: if better_minus { -1 } else { 1 },
        metrics: if better_minus { m } else { p },
        auroc_interval: plus_interval.map(|i| if better_minus { i.reversed() } else { i }),
        by_class: classes.map_or(Vec::new(), |c| {
            (0..groups)
                .filter_map(|g| {
                    let auroc = 100.0 * counts.group_auroc(g)?;
                    Some(ClassAuroc {
                        class: c.name(g).to_string(),
                        rho: c.rho.get(g).copied().flatten(),
                        objects: objects[g],
                        points: counts.group_positives[g],
                        auroc: if better_minus { 100.0 - auroc } else { auroc },
                    })
                })
                .collect()
        }),
    };
    Ok((result, scans_scored, chance_ap))
}

impl std::fmt::Display for AuditReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "audit of {}: {} scans ({} scored, STU protocol); chance AP {:.2} %",
            self.dataset, self.scans, self.scans_scored, self.chance_ap
        )?;
        let real = self.objects.as_ref().map(|o| &o.real_object_rules);
        if let Some(r) = real {
            writeln!(
                f,
                "(real objects: the same rule on the base scans, their real objects the \
                 positives; chance AP {:.2} %)",
                r.chance_ap
            )?;
        }
        writeln!(
            f,
            "{:<24} {:>4} {:>7} {:>13} {:>7} {:>7}{}  rule",
            "trivial detector",
            "dir",
            "AUROC",
            "95 % interval",
            "FPR@95",
            "AP",
            if real.is_some() {
                "  real objects AUROC / AP"
            } else {
                ""
            }
        )?;
        let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        for (k, d) in self.detectors.iter().enumerate() {
            let reference = real
                .and_then(|r| r.detectors.get(k))
                .map(|r| format!("  {:>13} / {:>6}", pct(r.metrics.auroc), pct(r.metrics.ap)))
                .unwrap_or_default();
            let interval = d.auroc_interval.map_or("-".to_string(), |i| i.to_string());
            writeln!(
                f,
                "{:<24} {:>4} {:>7} {:>13} {:>7} {:>7}{reference}  {}",
                d.name,
                if d.direction > 0 { "+" } else { "-" },
                pct(d.metrics.auroc),
                interval,
                pct(d.metrics.fpr95),
                pct(d.metrics.ap),
                d.rule
            )?;
        }
        if self.detectors.iter().any(|d| d.auroc_interval.is_some()) {
            writeln!(
                f,
                "95 % interval: of the AUROC over {} resamples of the scored scans with \
                 replacement (up to {} blocks of consecutive scans)",
                interval::RESAMPLES,
                interval::MAX_BLOCKS
            )?;
        }
        self.fmt_by_class(f)?;
        if let Some(o) = &self.objects {
            write!(f, "{o}")?;
        }
        Ok(())
    }
}

impl AuditReport {
    /// Each rule's AUROC class by class: a row a class, a column a rule (numbered in the
    /// table's order).
    fn fmt_by_class(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Some(first) = self.detectors.first().filter(|d| !d.by_class.is_empty()) else {
            return Ok(());
        };
        let rho_mean = self
            .rho_mean
            .map_or(String::new(), |r| format!("; ρ̄ {r:.3}"));
        writeln!(
            f,
            "by inserted class: each rule's AUROC with only the class's points as the positives, \
             against every negative (columns: the rules above, in order{rho_mean})"
        )?;
        write!(
            f,
            "{:<14} {:>5} {:>7} {:>8}",
            "class", "ρ", "objects", "points"
        )?;
        for k in 1..=self.detectors.len() {
            write!(f, " {k:>5}")?;
        }
        writeln!(f)?;
        for (row, c) in first.by_class.iter().enumerate() {
            let rho = c.rho.map_or("-".to_string(), |r| format!("{r:.2}"));
            write!(
                f,
                "{:<14} {rho:>5} {:>7} {:>8}",
                c.class, c.objects, c.points
            )?;
            for d in &self.detectors {
                match d.by_class.get(row) {
                    Some(r) => write!(f, " {:>5.1}", r.auroc)?,
                    None => write!(f, " {:>5}", "-")?,
                }
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

impl std::fmt::Display for ObjectAudit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "objects against the real objects ({}) of the base scans in {}: {} inserted, {} \
             real, of {}+ points, matched in range ({} m bins; {} inserted left out)",
            self.real_classes.join(", "),
            self.base,
            self.inserted,
            self.real,
            self.min_points,
            self.range_bin_m,
            self.inserted_unmatched
        )?;
        writeln!(
            f,
            "{:<16} {:>10} {:>10} {:>7} {:>13} {:>8} {:>7}  cue",
            "sensor cue", "inserted", "real", "AUROC", "95 % interval", "inserted", "spread"
        )?;
        let num = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
        let span =
            |i: Option<interval::AurocInterval>| i.map_or("-".to_string(), |i| i.to_string());
        for c in &self.cues {
            writeln!(
                f,
                "{:<16} {:>10} {:>10} {:>7} {:>13} {:>8} {:>7}  {}",
                c.cue,
                num(c.inserted_median),
                num(c.real_median),
                c.auroc.map_or("-".to_string(), |a| format!("{a:.2}")),
                span(c.auroc_interval),
                c.inserted_are,
                c.spread_auroc
                    .map_or("-".to_string(), |a| format!("{a:.2}")),
                c.what
            )?;
        }
        writeln!(
            f,
            "spread: AUROC of the distance from the real objects' median (the same median, a \
             narrower or wider spread)"
        )?;
        writeln!(
            f,
            "combined: AUROC {}, 95 % interval {} ({}; the interval resamples the scans of its \
             out-of-fold scores)",
            self.combined
                .auroc
                .map_or("-".to_string(), |a| format!("{a:.2}")),
            span(self.combined.auroc_interval),
            self.combined.model
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_detector_reads_what_its_rule_says() {
        // A ring of 72 points 5° apart on a 0.01 intensity grid, one at 0, and a last point off
        // the grid, off the ring.
        let mut pts: Vec<Point> = (0..72)
            .map(|k| {
                let a = (k as f64 * 5.0f64).to_radians();
                let i = (k % 36) as f32 / 100.0 + 0.01;
                [10.0 * a.cos() as f32, 10.0 * a.sin() as f32, 0.0, i]
            })
            .collect();
        pts[4][3] = 0.0;
        pts.push([0.0, 3.0, 2.0, 0.33333]);
        let rare = intensity_rarity(&pts);
        assert_eq!(rare[72], 1.0);
        assert_eq!(rare[0], 0.5, "two points share each grid value");
        assert_eq!(file_position(&pts)[72], 72.0 / 73.0);
        let reg = azimuth_gap_regularity(&pts);
        assert!(reg[2].abs() < 1e-6, "evenly spaced: {}", reg[2]);
        assert!(reg[72] < reg[2]);
        // The ring's points from `from` on turned back half a step.
        let back_from = |mut ring: Vec<Point>, from: usize| {
            for p in &mut ring[from..] {
                let a = (p[1] as f64).atan2(p[0] as f64) - 2.5f64.to_radians();
                (p[0], p[1]) = (10.0 * a.cos() as f32, 10.0 * a.sin() as f32);
            }
            ring
        };
        // A half step between points 10 and 11 marks both; the rest are a whole step apart.
        let stepped = back_from(pts[..72].to_vec(), 11);
        let half = no_half_step(&stepped);
        assert_eq!(
            (half[9], half[10], half[11], half[12]),
            (1.0, 0.0, 0.0, 1.0)
        );
        assert_eq!(half.iter().filter(|&&h| h == 0.0).count(), 2);
        // A step and a half between points 20 and 21 (point 21 of the whole-step ring left out).
        let mut skipped = pts[..72].to_vec();
        skipped.remove(21);
        let skipped = back_from(skipped, 21);
        let wide = step_and_a_half(&skipped);
        assert_eq!(
            (wide[19], wide[20], wide[21], wide[22]),
            (0.0, 1.0, 1.0, 0.0)
        );
        assert_eq!(wide.iter().filter(|&&h| h == 1.0).count(), 2);
        let smooth = smoothness(&pts);
        assert!(smooth[71] < smooth[2]);
        assert_eq!(nonzero_intensity(&pts)[4], 0.0);
        assert_eq!(nonzero_intensity(&pts)[3], 1.0);
        let off = intensity_off_step(&pts);
        assert!(off[72] > 1e-3 && off[0] < 1e-6, "{:?}", &off[70..]);
        assert_eq!(intensity_for_range(&pts).len(), 73);
        assert!(low_elevation(&pts)[72] < low_elevation(&pts)[0]);
    }

    /// One ring at a 0.2° step over a wall 30 m out, an object 10 m out across 21 of its
    /// firings: where the object's returns come on the ring's own firings, no depth edge is
    /// under 0.75 steps; shifted by 0.6 of a step, both its edges are, and they alone.
    #[test]
    fn a_depth_edge_under_a_step_is_marked_on_both_sides() {
        let ring = |shift: f64| -> Vec<Point> {
            (0..100)
                .map(|k| {
                    let object = (40..61).contains(&k);
                    let (a, r) = match object {
                        true => ((k as f64 + shift) * 0.2, 10.0),
                        false => (k as f64 * 0.2, 30.0),
                    };
                    let a = a.to_radians();
                    [(r * a.cos()) as f32, (r * a.sin()) as f32, -1.0, 0.3]
                })
                .collect()
        };
        let no_motion = OnceLock::from(None);
        let marked = |points: &[Point]| {
            let motion = ScanMotion {
                points,
                fitted: &no_motion,
            };
            let score = close_depth_edge(points, &motion);
            (0..points.len())
                .filter(|&i| score[i] > 0.0)
                .collect::<Vec<_>>()
        };
        assert!(marked(&ring(0.0)).is_empty());
        // Shifted 0.6 on: 1.6 steps from 39 to 40, 0.4 from 60 to 61; 0.6 back: the other way.
        assert_eq!(marked(&ring(0.6)), vec![60, 61]);
        assert_eq!(marked(&ring(-0.6)), vec![39, 40]);
        // 0.3 of a step back from 39 to 40 (against the turn): a close edge still.
        assert_eq!(marked(&ring(-1.3)), vec![39, 40]);
        // A lone object return 0.7 of a step after a wall return and 0.6 before the next
        // counts both its close edges.
        let at = |steps: f64, r: f64| -> Point {
            let a = (steps * 0.2).to_radians();
            [(r * a.cos()) as f32, (r * a.sin()) as f32, -1.0, 0.3]
        };
        let mut lone: Vec<Point> = (0..100).map(|k| at(k as f64, 30.0)).collect();
        (lone[50], lone[51]) = (at(49.7, 10.0), at(50.3, 30.0));
        let motion = ScanMotion {
            points: &lone,
            fitted: &no_motion,
        };
        let score = close_depth_edge(&lone, &motion);
        assert_eq!((score[49], score[50], score[51]), (1.0, 2.0, 1.0));
    }
}
