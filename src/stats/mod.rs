//! What is in a generated dataset (`lidar-ood stats`): the paper's per-class object table,
//! where the objects are and how many points they got, their intensity against the scan's, and
//! the figures of [`figures`]. Everything is read from the dataset itself: `insertions.jsonl`
//! says which object each instance is, and the label and scan files give its points, so an
//! object whose label count disagrees with its record is an error, not a statistic.

pub mod figures;
mod sketch;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::dataset::{read_insertions, DatasetJson, InsertionLine, Rejection};
use crate::error::{Error, Result};
use crate::io::{read_labeled_scan_into, Label, Point};
use crate::layout::{list_scans, ScanRef};
use crate::manifest::{BaseLayout, SamplingMode};
pub use sketch::{Sketch, Spread};

/// Object distances are counted in bins of this width (m).
pub const DISTANCE_BIN_M: f64 = 5.0;
/// Points per object are summarised in bins of this width (m), as in the paper's figure.
pub const POINTS_BIN_M: f64 = 10.0;
/// Side of a cell of the top-down density map (m), over [-radius, radius]².
pub const DENSITY_CELL_M: f64 = 1.0;

#[derive(Debug, Clone, Serialize)]
pub struct DistanceBin {
    pub from_m: f64,
    pub to_m: f64,
    pub objects: usize,
}

/// Points per object of the objects whose centre lies in [from, to): quartiles by numpy's
/// default (linear) rule.
#[derive(Debug, Clone, Serialize)]
pub struct PointsBin {
    pub from_m: f64,
    pub to_m: f64,
    pub objects: usize,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Intensity {
    /// Points of the scans that are not anomalies, within the placement radius.
    pub scan_points: Spread,
    pub object_points: Spread,
    pub object_points_per_class: BTreeMap<String, Spread>,
}

/// One inserted object where the figures need it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ObjectPoint {
    pub distance_m: f64,
    pub points: usize,
}

/// The data behind the figures (not in the JSON: the density grid alone has 10 000 cells).
#[derive(Debug, Clone, Default)]
pub struct FigureData {
    /// Anomaly points per density cell, row-major from (-radius, -radius), `cells` per side.
    pub density: Vec<u32>,
    pub cells: usize,
    pub objects: Vec<ObjectPoint>,
    /// The scan with the most objects (then the most object points, then the first), for the
    /// range-image strip.
    pub showcase: Option<ScanRef>,
}

/// The statistics of one generated dataset.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetStats {
    pub path: PathBuf,
    pub dataset: String,
    pub split: String,
    pub seed: u64,
    pub sampling: SamplingMode,
    pub radius_m: f64,
    pub anomaly_label: u16,
    pub scans: usize,
    pub scans_with_objects: usize,
    pub scans_with_objects_pct: f64,
    pub objects: usize,
    pub objects_per_scan: f64,
    /// Every class of the manifest, with its count (zero included).
    pub objects_per_class: BTreeMap<String, usize>,
    /// k -> how many scans got exactly k objects (k >= 1).
    pub objects_per_anomalous_scan: BTreeMap<usize, usize>,
    pub failures: usize,
    /// Every reason, with its count (zero included).
    pub failures_by_reason: BTreeMap<String, usize>,
    pub anomaly_points: u64,
    pub object_distance: Vec<DistanceBin>,
    pub points_per_object: Vec<PointsBin>,
    pub intensity: Intensity,
    #[serde(skip)]
    pub figures: FigureData,
}

impl DatasetStats {
    /// "SemanticKITTI-OoD multi, seed 1": what a legend or a column header calls it.
    pub fn title(&self) -> String {
        let mut t = format!("{} {}, seed {}", self.dataset, self.split, self.seed);
        if self.sampling != SamplingMode::RangeImage {
            t += &format!(", {}", self.sampling.as_str());
        }
        t
    }
}

/// What one stretch of scans contributes; added up in scan order, so the result does not
/// depend on the thread count.
#[derive(Default)]
struct Tally {
    density: Vec<u32>,
    anomaly_points: u64,
    scan_intensity: Sketch,
    object_intensity: BTreeMap<String, Sketch>,
}

impl Tally {
    fn new(cells: usize) -> Self {
        Tally {
            density: vec![0; cells * cells],
            ..Default::default()
        }
    }

    fn add(&mut self, other: Tally) {
        for (a, b) in self.density.iter_mut().zip(&other.density) {
            *a += b;
        }
        self.anomaly_points += other.anomaly_points;
        self.scan_intensity.merge(&other.scan_intensity);
        for (class, s) in other.object_intensity {
            self.object_intensity.entry(class).or_default().merge(&s);
        }
    }
}

/// Read a generated dataset and count what is in it.
pub fn compute(dir: &Path) -> Result<DatasetStats> {
    let ds = DatasetJson::read(dir)?;
    let manifest = ds.manifest(dir)?;
    let lines = read_insertions(dir)?;
    let scans: BTreeMap<String, ScanRef> = list_scans(dir, BaseLayout::Semantickitti, None)?
        .into_iter()
        .map(|s| (s.key(), s))
        .collect();
    let insertions = dir.join(crate::dataset::INSERTIONS);
    let listed: std::collections::BTreeSet<&str> = lines.iter().map(|l| l.scan.as_str()).collect();
    if let Some(extra) = scans.keys().find(|k| !listed.contains(k.as_str())) {
        return Err(Error::invalid(
            &insertions,
            format!("no line for scan {extra}, which the dataset holds"),
        ));
    }
    let refs: Vec<&ScanRef> = lines
        .iter()
        .map(|l| {
            scans.get(&l.scan).ok_or_else(|| {
                Error::invalid(
                    &insertions,
                    format!("scan {} has a line but no .bin/.label files", l.scan),
                )
            })
        })
        .collect::<Result<_>>()?;

    let radius = manifest.file.placement.radius_m;
    let cells = (2.0 * radius / DENSITY_CELL_M).ceil() as usize;
    let anomaly = ds.anomaly_label;
    let geometry = Geometry {
        anomaly,
        radius,
        cells,
    };
    let pairs: Vec<(&InsertionLine, &ScanRef)> = lines.iter().zip(refs).collect();
    let tallies: Vec<Tally> = pairs
        .par_chunks(32)
        .map(|chunk| {
            let mut t = Tally::new(cells);
            let (mut points, mut labels) = (Vec::new(), Vec::new());
            for (line, s) in chunk {
                read_labeled_scan_into(&s.scan, &s.labels, &mut points, &mut labels)?;
                geometry.tally_scan(line, s, &points, &labels, &mut t)?;
            }
            Ok(t)
        })
        .collect::<Result<_>>()?;
    let mut total = Tally::new(cells);
    for t in tallies {
        total.add(t);
    }

    let mut objects_per_class: BTreeMap<String, usize> = manifest
        .classes
        .classes
        .iter()
        .map(|c| (c.name.clone(), 0))
        .collect();
    let mut per_scan: BTreeMap<usize, usize> = BTreeMap::new();
    let mut failures_by_reason: BTreeMap<String, usize> = Rejection::ALL
        .iter()
        .map(|r| (r.as_str().to_string(), 0))
        .collect();
    let mut objects = Vec::new();
    for line in &lines {
        if !line.objects.is_empty() {
            *per_scan.entry(line.objects.len()).or_insert(0) += 1;
        }
        for o in &line.objects {
            *objects_per_class.entry(o.class.clone()).or_insert(0) += 1;
            objects.push(ObjectPoint {
                distance_m: o.pose.x.hypot(o.pose.y),
                points: o.points,
            });
        }
        for f in &line.failures {
            *failures_by_reason
                .entry(f.reason.as_str().to_string())
                .or_insert(0) += 1;
        }
    }
    let n_scans = lines.len();
    let with_objects: usize = per_scan.values().sum();
    let showcase = pairs
        .iter()
        .filter(|(l, _)| !l.objects.is_empty())
        .max_by(|(a, _), (b, _)| {
            let points = |l: &InsertionLine| l.objects.iter().map(|o| o.points).sum::<usize>();
            (a.objects.len(), points(a))
                .cmp(&(b.objects.len(), points(b)))
                // max_by keeps the last of equals: prefer the earlier scan.
                .then(b.scan.cmp(&a.scan))
        })
        .map(|(_, s)| (*s).clone());

    let distance_bins = (radius / DISTANCE_BIN_M).ceil() as usize;
    let object_distance = (0..distance_bins)
        .map(|k| {
            let (from, to) = (k as f64 * DISTANCE_BIN_M, (k + 1) as f64 * DISTANCE_BIN_M);
            DistanceBin {
                from_m: from,
                to_m: to,
                objects: objects
                    .iter()
                    .filter(|o| in_bin(o.distance_m, from, to, k + 1 == distance_bins))
                    .count(),
            }
        })
        .collect();
    let points_bins = (radius / POINTS_BIN_M).ceil() as usize;
    let points_per_object = (0..points_bins)
        .map(|k| {
            let (from, to) = (k as f64 * POINTS_BIN_M, (k + 1) as f64 * POINTS_BIN_M);
            let mut v: Vec<f64> = objects
                .iter()
                .filter(|o| in_bin(o.distance_m, from, to, k + 1 == points_bins))
                .map(|o| o.points as f64)
                .collect();
            v.sort_by(f64::total_cmp);
            PointsBin {
                from_m: from,
                to_m: to,
                objects: v.len(),
                q1: linear_quantile(&v, 0.25),
                median: linear_quantile(&v, 0.5),
                q3: linear_quantile(&v, 0.75),
            }
        })
        .collect();
    let object_points_all = total
        .object_intensity
        .values()
        .fold(Sketch::default(), |mut a, s| {
            a.merge(s);
            a
        });

    Ok(DatasetStats {
        path: dir.to_path_buf(),
        dataset: ds.identity.dataset.clone(),
        split: ds.identity.split.clone(),
        seed: ds.identity.seed,
        sampling: ds.identity.sampling,
        radius_m: radius,
        anomaly_label: anomaly,
        scans: n_scans,
        scans_with_objects: with_objects,
        scans_with_objects_pct: percent(with_objects, n_scans),
        objects: objects.len(),
        objects_per_scan: ratio(objects.len(), n_scans),
        objects_per_class,
        objects_per_anomalous_scan: per_scan,
        failures: lines.iter().map(|l| l.failures.len()).sum(),
        failures_by_reason,
        anomaly_points: total.anomaly_points,
        object_distance,
        points_per_object,
        intensity: Intensity {
            scan_points: total.scan_intensity.spread(),
            object_points: object_points_all.spread(),
            object_points_per_class: total
                .object_intensity
                .iter()
                .map(|(c, s)| (c.clone(), s.spread()))
                .collect(),
        },
        figures: FigureData {
            density: total.density,
            cells,
            objects,
            showcase,
        },
    })
}

/// [from, to), and the last bin also takes its upper edge.
fn in_bin(d: f64, from: f64, to: f64, last: bool) -> bool {
    d >= from && (d < to || (last && d <= to))
}

fn percent(a: usize, b: usize) -> f64 {
    100.0 * ratio(a, b)
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// numpy's default quantile of sorted values: linear between the two nearest ranks.
fn linear_quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = (lo + 1).min(sorted.len() - 1);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * frac)
}

/// What tallying a scan needs to know of the dataset.
#[derive(Clone, Copy)]
struct Geometry {
    anomaly: u16,
    radius: f64,
    cells: usize,
}

impl Geometry {
    /// One scan's anomaly points into the density map and the intensity sketches, checking each
    /// against its object record.
    fn tally_scan(
        &self,
        line: &InsertionLine,
        s: &ScanRef,
        points: &[Point],
        labels: &[Label],
        t: &mut Tally,
    ) -> Result<()> {
        let Geometry {
            anomaly,
            radius,
            cells,
        } = *self;
        let mut counted = vec![0usize; line.objects.len()];
        let mut sketches: Vec<Sketch> = vec![Sketch::default(); line.objects.len()];
        for (p, l) in points.iter().zip(labels) {
            if l.semantic() != anomaly {
                if (p[0] as f64).hypot(p[1] as f64) <= radius {
                    t.scan_intensity.add(p[3]);
                }
                continue;
            }
            let k = line
            .objects
            .iter()
            .position(|o| o.instance == l.instance())
            .ok_or_else(|| {
                Error::invalid(
                    &s.labels,
                    format!(
                        "an anomaly point has instance {}, which insertions.jsonl does not list for {}",
                        l.instance(),
                        line.scan
                    ),
                )
            })?;
            counted[k] += 1;
            sketches[k].add(p[3]);
            t.anomaly_points += 1;
            let cell = |c: f32| ((c as f64 + radius) / DENSITY_CELL_M).floor();
            let (cx, cy) = (cell(p[0]), cell(p[1]));
            if cx >= 0.0 && cy >= 0.0 && (cx as usize) < cells && (cy as usize) < cells {
                t.density[cy as usize * cells + cx as usize] += 1;
            }
        }
        for ((o, n), sk) in line.objects.iter().zip(counted).zip(sketches) {
            if n != o.points {
                return Err(Error::invalid(
                    &s.labels,
                    format!(
                        "object {} ({}) has {n} labelled points but insertions.jsonl says {}; \
                     run `lidar-ood verify`",
                        o.instance, o.class, o.points
                    ),
                ));
            }
            t.object_intensity
                .entry(o.class.clone())
                .or_default()
                .merge(&sk);
        }
        Ok(())
    }
}

/// One or two datasets' statistics, shown side by side.
#[derive(Debug, Clone, Serialize)]
pub struct StatsReport {
    pub datasets: Vec<DatasetStats>,
}

impl fmt::Display for StatsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = &self.datasets;
        let mut rows: Vec<(String, Vec<String>)> = Vec::new();
        let mut row = |name: &str, cell: &dyn Fn(&DatasetStats) -> String| {
            rows.push((name.to_string(), d.iter().map(cell).collect()));
        };
        row("", &|s| s.title());
        row("scans", &|s| s.scans.to_string());
        row("scans with objects", &|s| {
            format!(
                "{} ({:.1} %)",
                s.scans_with_objects, s.scans_with_objects_pct
            )
        });
        row("objects", &|s| s.objects.to_string());
        row("objects per scan", &|s| {
            format!("{:.3}", s.objects_per_scan)
        });
        row("anomaly points", &|s| s.anomaly_points.to_string());
        row("placement failures", &|s| s.failures.to_string());
        for reason in Rejection::ALL {
            row(&format!("  {reason}"), &|s| {
                s.failures_by_reason[reason.as_str()].to_string()
            });
        }
        let max_k = d
            .iter()
            .flat_map(|s| s.objects_per_anomalous_scan.keys().copied())
            .max()
            .unwrap_or(0);
        row("scans with k objects", &|_| String::new());
        for k in 1..=max_k {
            row(&format!("  k = {k}"), &|s| {
                s.objects_per_anomalous_scan
                    .get(&k)
                    .copied()
                    .unwrap_or(0)
                    .to_string()
            });
        }
        row("objects per class", &|_| String::new());
        let classes: std::collections::BTreeSet<&String> =
            d.iter().flat_map(|s| s.objects_per_class.keys()).collect();
        for c in classes {
            row(&format!("  {c}"), &|s| {
                s.objects_per_class.get(c).copied().unwrap_or(0).to_string()
            });
        }
        row("objects by distance", &|_| String::new());
        for (k, b) in d[0].object_distance.iter().enumerate() {
            row(&format!("  {:.0}-{:.0} m", b.from_m, b.to_m), &|s| {
                s.object_distance
                    .get(k)
                    .map_or(String::new(), |b| b.objects.to_string())
            });
        }
        row("points per object: median [q1, q3]", &|_| String::new());
        for (k, b) in d[0].points_per_object.iter().enumerate() {
            row(&format!("  {:.0}-{:.0} m", b.from_m, b.to_m), &|s| {
                s.points_per_object
                    .get(k)
                    .map_or(String::new(), |b| match (b.q1, b.median, b.q3) {
                        (Some(a), Some(m), Some(c)) => {
                            format!("{m:.0} [{a:.0}, {c:.0}] of {}", b.objects)
                        }
                        _ => "-".into(),
                    })
            });
        }
        row("intensity: mean, median [q1, q3]", &|_| String::new());
        row("  scan points in radius", &|s| {
            spread(&s.intensity.scan_points)
        });
        row("  object points", &|s| spread(&s.intensity.object_points));
        let classes: std::collections::BTreeSet<&String> = d
            .iter()
            .flat_map(|s| s.intensity.object_points_per_class.keys())
            .collect();
        for c in classes {
            row(&format!("    {c}"), &|s| {
                s.intensity
                    .object_points_per_class
                    .get(c)
                    .map_or("-".into(), spread)
            });
        }
        let name_w = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(0);
        let col_w: Vec<usize> = (0..d.len())
            .map(|j| {
                rows.iter()
                    .map(|r| r.1[j].chars().count())
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        for (name, cells) in &rows {
            let mut line = format!("{name:<name_w$}");
            for (c, w) in cells.iter().zip(&col_w) {
                line += &format!("  {c:>w$}");
            }
            writeln!(f, "{}", line.trim_end())?;
        }
        Ok(())
    }
}

fn spread(s: &Spread) -> String {
    match (s.mean, s.q1, s.median, s.q3) {
        (Some(m), Some(a), Some(md), Some(c)) => {
            let digits = if s.q3.unwrap_or(0.0) >= 10.0 { 1 } else { 3 };
            format!("{m:.digits$}, {md:.digits$} [{a:.digits$}, {c:.digits$}]")
        }
        _ => "-".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_quantiles_are_numpys() {
        // np.quantile([1, 2, 4, 10], [0.25, 0.5, 0.75]) == [1.75, 3.0, 5.5]
        let v = [1.0, 2.0, 4.0, 10.0];
        assert_eq!(linear_quantile(&v, 0.25), Some(1.75));
        assert_eq!(linear_quantile(&v, 0.5), Some(3.0));
        assert_eq!(linear_quantile(&v, 0.75), Some(5.5));
        assert_eq!(linear_quantile(&[7.0], 0.25), Some(7.0));
        assert_eq!(linear_quantile(&[], 0.5), None);
    }

    #[test]
    fn the_last_bin_keeps_the_radius() {
        assert!(in_bin(50.0, 45.0, 50.0, true));
        assert!(!in_bin(50.0, 45.0, 50.0, false));
        assert!(in_bin(45.0, 45.0, 50.0, false));
        assert!(!in_bin(44.99, 45.0, 50.0, true));
    }
}
