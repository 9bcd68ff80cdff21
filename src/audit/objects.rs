//! `audit --base`: each inserted object against the real objects of the same base scans, by
//! what the sensor did to it rather than by its shape. A real object went through the sensor's
//! imperfections (range noise, dropped returns, jittered firings, zeros at the low end of the
//! intensity response); an inserted one went through ours. One number per object and cue,
//! read from the files alone, each scan with its own rings (`rings::estimate_scan`) and sweep
//! motion (`rings::sweep_motion`), the way a method could read them:
//!
//! - return rate: per ring the object spans, between its first and last point, the scan's
//!   returns over the firings (returns, and the holes between them: a gap of k native steps
//!   lost k - 1); any return counts, an occluder's too;
//! - points per native step: the object's points on those rings over the same steps;
//! - surface noise: the median distance of an object point from the chord of its two ring
//!   neighbours on the object (neighbours within 1.5 native steps), mm;
//! - ring residual: the median |el − model| of its points to the moving sensor's rings (the
//!   still sensor's where the motion does not explain the rings), degrees;
//! - intensity CV: standard deviation over mean of its intensities;
//! - zero share: the share of its intensities that are exactly 0.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use crate::dataset::{read_insertions, DatasetJson};
use crate::error::{Error, Result};
use crate::io::{read_labeled_scan, Label, Point};
use crate::layout::{list_scans, ScanRef};
use crate::manifest::BaseLayout;
use crate::math::atan2;
use crate::real_objects::real_object_labels;
use crate::rings::{median, SensorEstimate, SweepMotion};

/// Objects of fewer points are not compared: the generator's own floor (`min_visible_points`)
/// for an inserted object, and too few to read a spread from.
pub const MIN_OBJECT_POINTS: usize = 10;
/// Ring neighbours farther apart than this many native steps are not neighbours on a surface.
const NEIGHBOUR_STEPS: f64 = 1.5;

/// One object's sensor cues.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectCues {
    /// The scan (`sequence/id`) the object is in: the output scan for an inserted object, its
    /// base scan for a real one.
    pub scan: String,
    pub inserted: bool,
    /// The label name (the anomaly's, or the real object's class).
    pub class: String,
    pub instance: u16,
    pub points: usize,
    /// Median range of its points, m.
    pub range_m: f64,
    pub return_rate: Option<f64>,
    pub points_per_step: Option<f64>,
    pub surface_noise_mm: Option<f64>,
    pub ring_residual_deg: Option<f64>,
    pub intensity_cv: Option<f64>,
    pub zero_share: Option<f64>,
}

/// One cue: its name, what it measures, and whether it spans decades (then it is compared and
/// drawn as log10, floored at `floor`).
pub struct Cue {
    pub name: &'static str,
    pub what: &'static str,
    pub log_floor: Option<f64>,
    pub get: fn(&ObjectCues) -> Option<f64>,
}

/// The cues, in report order.
pub fn cues() -> [Cue; 6] {
    [
        Cue {
            name: "return-rate",
            what: "returns over firings in its silhouette, ring by ring (holes: gaps of 2+ steps)",
            log_floor: None,
            get: |o| o.return_rate,
        },
        Cue {
            name: "points-per-step",
            what: "its points per native step of its rings' spans",
            log_floor: None,
            get: |o| o.points_per_step,
        },
        Cue {
            name: "surface-noise",
            what: "median distance from the chord of its two ring neighbours, mm",
            log_floor: Some(1e-3),
            get: |o| o.surface_noise_mm,
        },
        Cue {
            name: "ring-residual",
            what: "median |elevation - ring model| to the moving sensor's rings, degrees",
            log_floor: Some(1e-5),
            get: |o| o.ring_residual_deg,
        },
        Cue {
            name: "intensity-cv",
            what: "standard deviation over mean of its intensities",
            log_floor: None,
            get: |o| o.intensity_cv,
        },
        Cue {
            name: "zero-share",
            what: "share of its intensities exactly 0",
            log_floor: None,
            get: |o| o.zero_share,
        },
    ]
}

fn azimuth_deg(p: &Point) -> f64 {
    atan2(p[1] as f64, p[0] as f64).to_degrees()
}

fn range_m(p: &Point) -> f64 {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    (x * x + y * y + z * z).sqrt()
}

/// A scan as a method reads it: its points, their rings, the sweep's motion, and each ring's
/// azimuths in order.
pub struct ScanView<'a> {
    points: &'a [Point],
    sensor: SensorEstimate,
    motion: Option<SweepMotion>,
    ring_azimuths: Vec<Vec<f64>>,
}

impl<'a> ScanView<'a> {
    /// `tag`: the scan's tag grid (SemanticPOSS), `beams`: the sensor's.
    pub fn new(points: &'a [Point], tag: Option<&Path>, beams: usize) -> Result<Self> {
        let sensor = crate::rings::estimate_scan(points, tag, beams)?;
        let motion = crate::rings::sweep_motion(points, &sensor).filter(|m| m.explains_the_rings());
        let mut ring_azimuths = vec![Vec::new(); sensor.rings.len()];
        for (p, &r) in points.iter().zip(&sensor.ring_of) {
            ring_azimuths[r as usize].push(azimuth_deg(p));
        }
        for a in &mut ring_azimuths {
            a.sort_by(f64::total_cmp);
        }
        Ok(ScanView {
            points,
            sensor,
            motion,
            ring_azimuths,
        })
    }

    fn residual_deg(&self, p: &Point) -> f64 {
        match &self.motion {
            Some(m) => m.residual_deg(p),
            None => self.sensor.residual_deg(p),
        }
    }

    /// The ring's returns with azimuth in [lo, hi] (degrees, unwrapped: either end may lie
    /// beyond ±180), as unwrapped azimuths.
    fn ring_returns_in(&self, ring: usize, lo: f64, hi: f64) -> Vec<f64> {
        let az = &self.ring_azimuths[ring];
        let mut out = Vec::new();
        for shift in [-360.0, 0.0, 360.0] {
            let from = az.partition_point(|&a| a + shift < lo);
            let to = az.partition_point(|&a| a + shift <= hi);
            out.extend(az[from..to].iter().map(|a| a + shift));
        }
        out
    }

    /// The cues of every object in the scan: points with an instance id whose semantic label
    /// `select` accepts, grouped by (label, instance), of at least `MIN_OBJECT_POINTS` points.
    pub fn objects(
        &self,
        labels: &[Label],
        select: impl Fn(u16) -> bool,
        class_name: impl Fn(u16) -> String,
        scan: &str,
        inserted: bool,
    ) -> Vec<ObjectCues> {
        let mut groups: BTreeMap<(u16, u16), Vec<usize>> = BTreeMap::new();
        for (i, l) in labels.iter().enumerate() {
            if l.instance() != 0 && select(l.semantic()) {
                groups
                    .entry((l.semantic(), l.instance()))
                    .or_default()
                    .push(i);
            }
        }
        groups
            .into_iter()
            .filter(|(_, idx)| idx.len() >= MIN_OBJECT_POINTS)
            .map(|((label, instance), idx)| {
                let mut o = self.object(&idx);
                o.scan = scan.to_string();
                o.inserted = inserted;
                o.class = class_name(label);
                o.instance = instance;
                o
            })
            .collect()
    }

    /// The cues of the object made of the points `idx`.
    fn object(&self, idx: &[usize]) -> ObjectCues {
        let pts: Vec<&Point> = idx.iter().map(|&i| &self.points[i]).collect();
        let mut ranges: Vec<f64> = pts.iter().map(|p| range_m(p)).collect();
        let mut residuals: Vec<f64> = pts.iter().map(|p| self.residual_deg(p)).collect();
        let n = pts.len() as f64;
        let mean = pts.iter().map(|p| p[3] as f64).sum::<f64>() / n;
        let var = pts
            .iter()
            .map(|p| (p[3] as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        let zeros = pts.iter().filter(|p| p[3] == 0.0).count();

        let mut by_ring: BTreeMap<u16, Vec<(f64, usize)>> = BTreeMap::new();
        for &i in idx {
            by_ring
                .entry(self.sensor.ring_of[i])
                .or_default()
                .push((azimuth_deg(&self.points[i]), i));
        }
        let (mut fired, mut returned, mut steps, mut on_rings) = (0usize, 0usize, 0usize, 0usize);
        let mut noise = Vec::new();
        for (ring, mut az) in by_ring {
            if az.len() < 2 {
                continue;
            }
            let step = self.sensor.rings[ring as usize].azimuth_step_deg;
            // The object's interval on the ring, the short way round the ±180° seam.
            crate::math::along_turn(&mut az);
            let (lo, hi) = (az[0].0, az[az.len() - 1].0);
            // Firings without a return are the holes between the ring's returns: a gap of k
            // steps (rounded, beyond 1.5) lost k - 1 of them. Counting holes, not cells of a
            // fixed grid, holds up to the jitter and drift of real firing azimuths.
            let returns = self.ring_returns_in(ring as usize, lo - 0.5 * step, hi + 0.5 * step);
            let lost: usize = (returns.windows(2))
                .map(|w| w[1] - w[0])
                .filter(|&g| g > NEIGHBOUR_STEPS * step)
                .map(|g| (g / step).round() as usize - 1)
                .sum();
            fired += returns.len() + lost;
            returned += returns.len();
            steps += ((hi - lo) / step).round() as usize + 1;
            on_rings += az.len();
            for w in az.windows(3) {
                if w[1].0 - w[0].0 > NEIGHBOUR_STEPS * step
                    || w[2].0 - w[1].0 > NEIGHBOUR_STEPS * step
                {
                    continue;
                }
                if let Some(d) = chord_distance(
                    &self.points[w[0].1],
                    &self.points[w[1].1],
                    &self.points[w[2].1],
                ) {
                    noise.push(d * 1000.0);
                }
            }
        }
        ObjectCues {
            scan: String::new(),
            inserted: false,
            class: String::new(),
            instance: 0,
            points: idx.len(),
            range_m: median(&mut ranges).unwrap_or(0.0),
            return_rate: (fired > 0).then(|| returned as f64 / fired as f64),
            points_per_step: (steps > 0).then(|| on_rings as f64 / steps as f64),
            surface_noise_mm: median(&mut noise),
            ring_residual_deg: median(&mut residuals),
            intensity_cv: (mean > 0.0).then(|| var.sqrt() / mean),
            zero_share: Some(zeros as f64 / n),
        }
    }
}

/// Distance of `b` from the line through `a` and `c`, m; None when they coincide.
pub(crate) fn chord_distance(a: &Point, b: &Point, c: &Point) -> Option<f64> {
    let v = |p: &Point, q: &Point| {
        [
            q[0] as f64 - p[0] as f64,
            q[1] as f64 - p[1] as f64,
            q[2] as f64 - p[2] as f64,
        ]
    };
    let (ab, ac) = (v(a, b), v(a, c));
    let len = (ac[0] * ac[0] + ac[1] * ac[1] + ac[2] * ac[2]).sqrt();
    if len < 1e-9 {
        return None;
    }
    let cross = [
        ab[1] * ac[2] - ab[2] * ac[1],
        ab[2] * ac[0] - ab[0] * ac[2],
        ab[0] * ac[1] - ab[1] * ac[0],
    ];
    Some((cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt() / len)
}

/// Every object of a generated dataset and of its base scans: the inserted ones from each
/// output scan, the real ones (labels of `real_classes`, learning-class names of the dataset's
/// label table) from its base scan, in scan order.
pub fn dataset_objects(
    dataset: &Path,
    base: &Path,
    real_classes: &[String],
) -> Result<Vec<ObjectCues>> {
    let ds = DatasetJson::read(dataset)?;
    let manifest = ds.manifest(dataset)?;
    let real_ids = real_object_labels(&manifest.labels, real_classes)
        .map_err(|m| Error::usage(format!("--real-objects: {m}")))?;
    let by_key = |scans: Vec<ScanRef>| -> BTreeMap<String, ScanRef> {
        scans.into_iter().map(|s| (s.key(), s)).collect()
    };
    let base_scans = by_key(list_scans(base, manifest.file.base.layout, None)?);
    let out_scans = by_key(list_scans(dataset, BaseLayout::Semantickitti, None)?);
    let beams = manifest.file.sensor.beams;
    let anomaly = ds.anomaly_label;
    let name = |id: u16| manifest.labels.name(id).unwrap_or("?").to_string();
    let lines = read_insertions(dataset)?;
    let per_scan: Vec<Vec<ObjectCues>> = lines
        .par_iter()
        .map(|line| -> Result<Vec<ObjectCues>> {
            let missing = |what: &str| {
                Error::invalid(
                    dataset,
                    format!("scan {} of insertions.jsonl has no {what} scan", line.scan),
                )
            };
            let b = base_scans.get(&line.scan).ok_or_else(|| missing("base"))?;
            let (points, labels) = read_labeled_scan(&b.scan, &b.labels)?;
            let view =
                ScanView::new(&points, b.tag.as_deref(), beams).map_err(|e| e.in_scan(&b.scan))?;
            let mut objects =
                view.objects(&labels, |l| real_ids.contains(&l), name, &line.scan, false);
            if !line.objects.is_empty() {
                let o = out_scans.get(&line.scan).ok_or_else(|| missing("output"))?;
                let (points, labels) = read_labeled_scan(&o.scan, &o.labels)?;
                let view = ScanView::new(&points, o.tag.as_deref(), beams)
                    .map_err(|e| e.in_scan(&o.scan))?;
                objects.extend(view.objects(&labels, |l| l == anomaly, name, &line.scan, true));
            }
            Ok(objects)
        })
        .collect::<Result<_>>()?;
    Ok(per_scan.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic scan of 64 rings, 2000 steps a turn, on a flat floor 1.73 m below and a
    /// wall; one object of known cues in it, 8 m out.
    fn scan() -> (Vec<Point>, Vec<Label>) {
        let (mut pts, mut labels) = (Vec::new(), Vec::new());
        for ring in 0..64 {
            let el = (2.0 - 24.0 * ring as f64 / 63.0).to_radians();
            for j in 0..2000 {
                // Counter-clockwise from straight ahead, as KITTI stores a turn; the object
                // spans the ±180° seam.
                let az = (j as f64 * 0.18).to_radians();
                // Floor where the beam looks down and hits it before the wall, a wall
                // 12-22 m away otherwise (its range varies, so the rings' h can be fitted).
                let wall = 12.0 + 10.0 * az.sin().powi(2);
                let r = if el < 0.0 && 1.73 / (-el).tan() < wall {
                    1.73 / (-el).sin()
                } else {
                    wall / el.cos()
                };
                let on_object = (30..=34).contains(&ring) && (1000..1020).contains(&j);
                // Object: every other step dropped on ring 32, intensities 0 or 0.4.
                if on_object && ring == 32 && j % 2 == 1 {
                    continue;
                }
                let r = if on_object { r.min(8.0) } else { r };
                let i = if on_object && j % 4 == 0 { 0.0 } else { 0.4 };
                pts.push([
                    (r * el.cos() * az.cos()) as f32,
                    (r * el.cos() * az.sin()) as f32,
                    (r * el.sin()) as f32,
                    i,
                ]);
                labels.push(Label(if on_object { 2 | (7 << 16) } else { 40 }));
            }
        }
        (pts, labels)
    }

    #[test]
    fn an_objects_cues_are_what_its_points_show() {
        let (pts, labels) = scan();
        let view = ScanView::new(&pts, None, 64).unwrap();
        let objs = view.objects(&labels, |l| l == 2, |_| "anomaly".into(), "08/000000", true);
        assert_eq!(objs.len(), 1);
        let o = &objs[0];
        assert_eq!(o.instance, 7);
        // 4 full rings of 20 and one of 10 of its 19 steps: 90 points over 5 x 20 steps, ring
        // 32's dropped steps holding no return.
        assert_eq!(o.points, 90);
        assert!((o.return_rate.unwrap() - 90.0 / 99.0).abs() < 1e-9, "{o:?}");
        assert!(
            (o.points_per_step.unwrap() - 90.0 / 99.0).abs() < 1e-9,
            "{o:?}"
        );
        // Points 8 m out on a sphere: the chord's sagitta over 0.18° steps, under a mm.
        let noise = o.surface_noise_mm.unwrap();
        assert!(noise < 0.1, "{noise}");
        assert!(o.ring_residual_deg.unwrap() < 1e-3, "{o:?}");
        // Intensities 0 at every 4th step: a quarter zeros on the full rings.
        let zeros = o.zero_share.unwrap();
        assert!((zeros - 25.0 / 90.0).abs() < 1e-9, "{zeros}");
        let (m, share): (f64, f64) = (0.4 * 65.0 / 90.0, 25.0 / 90.0);
        let sd = (share * m * m + (1.0 - share) * (0.4 - m) * (0.4 - m)).sqrt();
        assert!((o.intensity_cv.unwrap() - sd / m).abs() < 1e-6, "{o:?}");
        assert!((o.range_m - 8.0).abs() < 1e-3, "{o:?}");
    }
}
