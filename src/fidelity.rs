//! How well a generated dataset's objects follow the beams of the scans they were put into:
//! the two numbers the sampling modes are compared by. Per scan with objects, the base scan's
//! sensor is estimated (`rings::estimate`); then, pooled over the dataset:
//!
//! - ring residual: |el − (θ_k + asin(h_k / r))| to the nearest ring model, the median over
//!   object points against the median over the kept real points 4-50 m away;
//! - density: per (object, ring) pair, the object's points per degree of azimuth against the
//!   base scan's on the same ring and interval, the median over pairs.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::dataset::{read_insertions, DatasetJson};
use crate::error::Result;
use crate::io::{read_labeled_scan, read_scan, Point};
use crate::layout::list_scans;
use crate::manifest::{BaseLayout, SamplingMode};
use crate::rings::median;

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
    })
}
