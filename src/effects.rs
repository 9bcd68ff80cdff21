//! Sensor effects estimated from a scan itself (`generate --sensor-effects scan`, PROTOCOL.md
//! §5b): inserted objects as imperfect as the real surfaces around them. The paper's mode
//! (`none`, the default) leaves objects perfect; its outputs are unchanged by this module.
//!
//! So far one effect: **range noise per ring.** On the scan's own locally planar surfaces
//! (the ground classes the split allows objects on), three consecutive returns of a ring,
//! each within 1.5 native steps of the next, give the second difference of their ranges,
//! e = r_b − (r_a + r_c) / 2. On a plane seen along a ring the ranges' own curvature is far
//! below a millimetre at these steps, so e is the noise: with independent range noise of
//! deviation σ per return, var e = 1.5 σ², and σ = 1.4826 MAD(e) / √1.5 (the median absolute
//! deviation, robust to edges and the odd non-planar triple). A ring with fewer than
//! `MIN_TRIPLES` triples takes the median σ of the rings that have them. Each object point then
//! moves along its beam by N(0, σ of its ring), drawn from the scan's stream.

use crate::io::{Label, Point};
use crate::rings::{median, RingSource, SensorEstimate};

/// A ring's σ is read from at least this many triples.
pub const MIN_TRIPLES: usize = 100;
const NEIGHBOUR_STEPS: f64 = 1.5;
/// Returns nearer than this are not used (the ego vehicle, motion-compensation smear).
const MIN_RANGE_M: f64 = 2.5;

/// Which effects a run gives its objects.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorEffects {
    /// The paper's: objects as the model makes them.
    #[default]
    None,
    /// Estimated per scan from the scan itself.
    Scan,
}

impl SensorEffects {
    pub fn is_none(&self) -> bool {
        *self == SensorEffects::None
    }

    pub fn as_str(self) -> &'static str {
        match self {
            SensorEffects::None => "none",
            SensorEffects::Scan => "scan",
        }
    }
}

impl std::str::FromStr for SensorEffects {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(SensorEffects::None),
            "scan" => Ok(SensorEffects::Scan),
            _ => Err(format!("{s:?}: expected none or scan")),
        }
    }
}

/// The range noise of each ring of a scan, m.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeNoise {
    /// Per ring (the estimate's numbering).
    pub sigma_m: Vec<f64>,
    /// Triples each ring's σ was read from (0: it took the median of the others).
    pub triples: Vec<usize>,
}

impl RangeNoise {
    /// Estimate from the scan's points on surfaces `planar` accepts (by semantic label), with
    /// its rings `sensor`. None when no ring has enough triples.
    pub fn estimate(
        points: &[Point],
        labels: &[Label],
        sensor: &SensorEstimate,
        planar: impl Fn(u16) -> bool,
    ) -> Option<Self> {
        let rings = sensor.rings.len();
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); rings];
        for (i, &r) in sensor.ring_of.iter().enumerate() {
            members[r as usize].push(i as u32);
        }
        let azimuth = |p: &Point| crate::math::atan2(p[1] as f64, p[0] as f64).to_degrees();
        let range = |p: &Point| {
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            (x * x + y * y + z * z).sqrt()
        };
        let mut sigma = vec![f64::NAN; rings];
        let mut triples = vec![0; rings];
        for (k, m) in members.iter_mut().enumerate() {
            // A ring's returns along the turn: the stored order is it for every order but
            // clustered elevations.
            if sensor.source == RingSource::ElevationClusters {
                m.sort_by(|&a, &b| {
                    azimuth(&points[a as usize]).total_cmp(&azimuth(&points[b as usize]))
                });
            }
            let step = sensor.rings[k].azimuth_step_deg;
            let near = |a: &Point, b: &Point| {
                let d = (azimuth(a) - azimuth(b)).abs();
                d.min(360.0 - d) <= NEIGHBOUR_STEPS * step
            };
            let mut e = Vec::new();
            for w in m.windows(3) {
                let [a, b, c] = [w[0], w[1], w[2]].map(|i| i as usize);
                let l = labels[b].semantic();
                if !planar(l) || labels[a].semantic() != l || labels[c].semantic() != l {
                    continue;
                }
                let (pa, pb, pc) = (&points[a], &points[b], &points[c]);
                if range(pb) < MIN_RANGE_M || !near(pa, pb) || !near(pb, pc) {
                    continue;
                }
                e.push(range(pb) - 0.5 * (range(pa) + range(pc)));
            }
            triples[k] = e.len();
            if e.len() >= MIN_TRIPLES {
                sigma[k] = mad_sigma(&mut e) / 1.5f64.sqrt();
            }
        }
        let mut known: Vec<f64> = sigma.iter().copied().filter(|s| s.is_finite()).collect();
        let fallback = median(&mut known)?;
        for (s, t) in sigma.iter_mut().zip(triples.iter_mut()) {
            if !s.is_finite() {
                *s = fallback;
                *t = 0;
            }
        }
        Some(RangeNoise {
            sigma_m: sigma,
            triples,
        })
    }
}

/// 1.4826 × the median absolute deviation from the median: σ for Gaussian values.
fn mad_sigma(v: &mut [f64]) -> f64 {
    let m = median(v).unwrap_or(0.0);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    1.4826 * median(&mut dev).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{synthetic_scan, SensorProfile};

    /// The synthetic KITTI-like sensor adds N(0, 0.015 m) to every range: the estimate finds
    /// it ring by ring on the scene's road and sidewalks (13.7-17.1 mm on scene 0).
    #[test]
    fn range_noise_is_read_back_from_a_synthetic_scan_of_known_noise() {
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let truth = profile.range_noise_m;
        assert_eq!(truth, 0.015);
        let (points, labels) = synthetic_scan(&profile, 0, 0).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        // The ground classes a split allows objects on (road, parking, sidewalk, other-ground)
        // and lane markings, as the generator reads them.
        let planar = |l: u16| matches!(l, 40 | 44 | 48 | 49 | 60);
        let noise = RangeNoise::estimate(&points, &labels, &sensor, planar).unwrap();
        let read: Vec<(usize, f64)> = (noise.triples.iter().zip(&noise.sigma_m))
            .filter(|(t, _)| **t > 0)
            .map(|(t, s)| (*t, *s))
            .collect();
        assert!(read.len() >= 48, "only {} rings read", read.len());
        for (k, (t, s)) in read.iter().enumerate() {
            assert!(
                (0.8 * truth..=1.25 * truth).contains(s),
                "ring {k}: σ {s} from {t} triples, truth {truth}"
            );
        }
    }
}
