//! Range noise per ring (`RangeNoise`), from the second differences of three consecutive
//! returns on the scan's own locally planar ground.

use super::{mad_sigma, range_m, Turns, MIN_RANGE_M, MIN_TRIPLES, NEIGHBOUR_STEPS};
use crate::io::{Label, Point};
use crate::rings::{median, SensorEstimate};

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
        Self::estimate_on(points, labels, sensor, &Turns::of(points, sensor), planar)
    }

    /// [`RangeNoise::estimate`] on the rings' points along their turns (`Turns`).
    pub(super) fn estimate_on(
        points: &[Point],
        labels: &[Label],
        sensor: &SensorEstimate,
        turns: &Turns,
        planar: impl Fn(u16) -> bool,
    ) -> Option<Self> {
        let rings = sensor.rings.len();
        let mut sigma = vec![f64::NAN; rings];
        let mut triples = vec![0; rings];
        for (k, m) in turns.members.iter().enumerate() {
            let step = sensor.rings[k].azimuth_step_deg;
            let near =
                |a: usize, b: usize| turns.gap_deg(a as u32, b as u32) <= NEIGHBOUR_STEPS * step;
            let mut e = Vec::new();
            for w in m.windows(3) {
                let [a, b, c] = [w[0], w[1], w[2]].map(|i| i as usize);
                let l = labels[b].semantic();
                if !planar(l) || labels[a].semantic() != l || labels[c].semantic() != l {
                    continue;
                }
                let (pa, pb, pc) = (&points[a], &points[b], &points[c]);
                if range_m(pb) < MIN_RANGE_M || !near(a, b) || !near(b, c) {
                    continue;
                }
                e.push(range_m(pb) - 0.5 * (range_m(pa) + range_m(pc)));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{synthetic_scan, SensorProfile};

    /// The synthetic KITTI-like sensor adds N(0, 0.015 m) to every range: the estimate finds
    /// it ring by ring on the scene's road and sidewalks, each ring within four standard errors
    /// of a MAD estimate from its triples (efficiency 0.37: 1 / √(0.74 n)), and their median
    /// within 10 %.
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
            let tolerance = 4.0 / (0.74 * *t as f64).sqrt();
            assert!(
                (s / truth - 1.0).abs() <= tolerance,
                "ring {k}: σ {s} from {t} triples, truth {truth}"
            );
        }
        let mut sigma: Vec<f64> = read.iter().map(|r| r.1).collect();
        let median = median(&mut sigma).unwrap();
        assert!((median / truth - 1.0).abs() < 0.1, "median σ {median}");
    }
}
