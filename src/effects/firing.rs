//! Where a ring fires: its returns' azimuth jitter about an even step (`AzimuthJitter`) and
//! how often its next return comes half a native step on (`HalfSteps`).

use super::{mad_sigma, range_m, Turns, MIN_RANGE_M, MIN_TRIPLES};
use crate::io::Point;
use crate::rings::{median, RingSource, SensorEstimate};

/// How far each ring's returns stray in azimuth from an even step, degrees. Three consecutive
/// returns of a ring, each gap within a quarter step of one step, give the second difference
/// of their azimuths, e = (a_c − a_b) − (a_b − a_a); with independent offsets of deviation σ per
/// return, var e = 6 σ², so σ = 1.4826 MAD(e) / √6. (The half steps of a ring, 15 % of the
/// KITTI gaps, are left out: only whole steps are read.) A ring with fewer than `MIN_TRIPLES`
/// triples takes the median σ of the rings that have them; a scan stored firing by firing has
/// σ 0, its objects take the real firings' beams.
#[derive(Debug, Clone, PartialEq)]
pub struct AzimuthJitter {
    pub sigma_deg: Vec<f64>,
    /// Triples each ring's σ was read from (0: it took the median).
    pub triples: Vec<usize>,
}

impl AzimuthJitter {
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Self {
        Self::estimate_on(points, sensor, &Turns::of(points, sensor))
    }

    /// [`AzimuthJitter::estimate`] on the rings' points along their turns.
    pub(super) fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
        let gap = Turns::signed_gap;
        let (sigma_deg, triples) = read_ring_azimuths(points, sensor, turns, |k, az| {
            let step = sensor.rings[k].azimuth_step_deg;
            let whole = |g: f64| (g.abs() / step - 1.0).abs() <= 0.25;
            let mut e: Vec<f64> = (az.windows(3))
                .filter_map(|w| {
                    let (g1, g2) = (gap(w[0], w[1]), gap(w[1], w[2]));
                    (whole(g1) && whole(g2) && g1.signum() == g2.signum()).then_some(g2 - g1)
                })
                .collect();
            (e.len() >= MIN_TRIPLES).then(|| (mad_sigma(&mut e) / 6f64.sqrt(), e.len()))
        });
        AzimuthJitter { sigma_deg, triples }
    }
}

/// Per ring, a value `read` from the ring's azimuths along its turn (degrees; NaN for a return
/// nearer than `MIN_RANGE_M`, too near to be read) with how many gaps or triples it was read
/// from; a ring `read` cannot tell (None) takes the median of the others' values (0 read from),
/// and a scan stored firing by firing reads 0 on every ring: its objects take the real
/// firings' beams.
fn read_ring_azimuths(
    points: &[Point],
    sensor: &SensorEstimate,
    turns: &Turns,
    mut read: impl FnMut(usize, &[f64]) -> Option<(f64, usize)>,
) -> (Vec<f64>, Vec<usize>) {
    let n = sensor.rings.len();
    if sensor.source == RingSource::FiringOrder {
        return (vec![0.0; n], vec![0; n]);
    }
    let mut az: Vec<f64> = Vec::new();
    let read: Vec<Option<(f64, usize)>> = (turns.members.iter().enumerate())
        .map(|(k, m)| {
            az.clear();
            az.extend(
                m.iter()
                    .map(|&i| match range_m(&points[i as usize]) >= MIN_RANGE_M {
                        true => turns.azimuth_deg[i as usize],
                        false => f64::NAN,
                    }),
            );
            read(k, &az)
        })
        .collect();
    let mut known: Vec<f64> = read.iter().flatten().map(|r| r.0).collect();
    let fallback = median(&mut known).unwrap_or(0.0);
    (read.iter()).map(|r| r.unwrap_or((fallback, 0))).unzip()
}

/// How often each ring's next return comes half a native step after the last: a phase shift
/// of its firings, not an extra return (on the real KITTI scans 15 % of the gaps, alike on every
/// ring and at every azimuth, almost never two in a row, and no step and a half). Between two
/// consecutive returns of a ring along its turn, both 2.5 m out or more, a gap of 0.3-0.7 native
/// steps is a half step, one of 0.75-1.25 a whole step (wider gaps are holes and edges, left
/// out); the ring's share is half / (half + whole). A ring with fewer than `MIN_TRIPLES` such
/// gaps takes the median share of the rings that have them; a scan stored firing by firing has
/// share 0, its objects take the real firings' slots.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfSteps {
    pub share: Vec<f64>,
    /// Gaps each ring's share was read from (0: it took the median).
    pub gaps: Vec<usize>,
}

/// Of the gaps between consecutive azimuths (degrees, along a turn; NaN: not read), how many
/// are half a native `step` and how many a whole one.
pub fn half_and_whole_steps(azimuth_deg: &[f64], step: f64) -> (usize, usize) {
    let (mut half, mut whole) = (0, 0);
    for w in azimuth_deg.windows(2) {
        let d = (w[1] - w[0]).abs();
        let g = d.min(360.0 - d) / step;
        if (0.3..=0.7).contains(&g) {
            half += 1;
        } else if (0.75..=1.25).contains(&g) {
            whole += 1;
        }
    }
    (half, whole)
}

impl HalfSteps {
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Self {
        Self::estimate_on(points, sensor, &Turns::of(points, sensor))
    }

    /// [`HalfSteps::estimate`] on the rings' points along their turns.
    pub(super) fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
        let (share, gaps) = read_ring_azimuths(points, sensor, turns, |k, az| {
            let (half, whole) = half_and_whole_steps(az, sensor.rings[k].azimuth_step_deg);
            let gaps = half + whole;
            (gaps >= MIN_TRIPLES).then(|| (half as f64 / gaps as f64, gaps))
        });
        HalfSteps { share, gaps }
    }

    /// The chance that a firing after a whole step comes half a step after the last, so that a
    /// ring with no two half steps in a row shows this ring's share: s = p / (1 + p).
    pub fn after_whole_step(&self, ring: usize) -> f64 {
        let s = self.share.get(ring).copied().unwrap_or(0.0).clamp(0.0, 0.5);
        s / (1.0 - s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::imperfections;
    use crate::synth::{synthetic_scan, SensorProfile};

    /// A point turned about the sensor's z axis by `deg`.
    fn turn_about_z(p: &mut Point, deg: f64) {
        let (s, c) = crate::math::sin_cos(deg.to_radians());
        let (x, y) = (p[0] as f64, p[1] as f64);
        p[0] = (x * c - y * s) as f32;
        p[1] = (x * s + y * c) as f32;
    }

    /// A synthetic scan whose returns are each turned about the axis by N(0, 0.004°): the
    /// estimate reads 0.004° ring by ring (the synthetic sensor fires on its even steps).
    #[test]
    fn azimuth_jitter_is_read_back_from_a_scan_of_known_jitter() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        assert_eq!(imperfections(&profile).azimuth_jitter_deg, 0.0);
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let even = crate::rings::estimate(&points).unwrap();
        let before = AzimuthJitter::estimate(&points, &even);
        let truth = 0.004f64;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for p in &mut points {
            turn_about_z(p, crate::math::gaussian(&mut rng, truth));
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let j = AzimuthJitter::estimate(&points, &sensor);
        let read = j.triples.iter().filter(|&&t| t > 0).count();
        assert!(read >= 56, "only {read} rings read");
        for (k, s) in j.sigma_deg.iter().enumerate() {
            let floor = before.sigma_deg[k];
            assert!(
                floor < 0.25 * truth,
                "ring {k}: the even sensor reads {floor}"
            );
            assert!(
                (0.8 * truth..=1.25 * truth).contains(s),
                "ring {k}: σ {s}° from {} triples, truth {truth}°",
                j.triples[k]
            );
        }
    }

    /// A synthetic scan (its sensor fires on even steps) whose rings are made to fire half a
    /// step after the last now and then (each gap after a whole step with chance 0.2, never two
    /// in a row: a share of 0.2 / 1.2 = 0.167): the estimate reads the share ring by ring, and
    /// 0 on the even scan.
    #[test]
    fn half_steps_are_read_back_from_a_scan_of_known_half_steps() {
        use rand::{Rng, SeedableRng};
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let even = crate::rings::estimate(&points).unwrap();
        let before = HalfSteps::estimate(&points, &even);
        let (p, truth) = (0.2, 0.2 / 1.2);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let turns = Turns::of(&points, &even);
        for (k, m) in turns.members.iter().enumerate() {
            // Every return after a half step comes half a step sooner along the turn: the
            // ring's phase shifts, its later returns with it.
            let step = even.rings[k].azimuth_step_deg;
            let (mut shift, mut after_half) = (0.0, false);
            for w in m.windows(2) {
                let half = !after_half && rng.random::<f64>() < p;
                after_half = half;
                let (a, b) = (
                    turns.azimuth_deg[w[0] as usize],
                    turns.azimuth_deg[w[1] as usize],
                );
                let along = Turns::signed_gap(a, b).signum();
                if half {
                    shift -= 0.5 * step * along;
                }
                turn_about_z(&mut points[w[1] as usize], shift);
            }
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let h = HalfSteps::estimate(&points, &sensor);
        let read = h.gaps.iter().filter(|&&g| g > 0).count();
        assert!(read >= 56, "only {read} rings read");
        // Each ring within four standard errors of a share read from its gaps, their median
        // within 0.01.
        for (k, s) in h.share.iter().enumerate() {
            assert!(
                before.share[k] < 0.005,
                "ring {k}: the even sensor reads {}",
                before.share[k]
            );
            let se = (truth * (1.0 - truth) / h.gaps[k].max(MIN_TRIPLES) as f64).sqrt();
            assert!(
                (s - truth).abs() < 4.0 * se,
                "ring {k}: share {s} from {} gaps, truth {truth}",
                h.gaps[k]
            );
        }
        let mut shares = h.share.clone();
        let m = median(&mut shares).unwrap();
        assert!((m - truth).abs() < 0.01, "median share {m}, truth {truth}");
        assert!((h.after_whole_step(0) / (h.share[0] / (1.0 - h.share[0])) - 1.0).abs() < 1e-12);
    }
}
