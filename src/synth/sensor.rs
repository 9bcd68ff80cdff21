//! Synthetic LiDAR sensors (profiles in `manifests/synthetic-sensors.toml`), scanning a scene
//! by ray casting with parry3d.

use std::collections::BTreeMap;

use crate::math::{gaussian, sin_cos};
use parry3d::math::{Isometry, Point as PPoint, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{FeatureId, TriMesh};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::io::{Label, Point};
use crate::manifest::BaseLayout;

use super::scene::{Material, Scene};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    pub layout: BaseLayout,
    pub sequence: String,
    /// [first_deg, last_deg, beams], top to bottom.
    pub elevation_blocks: Vec<(f64, f64, usize)>,
    pub azimuth_steps: usize,
    pub mount_height_m: f64,
    pub max_range_m: f64,
    pub range_noise_m: f64,
    pub dropout: f64,
    pub intensity_scale: f64,
    /// Per-laser corrections (absent: an ideal sensor, every laser at the origin on its
    /// nominal elevation).
    #[serde(default)]
    pub calibration: Option<CalibrationSpread>,
    /// What the sensor writes imperfectly, with known parameters (absent: as the ray tracer
    /// computes it): the truth `--sensor-effects scan`'s estimators are tested against.
    #[serde(default)]
    pub imperfections: Option<Imperfections>,
    pub labels: BTreeMap<String, u16>,
}

/// A synthetic sensor's known imperfections.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Imperfections {
    /// Intensities are written on this grid (after `intensity_scale`): KITTI's 0.01.
    pub intensity_step: f64,
    /// A return reads exactly 0 with this probability.
    pub zero_share: f64,
    /// Each firing's azimuth strays from its even step by N(0, this) degrees.
    pub azimuth_jitter_deg: f64,
}

/// How far this sensor's lasers sit from the ideal, as Velodyne's calibration files describe a
/// real unit: each laser's elevation off the nominal table, its vertical offset from the
/// origin (one range per elevation block: the HDL-64E's upper and lower blocks differ), and its
/// azimuth offset. The lasers are drawn once per profile, so every scan shares them.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSpread {
    pub elevation_jitter_deg: f64,
    /// [min, max] per elevation block.
    pub vertical_offset_m: Vec<(f64, f64)>,
    pub azimuth_offset_deg: f64,
}

/// One laser of a synthetic sensor: the truth the ring estimator is tested against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Laser {
    pub elevation_deg: f64,
    /// A point is at xy = d cos θ − h sin θ, z = d sin θ + h cos θ.
    pub vertical_offset_m: f64,
    pub azimuth_offset_deg: f64,
}

#[derive(Deserialize)]
struct ProfilesFile {
    sensor: BTreeMap<String, SensorProfile>,
}

impl SensorProfile {
    /// A built-in profile: `semantickitti`, `semanticposs` or `nuscenes`.
    pub fn builtin(name: &str) -> Result<Self> {
        let text = include_str!("../../manifests/synthetic-sensors.toml");
        let mut f: ProfilesFile = toml::from_str(text)
            .map_err(|e| Error::invalid("manifests/synthetic-sensors.toml", e.to_string()))?;
        let names: Vec<String> = f.sensor.keys().cloned().collect();
        let p = f.sensor.remove(name).ok_or_else(|| {
            Error::usage(format!(
                "no synthetic sensor {name:?} (have: {})",
                names.join(", ")
            ))
        })?;
        for m in super::scene::MATERIALS {
            if !p.labels.contains_key(m.key()) {
                return Err(Error::invalid(
                    "manifests/synthetic-sensors.toml",
                    format!("sensor {name}: no label for {}", m.key()),
                ));
            }
        }
        Ok(p)
    }

    pub fn elevations_deg(&self) -> Vec<f64> {
        let mut out = Vec::new();
        for &(a, b, n) in &self.elevation_blocks {
            for k in 0..n {
                out.push(if n == 1 {
                    a
                } else {
                    a + (b - a) * k as f64 / (n - 1) as f64
                });
            }
        }
        out
    }

    /// The sensor's lasers, top to bottom.
    pub fn lasers(&self) -> Vec<Laser> {
        let nominal = self.elevations_deg();
        let Some(c) = &self.calibration else {
            return nominal
                .into_iter()
                .map(|e| Laser {
                    elevation_deg: e,
                    vertical_offset_m: 0.0,
                    azimuth_offset_deg: 0.0,
                })
                .collect();
        };
        let mut rng = super::keyed_stream(&[
            b"lidar-ood/synth/calibration/v1",
            self.sequence.as_bytes(),
            &(nominal.len() as u64).to_le_bytes(),
        ]);
        let mut out = Vec::with_capacity(nominal.len());
        let mut k = 0;
        for (b, &(_, _, n)) in self.elevation_blocks.iter().enumerate() {
            let (lo, hi) = c.vertical_offset_m[b.min(c.vertical_offset_m.len() - 1)];
            for _ in 0..n {
                out.push(Laser {
                    elevation_deg: nominal[k]
                        + rng.random_range(-c.elevation_jitter_deg..=c.elevation_jitter_deg),
                    vertical_offset_m: rng.random_range(lo..=hi),
                    azimuth_offset_deg: rng
                        .random_range(-c.azimuth_offset_deg..=c.azimuth_offset_deg),
                });
                k += 1;
            }
        }
        out
    }

    pub fn label_of(&self, m: Material) -> u16 {
        self.labels[m.key()]
    }
}

/// Scan the scene: one ray per laser and azimuth step, ring by ring as KITTI stores its scans:
/// each ring a full counter-clockwise turn from straight ahead, the top laser first. A laser
/// fires from its offset origin, so its points lie on el = θ + asin(h / r) seen from the sensor.
/// Each point's cell of the lasers × steps grid comes with it (laser · steps + step of the
/// turn), ascending.
pub fn scan(
    profile: &SensorProfile,
    scene: &Scene,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Point>, Vec<Label>, Vec<u32>)> {
    let tris = scene.geometry.triangles();
    let verts: Vec<PPoint<f32>> = scene
        .geometry
        .vertices
        .iter()
        .map(|v| PPoint::new(v[0] as f32, v[1] as f32, v[2] as f32))
        .collect();
    let indices: Vec<[u32; 3]> = tris.iter().map(|(t, _)| *t).collect();
    // Per triangle: material and instance (faces split into triangles in order).
    let mut tri_info = Vec::with_capacity(tris.len());
    for (f, face) in scene.geometry.faces.iter().enumerate() {
        for _ in 1..face.len() - 1 {
            tri_info.push((scene.geometry.tags[f], scene.instances[f]));
        }
    }
    let n_tri = indices.len() as u32;
    let mesh = TriMesh::new(verts, indices)
        .map_err(|e| Error::usage(format!("synthetic scene mesh: {e:?}")))?;
    let iso = Isometry::identity();
    let mut points = Vec::new();
    let mut labels = Vec::new();
    let mut cells = Vec::new();
    for (row, laser) in profile.lasers().iter().enumerate() {
        let el = laser.elevation_deg.to_radians();
        let se_ce = sin_cos(el);
        // The laser's grid is offset + (j + ½) step; its turn is stored from the first return
        // at or past straight ahead, as KITTI's rings are.
        let step = std::f64::consts::TAU / profile.azimuth_steps as f64;
        let offset = laser.azimuth_offset_deg.to_radians();
        let first = (-offset / step - 0.5).ceil() as i64;
        let imperfect = profile.imperfections;
        for k in first..first + profile.azimuth_steps as i64 {
            // An imperfect sensor's firing strays from its step (drawn first, every firing).
            let stray = imperfect.map_or(0.0, |p| gaussian(rng, p.azimuth_jitter_deg.to_radians()));
            let turn = offset + (k as f64 + 0.5) * step + stray;
            // atan2's range, (-π, π]: the turn starts at 0 and wraps at the back.
            let az = turn
                - std::f64::consts::TAU
                    * ((turn + std::f64::consts::PI) / std::f64::consts::TAU).floor();
            let ((se, ce), (sa, ca)) = (se_ce, sin_cos(az));
            let dir = [ce * ca, ce * sa, se];
            let h = laser.vertical_offset_m;
            let o = [-h * se * ca, -h * se * sa, h * ce];
            let ray = Ray::new(
                PPoint::new(o[0] as f32, o[1] as f32, o[2] as f32),
                Vector::new(dir[0] as f32, dir[1] as f32, dir[2] as f32),
            );
            let hit = mesh.cast_ray_and_get_normal(&iso, &ray, profile.max_range_m as f32, false);
            let drop = rng.random::<f64>() < profile.dropout;
            let n = gaussian(rng, profile.range_noise_m);
            let jitter: f64 = rng.random();
            let reads_zero = imperfect.is_some_and(|p| rng.random::<f64>() < p.zero_share);
            let Some(hit) = hit else { continue };
            if drop {
                continue;
            }
            let tri = match hit.feature {
                FeatureId::Face(f) => f % n_tri,
                _ => continue,
            };
            let (tag, inst) = tri_info[tri as usize];
            let m = Material::from_tag(tag);
            let r = hit.time_of_impact as f64 + n;
            let cos = (hit.normal.x as f64 * dir[0]
                + hit.normal.y as f64 * dir[1]
                + hit.normal.z as f64 * dir[2])
                .abs();
            let i = (m.reflectivity()
                * (0.35 + 0.65 * cos)
                * (0.9 + 0.2 * jitter)
                * (1.0 - r / (2.0 * profile.max_range_m)))
                .clamp(0.0, 0.99);
            let written = match imperfect {
                Some(_) if reads_zero => 0.0,
                Some(p) => {
                    (i * profile.intensity_scale / p.intensity_step).round() * p.intensity_step
                }
                None => i * profile.intensity_scale,
            };
            points.push([
                (o[0] + r * dir[0]) as f32,
                (o[1] + r * dir[1]) as f32,
                (o[2] + r * dir[2]) as f32,
                written as f32,
            ]);
            labels.push(Label::new(profile.label_of(m), inst));
            cells.push((row * profile.azimuth_steps) as u32 + (k - first) as u32);
        }
    }
    Ok((points, labels, cells))
}
