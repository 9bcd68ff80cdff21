//! How well a generated dataset's objects follow the beams of the scans they were put into:
//! the two numbers the sampling modes are compared by. Per scan with objects, the base scan's
//! sensor is estimated (`rings::estimate`); then, pooled over the dataset:
//!
//! - ring residual: |el − (θ_k + asin(h_k / r))| to the nearest ring model, the median over
//!   object points against the median over the kept real points 4-50 m away;
//! - density: per (object, ring) pair, the object's points per degree of azimuth against the
//!   base scan's on the same ring and interval, the median over pairs;
//! - surface noise: on the output scan's rings (read off its point order), each return whose
//!   two azimuth neighbours on its ring lie within 1.5 native steps and carry its label, its
//!   distance from their chord; the median over object returns against the median over the
//!   real ones at the same range (5 m bins, each real return weighted so that the bins count
//!   as the objects' do), every label's and the allowed ground's.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::dataset::{read_insertions, DatasetJson};
use crate::error::Result;
use crate::io::{read_labeled_scan, read_scan, Label, Point};
use crate::layout::list_scans;
use crate::manifest::{BaseLayout, SamplingMode};
use crate::rings::{median, SensorEstimate};

#[derive(Debug, Clone, Serialize)]
pub struct DatasetFidelity {
    pub dataset: String,
    pub split: String,
    pub sampling: SamplingMode,
    pub scans_with_objects: usize,
    pub object_points: usize,
    pub real_residual_deg: f64,
    pub object_residual_deg: f64,
    /// Object over real residual.
    pub residual_ratio: f64,
    pub density_ratio: Option<f64>,
    /// (object, ring) pairs the density is the median of.
    pub density_pairs: usize,
    /// The ring residuals again with each base scan's sweep motion modelled
    /// (`rings::sweep_motion`), where it could be fitted: real points, object points.
    pub moving_residual_deg: Option<[f64; 2]>,
    pub surface_noise_mm: Option<SurfaceNoiseMm>,
}

/// Degrees, in fixed point down to a thousandth and in exponent form below (exact sensors).
fn degrees(d: f64) -> String {
    if d.abs() >= 1e-3 || d == 0.0 {
        format!("{d:.4}°")
    } else {
        format!("{d:.1e}°")
    }
}

impl std::fmt::Display for DatasetFidelity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} {} ({} sampling): {} scans with objects, {} object points",
            self.dataset,
            self.split,
            self.sampling.as_str(),
            self.scans_with_objects,
            self.object_points
        )?;
        write!(
            f,
            "  ring residual, median: real points {}, object points {}",
            degrees(self.real_residual_deg),
            degrees(self.object_residual_deg)
        )?;
        // A ratio of two float32 rounding errors says nothing.
        if self.real_residual_deg >= 1e-3 {
            write!(f, " ({:.2}x)", self.residual_ratio)?;
        }
        writeln!(f)?;
        if let Some([real, object]) = self.moving_residual_deg {
            writeln!(
                f,
                "  with the sweeps' motion modelled: real points {}, object points {}",
                degrees(real),
                degrees(object)
            )?;
        }
        if let Some(n) = self.surface_noise_mm {
            write!(
                f,
                "  surface noise, median: object returns {:.2} mm; real returns at their ranges \
                 {:.2} mm ({:.2}x)",
                n.objects,
                n.every_label,
                n.objects / n.every_label
            )?;
            if let Some(g) = n.ground {
                write!(
                    f,
                    ", on the allowed ground {g:.2} mm ({:.2}x)",
                    n.objects / g
                )?;
            }
            writeln!(f)?;
        }
        match self.density_ratio {
            Some(d) => writeln!(
                f,
                "  object points per degree on a ring against the base scan's, median of {} \
                 (object, ring) pairs: {d:.2}x",
                self.density_pairs
            ),
            None => writeln!(f, "  object density: no (object, ring) pair of 5 points"),
        }
    }
}

/// Measure the dataset in `dataset` against the base scans in `base` it was made from.
pub fn measure(base: &Path, dataset: &Path) -> Result<DatasetFidelity> {
    let ds = DatasetJson::read(dataset)?;
    let manifest = ds.manifest(dataset)?;
    let base_scans: BTreeMap<String, _> = list_scans(base, manifest.file.base.layout, None)?
        .into_iter()
        .map(|s| (s.key(), s))
        .collect();
    let out_scans: BTreeMap<String, _> = list_scans(dataset, BaseLayout::Semantickitti, None)?
        .into_iter()
        .map(|s| (s.key(), s))
        .collect();
    let (mut real, mut object, mut density) = (Vec::new(), Vec::new(), Vec::new());
    let (mut real_moving, mut object_moving) = (Vec::new(), Vec::new());
    let mut noise = SurfaceNoise::default();
    let split = manifest.split(&ds.identity.split)?;
    let ground = crate::generate::grid::AllowedSurfaces::new(&split.surfaces, &manifest.labels);
    let mut scans = 0;
    for line in read_insertions(dataset)? {
        if line.objects.is_empty() {
            continue;
        }
        let missing = |what: &str| {
            crate::error::Error::invalid(
                dataset,
                format!("scan {} of insertions.jsonl has no {what} scan", line.scan),
            )
        };
        let b = base_scans.get(&line.scan).ok_or_else(|| missing("base"))?;
        let o = out_scans.get(&line.scan).ok_or_else(|| missing("output"))?;
        let base_points = read_scan(&b.scan)?;
        let rows = manifest.file.sensor.beams;
        let sensor = crate::rings::estimate_scan(&base_points, b.tag.as_deref(), rows)
            .map_err(|e| e.in_scan(&b.scan))?;
        let (points, labels) = read_labeled_scan(&o.scan, &o.labels)?;
        let kept: Vec<Point> = (points.iter().zip(&labels))
            .filter(|(_, l)| l.semantic() != ds.anomaly_label)
            .map(|(p, _)| *p)
            .collect();
        let objects: Vec<Vec<Point>> = (line.objects.iter())
            .map(|rec| {
                (points.iter().zip(&labels))
                    .filter(|(_, l)| {
                        l.semantic() == ds.anomaly_label && l.instance() == rec.instance
                    })
                    .map(|(p, _)| *p)
                    .collect()
            })
            .collect();
        let slices: Vec<&[Point]> = objects.iter().map(Vec::as_slice).collect();
        real.extend(sensor.real_residuals_deg(&kept));
        object.extend(
            slices
                .iter()
                .flat_map(|o| o.iter())
                .map(|p| sensor.residual_deg(p)),
        );
        density.extend(sensor.density_ratios(&base_points, &slices));
        let out_sensor = crate::rings::estimate_scan(&points, o.tag.as_deref(), rows)
            .map_err(|e| e.in_scan(&o.scan))?;
        noise.add(&points, &labels, &out_sensor, ds.anomaly_label, |l| {
            ground.contains(l)
        });
        if let Some(motion) = crate::rings::sweep_motion(&base_points, &sensor) {
            real_moving.extend(
                (kept.iter())
                    .filter(|p| crate::rings::compared(p))
                    .map(|p| motion.residual_deg(p)),
            );
            object_moving.extend(
                slices
                    .iter()
                    .flat_map(|o| o.iter())
                    .map(|p| motion.residual_deg(p)),
            );
        }
        scans += 1;
    }
    let object_points = object.len();
    let real_residual_deg = median(&mut real).unwrap_or(f64::NAN);
    let object_residual_deg = median(&mut object).unwrap_or(f64::NAN);
    Ok(DatasetFidelity {
        dataset: ds.identity.dataset.clone(),
        split: ds.identity.split.clone(),
        sampling: ds.identity.sampling,
        scans_with_objects: scans,
        object_points,
        real_residual_deg,
        object_residual_deg,
        residual_ratio: object_residual_deg / real_residual_deg,
        density_pairs: density.len(),
        density_ratio: median(&mut density),
        moving_residual_deg: match (median(&mut real_moving), median(&mut object_moving)) {
            (Some(r), Some(o)) => Some([r, o]),
            _ => None,
        },
        surface_noise_mm: noise.medians(),
    })
}

/// Width of the range bins surface noise is matched in, m.
const NOISE_BIN_M: f64 = 5.0;

/// Surface noise, mm: the median distance of a return from the chord of its two ring
/// neighbours, for the objects and for the real returns at the objects' ranges.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SurfaceNoiseMm {
    pub objects: f64,
    /// The real returns on the split's allowed ground (the surfaces objects stand on, and the
    /// range noise is read on); None where no object bin has any.
    pub ground: Option<f64>,
    /// Every real return (vegetation and terrain, rougher than any surface, among them).
    pub every_label: f64,
}

/// Chord distances (mm) of object, real and real ground returns, by range bin.
#[derive(Default)]
struct SurfaceNoise {
    object: BTreeMap<u32, Vec<f64>>,
    real: BTreeMap<u32, Vec<f64>>,
    ground: BTreeMap<u32, Vec<f64>>,
}

impl SurfaceNoise {
    /// The scan's returns with two ring neighbours of their own label within 1.5 native steps
    /// of azimuth, each side.
    fn add(
        &mut self,
        points: &[Point],
        labels: &[Label],
        sensor: &SensorEstimate,
        anomaly: u16,
        ground: impl Fn(Label) -> bool,
    ) {
        let mut rings: Vec<Vec<(f64, usize)>> = vec![Vec::new(); sensor.rings.len()];
        for (i, (p, &r)) in points.iter().zip(&sensor.ring_of).enumerate() {
            let az = crate::math::atan2(p[1] as f64, p[0] as f64).to_degrees();
            rings[r as usize].push((az, i));
        }
        for (ring, turn) in rings.iter_mut().enumerate() {
            let step = sensor.rings[ring].azimuth_step_deg;
            turn.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for w in turn.windows(3) {
                let [a, b, c] = [w[0].1, w[1].1, w[2].1];
                if labels[a] != labels[b]
                    || labels[c] != labels[b]
                    || w[1].0 - w[0].0 > 1.5 * step
                    || w[2].0 - w[1].0 > 1.5 * step
                {
                    continue;
                }
                let Some(d) =
                    crate::audit::objects::chord_distance(&points[a], &points[b], &points[c])
                else {
                    continue;
                };
                let p = &points[b];
                let range = (p[0] as f64).hypot(p[1] as f64).hypot(p[2] as f64);
                let bin = (range / NOISE_BIN_M) as u32;
                let mm = d * 1000.0;
                if labels[b].semantic() == anomaly {
                    self.object.entry(bin).or_default().push(mm);
                } else {
                    self.real.entry(bin).or_default().push(mm);
                    if ground(labels[b]) {
                        self.ground.entry(bin).or_default().push(mm);
                    }
                }
            }
        }
    }

    /// The objects' median over their range bins that hold real returns, and each real
    /// median with every real return weighted so that its bin counts as many returns as the
    /// objects have there; None without object returns in such a bin.
    fn medians(&self) -> Option<SurfaceNoiseMm> {
        let mut objects: Vec<f64> = (self.object.iter())
            .filter(|(bin, _)| self.real.contains_key(bin))
            .flat_map(|(_, o)| o.iter().copied())
            .collect();
        Some(SurfaceNoiseMm {
            objects: median(&mut objects)?,
            ground: self.matched(&self.ground),
            every_label: self.matched(&self.real)?,
        })
    }

    /// The median of `real`, range-matched to the objects.
    fn matched(&self, real: &BTreeMap<u32, Vec<f64>>) -> Option<f64> {
        let mut weighted: Vec<(f64, f64)> = Vec::new();
        for (bin, o) in &self.object {
            if let Some(r) = real.get(bin) {
                let w = o.len() as f64 / r.len() as f64;
                weighted.extend(r.iter().map(|&d| (d, w)));
            }
        }
        weighted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let half = weighted.iter().map(|x| x.1).sum::<f64>() / 2.0;
        let mut sum = 0.0;
        (weighted.iter())
            .find(|x| {
                sum += x.1;
                sum >= half
            })
            .map(|x| x.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The real returns are weighted by range bin as the objects are: one object return near
    /// and three far give the far returns' level, however many near returns the scan has.
    #[test]
    fn real_noise_is_matched_to_the_objects_ranges() {
        let mut n = SurfaceNoise::default();
        n.real.insert(0, vec![1.0; 10]);
        n.real.insert(1, vec![5.0; 2]);
        n.real.insert(7, vec![50.0; 100]);
        n.object.insert(0, vec![2.0]);
        n.object.insert(1, vec![4.0; 3]);
        // An object bin without real returns counts for neither.
        n.object.insert(9, vec![90.0; 10]);
        let m = n.medians().unwrap();
        assert_eq!(m.every_label, 5.0);
        assert_eq!(m.objects, 4.0);
        assert_eq!(m.ground, None);
    }
}
