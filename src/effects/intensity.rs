//! The intensity response (`IntensityResponse`): how often the sensor writes exactly 0 and how
//! far a value lies from its neighbours' level, by range and level, read on the scan's
//! surfaces or on its real objects (`ObjectResponse`, which an inserted object takes whole).

use super::{kept_evenly, range_m, sorted_evenly, Turns, MIN_RANGE_M, NEIGHBOUR_STEPS};
use crate::io::Point;
use crate::rings::{median, SensorEstimate};

/// Range bins of the intensity response: upper edges, m.
pub(super) const RESPONSE_RANGES_M: [f64; 4] = [10.0, 20.0, 35.0, f64::INFINITY];
/// Expected-intensity bins lie between these quantiles of the scan's expected values: its
/// octiles, the lowest split at 1/64, 1/32 and 1/16, where the zero share climbs fastest (on the
/// real KITTI scan 00/000000 a return whose neighbours read 0.02-0.04 is 0 for 39 % of them,
/// 0.08-0.10 for 25 %, 0.15-0.20 for 8 %, where the lowest octile, 0.02-0.20, pools 12.7 %): an
/// object's dim points, at grazing incidence, read 0 as often as the scan's dimmest returns do.
const LEVEL_QUANTILES: [f64; 10] = [
    1.0 / 64.0,
    1.0 / 32.0,
    1.0 / 16.0,
    0.125,
    0.25,
    0.375,
    0.5,
    0.625,
    0.75,
    0.875,
];
/// Expected-intensity bins.
const LEVELS: usize = LEVEL_QUANTILES.len() + 1;
/// A bin's zero share is read from at least this many returns (else its level's over all
/// ranges, or its range bin's).
const MIN_BIN_RETURNS: usize = 50;
/// At most this many ratios are kept per range bin (evenly over the scan).
const MAX_RATIOS: usize = 4096;
/// A return's neighbours: up to this many on each side along its ring, within
/// `NEIGHBOUR_STEPS` native steps of the next.
const NEIGHBOURS: usize = 2;
/// The scan's real objects give the response when they have at least this many returns
/// 2.5 m out or more (else the scan's surfaces do).
pub(super) const MIN_OBJECT_RETURNS: usize = 200;
/// An object's ratios are read when it has at least this many non-zero returns.
const MIN_OBJECT_VALUES: usize = 5;
/// A real object lends its response whole when it has at least this many returns 2.5 m out
/// or more (the audit's smallest object).
const MIN_OBJECT_POINTS: usize = 10;
/// An inserted object draws a real object of its range bin when the bin has this many.
const MIN_BIN_OBJECTS: usize = 3;
/// ... among the ones this many nearest to it in size.
const NEAREST_OBJECTS: usize = 5;

/// How the scan's sensor turns an expected intensity into what it writes, read from the scan:
/// how often it writes exactly 0, and how far a value lies from its neighbours'. A return's
/// expected intensity is the mean of its non-zero ring neighbours (up to 2 on each side, each
/// within 1.5 native steps of the next, at least 2 of them non-zero).
#[derive(Debug, Clone, PartialEq)]
pub struct IntensityResponse {
    /// The scan's typical intensity (`effects::intensity::typical_level`): what an object of
    /// mean reflectivity reads at on average, in place of the paper's arithmetic mean (§5b).
    pub level: f64,
    /// Inner edges between the expected-intensity bins (quantiles of the scan's).
    pub level_edges: Vec<f64>,
    /// Per range bin (`RESPONSE_RANGES_M`), per level bin: the share of returns that read 0.
    pub zero_share: Vec<[f64; LEVELS]>,
    /// Per range bin, per level bin: the returns each share was read from (a bin of fewer than
    /// `MIN_BIN_RETURNS` took its level's share over all ranges, or its range bin's).
    pub returns: Vec<[usize; LEVELS]>,
    /// Per range bin: sorted ratios of a non-zero return to its expected intensity.
    pub ratios: Vec<Vec<f64>>,
    /// Per range bin and level bin (`b * LEVELS + l`): the same, of the returns of that level
    /// (empty for a bin of fewer than `MIN_BIN_RETURNS`: its range bin's stand in); none when
    /// read on real objects (one level). A dim return strays from its neighbours' level far more, relatively,
    /// than a bright one: on the real KITTI scan 00/000000 the interquartile range of the ratios
    /// is 0.53 of their median in the dimmest eighth of levels and 0.13-0.24 in the others.
    pub level_ratios: Vec<Vec<f64>>,
    /// Read on real objects: each one's own response, which an inserted object takes whole
    /// (empty when read on the surfaces).
    pub objects: Vec<ObjectResponse>,
}

/// One real object's response: the share of its returns that read 0, and its non-zero
/// returns' ratios to their mean, sorted (empty with fewer than `MIN_OBJECT_VALUES`: its range
/// bin's pooled ratios stand in).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectResponse {
    /// `RESPONSE_RANGES_M` bin of its median return.
    pub range_bin: usize,
    pub returns: usize,
    pub zero_share: f64,
    pub ratios: Vec<f64>,
}

/// The response one inserted object reads with: the pooled one of its range bin, or one real
/// object's whole.
#[derive(Debug, Clone, Copy)]
pub enum ObjectDraw<'a> {
    Pooled(&'a IntensityResponse),
    Like { zero_share: f64, ratios: &'a [f64] },
}

impl ObjectDraw<'_> {
    /// What the sensor writes for a return of expected intensity `expected` at `range` m (two
    /// draws, both always taken).
    pub fn draw(&self, expected: f64, range: f64, rng: &mut impl rand::Rng) -> f64 {
        match *self {
            ObjectDraw::Pooled(r) => r.draw(expected, range, rng),
            ObjectDraw::Like { zero_share, ratios } => read_with(zero_share, ratios, expected, rng),
        }
    }
}

/// 0 with probability `zero_share`, else `expected` times one of `ratios` drawn uniformly (two
/// draws, both always taken; 0 without ratios).
fn read_with(zero_share: f64, ratios: &[f64], expected: f64, rng: &mut impl rand::Rng) -> f64 {
    let u: f64 = rng.random();
    let k = rng.random_range(0..ratios.len().max(1));
    if u < zero_share || ratios.is_empty() {
        0.0
    } else {
        expected * ratios[k]
    }
}

impl IntensityResponse {
    /// Estimate from the scan's points with its rings; None with too few returns to tell.
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Option<Self> {
        Self::estimate_on(points, sensor, &Turns::of(points, sensor))
    }

    /// [`IntensityResponse::estimate`] on the rings' points along their turns.
    pub(super) fn estimate_on(
        points: &[Point],
        sensor: &SensorEstimate,
        turns: &Turns,
    ) -> Option<Self> {
        // (expected, range, value) of every return with an expectation.
        let mut seen: Vec<(f64, f64, f64)> = Vec::new();
        for (k, m) in turns.members.iter().enumerate() {
            let step = sensor.rings[k].azimuth_step_deg;
            for t in 0..m.len() {
                let p = &points[m[t] as usize];
                let r = range_m(p);
                if r < MIN_RANGE_M {
                    continue;
                }
                let (mut sum, mut n) = (0.0, 0);
                for dir in [-1i64, 1] {
                    let mut last = t;
                    for d in 1..=NEIGHBOURS as i64 {
                        let u = t as i64 + dir * d;
                        if u < 0 || u as usize >= m.len() {
                            break;
                        }
                        let q = &points[m[u as usize] as usize];
                        if turns.gap_deg(m[u as usize], m[last]) > NEIGHBOUR_STEPS * step {
                            break;
                        }
                        last = u as usize;
                        if q[3] > 0.0 {
                            sum += q[3] as f64;
                            n += 1;
                        }
                    }
                }
                if n >= 2 {
                    seen.push((sum / n as f64, r, p[3] as f64));
                }
            }
        }
        if seen.len() < LEVELS * MIN_BIN_RETURNS {
            return None;
        }
        let mut levels: Vec<f64> = seen.iter().map(|s| s.0).collect();
        levels.sort_by(f64::total_cmp);
        let level_edges: Vec<f64> = (LEVEL_QUANTILES.iter())
            .map(|q| levels[(q * levels.len() as f64) as usize])
            .collect();
        let bins = RESPONSE_RANGES_M.len();
        let (mut zeros, mut counts) = (vec![[0usize; LEVELS]; bins], vec![[0usize; LEVELS]; bins]);
        let mut ratios: Vec<Vec<f64>> = vec![Vec::new(); bins];
        let mut by_level: Vec<Vec<f64>> = vec![Vec::new(); bins * LEVELS];
        for &(e, r, v) in &seen {
            let (b, l) = (range_bin(r), level_bin(&level_edges, e));
            counts[b][l] += 1;
            if v == 0.0 {
                zeros[b][l] += 1;
            } else {
                ratios[b].push(v / e);
                by_level[b * LEVELS + l].push(v / e);
            }
        }
        let all_ratios: Vec<f64> = ratios.iter().flatten().copied().collect();
        let ratios = kept_ratios(ratios, &all_ratios);
        // A (range, level) bin of too few ratios is left empty: its range bin's stand in.
        let level_ratios = (by_level.into_iter())
            .map(|v| {
                if v.len() < MIN_BIN_RETURNS {
                    Vec::new()
                } else {
                    sorted_evenly(v, MAX_RATIOS)
                }
            })
            .collect();
        // A (range, level) bin of too few returns takes its level's share over all ranges (the
        // zero share follows the level far more than the range), else its range bin's.
        let level_share = |l: usize| {
            let z: usize = zeros.iter().map(|row| row[l]).sum();
            let c: usize = counts.iter().map(|row| row[l]).sum();
            (c >= MIN_BIN_RETURNS).then(|| z as f64 / c as f64)
        };
        let zero_share = (0..bins)
            .map(|b| {
                let (z, c): (usize, usize) = (zeros[b].iter().sum(), counts[b].iter().sum());
                let overall = if c > 0 { z as f64 / c as f64 } else { 0.0 };
                let mut row = [overall; LEVELS];
                for (l, share) in row.iter_mut().enumerate() {
                    *share = if counts[b][l] >= MIN_BIN_RETURNS {
                        zeros[b][l] as f64 / counts[b][l] as f64
                    } else {
                        level_share(l).unwrap_or(overall)
                    };
                }
                row
            })
            .collect();
        Some(IntensityResponse {
            level: typical_level(points),
            level_edges,
            zero_share,
            returns: counts,
            ratios,
            level_ratios,
            objects: Vec::new(),
        })
    }

    /// The response read on the scan's real objects (`object_of`: each point's object, None
    /// for the rest), the way the sensor wrote them: per range bin, the share of their returns
    /// that read 0, and the ratios of a non-zero return to its object's mean non-zero value
    /// (objects of at least `MIN_OBJECT_VALUES` of them); a range bin of fewer than
    /// `MIN_BIN_RETURNS` returns or ratios takes all the objects'. One level: what a real
    /// object's value would have been without the sensor is not in the scan. None with fewer
    /// than `MIN_OBJECT_RETURNS` returns or `MIN_BIN_RETURNS` ratios.
    pub(super) fn estimate_on_objects(points: &[Point], object_of: &[Option<u32>]) -> Option<Self> {
        let seen = object_returns(points, object_of);
        // Each object's mean over its positive values, summed in point order.
        let means: std::collections::BTreeMap<u32, (f64, usize)> = (seen.iter())
            .map(|(&o, e)| {
                let positive = e.values.iter().filter(|&&v| v > 0.0);
                (o, (positive.clone().sum(), positive.count()))
            })
            .collect();
        let bins = RESPONSE_RANGES_M.len();
        let (mut zeros, mut counts) = (vec![0usize; bins], vec![0usize; bins]);
        let mut ratios: Vec<Vec<f64>> = vec![Vec::new(); bins];
        for (p, o) in points.iter().zip(object_of) {
            let Some(o) = *o else { continue };
            let r = range_m(p);
            if r < MIN_RANGE_M {
                continue;
            }
            let b = range_bin(r);
            counts[b] += 1;
            let (sum, n) = means.get(&o).copied().unwrap_or((0.0, 0));
            if p[3] == 0.0 {
                zeros[b] += 1;
            } else if n >= MIN_OBJECT_VALUES {
                ratios[b].push(p[3] as f64 * n as f64 / sum);
            }
        }
        let all_ratios: Vec<f64> = ratios.iter().flatten().copied().collect();
        let (z, c): (usize, usize) = (zeros.iter().sum(), counts.iter().sum());
        if c < MIN_OBJECT_RETURNS || all_ratios.len() < MIN_BIN_RETURNS {
            return None;
        }
        let overall = z as f64 / c as f64;
        let zero_share = (0..bins)
            .map(|b| {
                let share = if counts[b] >= MIN_BIN_RETURNS {
                    zeros[b] as f64 / counts[b] as f64
                } else {
                    overall
                };
                [share; LEVELS]
            })
            .collect();
        let returns = counts.iter().map(|&n| [n; LEVELS]).collect();
        Some(IntensityResponse {
            level: typical_level(points),
            level_edges: Vec::new(),
            zero_share,
            returns,
            ratios: kept_ratios(ratios, &all_ratios),
            level_ratios: Vec::new(),
            objects: object_responses(seen),
        })
    }

    /// The response one inserted object of `returns` returns at `range` m (its median
    /// return's) reads with. Read on real objects: one of them, drawn uniformly among the
    /// `NEAREST_OBJECTS` of its range bin nearest to it in log returns (the whole scan's when
    /// the bin has fewer than `MIN_BIN_OBJECTS`), one draw. Else the pooled response, no draw.
    /// Real objects differ from each other far more than returns do (a dark car reads 0 for
    /// 80 % of its returns, a light one for 15 %), and the small ones read 0 more often: one
    /// share pooled over their returns gave every object the same, and a rule on the distance
    /// of an object's zero share from the real objects' median found them (AUROC 0.61-0.64).
    pub fn for_object(
        &self,
        range: f64,
        returns: usize,
        rng: &mut impl rand::Rng,
    ) -> ObjectDraw<'_> {
        if self.objects.is_empty() {
            return ObjectDraw::Pooled(self);
        }
        let b = range_bin(range);
        let in_bin = self.objects.iter().filter(|o| o.range_bin == b).count();
        let of_bin = in_bin >= MIN_BIN_OBJECTS;
        // The real objects nearest in size (log returns), ties by label order.
        let size = |n: usize| (n.max(1) as f64).ln();
        let mut near: Vec<(f64, usize)> = (self.objects.iter().enumerate())
            .filter(|(_, o)| !of_bin || o.range_bin == b)
            .map(|(k, o)| ((size(o.returns) - size(returns)).abs(), k))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.truncate(NEAREST_OBJECTS);
        let o = &self.objects[near[rng.random_range(0..near.len())].1];
        ObjectDraw::Like {
            zero_share: o.zero_share,
            ratios: if o.ratios.is_empty() {
                &self.ratios[o.range_bin]
            } else {
                &o.ratios
            },
        }
    }

    /// What the sensor writes for a return of expected intensity `expected` at `range` m:
    /// 0 with the scan's zero share there, else `expected` times one of the scan's ratios at
    /// that range and level.
    pub fn draw(&self, expected: f64, range: f64, rng: &mut impl rand::Rng) -> f64 {
        let (b, l) = (range_bin(range), level_bin(&self.level_edges, expected));
        let ratios = match self.level_ratios.get(b * LEVELS + l) {
            Some(v) if !v.is_empty() => v,
            _ => &self.ratios[b],
        };
        read_with(self.zero_share[b][l], ratios, expected, rng)
    }
}

/// The scan's typical intensity: the geometric mean of its non-zero values (every point, in
/// point order; 0 when none is). Intensity is a product (reflectivity, incidence, range, the
/// sensor's gain), and a scan's values are skewed by a few bright returns (plates, signs,
/// paint): the real nuScenes sweep's mean is 19.85 where its median is 12 and its geometric
/// mean 12.37, so objects scaled to the mean read where the scan's values are sparse, and how
/// common a value is found them (AUROC 67.5 in `raycast-moving` with effects; 52.9 at the
/// geometric mean). On KITTI, whose values are not skewed, the two agree (00/000000: 0.2941
/// and 0.2937).
pub fn typical_level(points: &[Point]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for p in points {
        if p[3] > 0.0 {
            sum += crate::math::ln(p[3] as f64);
            n += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        crate::math::exp(sum / n as f64)
    }
}

/// One real object's returns 2.5 m out or more.
#[derive(Default)]
struct ObjectReturns {
    ranges: Vec<f64>,
    zeros: usize,
    /// Its non-zero values, in point order.
    values: Vec<f64>,
}

/// Each real object's returns 2.5 m out or more, by label.
fn object_returns(
    points: &[Point],
    object_of: &[Option<u32>],
) -> std::collections::BTreeMap<u32, ObjectReturns> {
    let mut seen: std::collections::BTreeMap<u32, ObjectReturns> = Default::default();
    for (p, o) in points.iter().zip(object_of) {
        let Some(o) = *o else { continue };
        let r = range_m(p);
        if r < MIN_RANGE_M {
            continue;
        }
        let e = seen.entry(o).or_default();
        e.ranges.push(r);
        if p[3] == 0.0 {
            e.zeros += 1;
        } else {
            e.values.push(p[3] as f64);
        }
    }
    seen
}

/// Each real object of at least `MIN_OBJECT_POINTS` returns, in label order.
fn object_responses(seen: std::collections::BTreeMap<u32, ObjectReturns>) -> Vec<ObjectResponse> {
    (seen.into_values())
        .filter(|e| e.ranges.len() >= MIN_OBJECT_POINTS)
        .map(|e| {
            let ObjectReturns {
                mut ranges,
                zeros,
                values,
            } = e;
            // Summed in point order, as the pooled response's means are.
            let (sum, n) = (values.iter().sum::<f64>(), values.len());
            let ratios = if n >= MIN_OBJECT_VALUES {
                let stride = values.len().div_ceil(MAX_RATIOS).max(1);
                let mut kept: Vec<f64> = (values.iter().step_by(stride))
                    .map(|v| v * n as f64 / sum)
                    .collect();
                kept.sort_by(f64::total_cmp);
                kept
            } else {
                Vec::new()
            };
            ObjectResponse {
                range_bin: range_bin(median(&mut ranges).expect("10 or more")),
                returns: ranges.len(),
                zero_share: zeros as f64 / ranges.len() as f64,
                ratios,
            }
        })
        .collect()
}

/// Each range bin's ratios, sorted, at most `MAX_RATIOS` of them taken evenly; a bin of fewer
/// than `MIN_BIN_RETURNS` takes `all`.
fn kept_ratios(ratios: Vec<Vec<f64>>, all: &[f64]) -> Vec<Vec<f64>> {
    kept_evenly(ratios, all, MIN_BIN_RETURNS, MAX_RATIOS)
}

pub(super) fn range_bin(r: f64) -> usize {
    RESPONSE_RANGES_M
        .iter()
        .position(|&e| r < e)
        .unwrap_or(RESPONSE_RANGES_M.len() - 1)
}

fn level_bin(edges: &[f64], e: f64) -> usize {
    edges.partition_point(|&x| x <= e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::{imperfections, ResponseSource, ScanEffects};
    use crate::synth::{synthetic_scan, SensorProfile};

    /// The typical level is the geometric mean of the non-zero values: zeros (no return
    /// level) are left out, and a bright tail moves it far less than it moves the mean.
    #[test]
    fn the_typical_level_is_the_geometric_mean_of_the_non_zero_values() {
        let at =
            |v: &[f32]| typical_level(&v.iter().map(|&i| [1.0, 0.0, 0.0, i]).collect::<Vec<_>>());
        assert!((at(&[0.0, 1.0, 4.0, 16.0, 0.0]) - 4.0).abs() < 1e-12);
        assert_eq!(at(&[0.0, 0.0]), 0.0);
        assert_eq!(at(&[]), 0.0);
        // Nine returns at 10 and one plate at 250: mean 34, level 13.8 (10 · 25^0.1).
        let mut skewed = vec![10.0f32; 9];
        skewed.push(250.0);
        assert!((at(&skewed) - 10.0 * 25f64.powf(0.1)).abs() < 1e-9);
        // The estimate carries the scan's level, every point counted.
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let r = IntensityResponse::estimate(&points, &sensor).unwrap();
        let logs: Vec<f64> = (points.iter().filter(|p| p[3] > 0.0))
            .map(|p| (p[3] as f64).ln())
            .collect();
        let oracle = (logs.iter().sum::<f64>() / logs.len() as f64).exp();
        assert!(
            (r.level - oracle).abs() < 1e-9 * oracle,
            "{} {oracle}",
            r.level
        );
    }

    /// The synthetic KITTI-like sensor reads 0 with probability 0.1 whatever the level, on a
    /// 0.01 grid: the estimate reads 0.1 in every bin it can tell, and ratios about 1.
    #[test]
    fn the_zero_share_is_read_back_from_the_synthetic_sensor() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let truth = imperfections(&profile).zero_share;
        assert_eq!(truth, 0.1);
        let (points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let r = IntensityResponse::estimate(&points, &sensor).unwrap();
        // Each share within 4 binomial deviations of the truth for the returns it was read
        // from (its own; with too few, its level's over all ranges, else its range bin's).
        let level: Vec<usize> = (0..LEVELS)
            .map(|l| r.returns.iter().map(|n| n[l]).sum())
            .collect();
        for (b, (row, n)) in r.zero_share.iter().zip(&r.returns).enumerate() {
            let total: usize = n.iter().sum();
            for (l, z) in row.iter().enumerate() {
                let from = if n[l] >= MIN_BIN_RETURNS {
                    n[l]
                } else if level[l] >= MIN_BIN_RETURNS {
                    level[l]
                } else {
                    total
                };
                let tolerance = 4.0 * (truth * (1.0 - truth) / from as f64).sqrt();
                assert!(
                    (z - truth).abs() <= tolerance,
                    "range bin {b}, level {l}: {z} from {from} returns"
                );
            }
        }
        for v in &r.ratios {
            let median = v[v.len() / 2];
            assert!((median - 1.0).abs() < 0.05, "median ratio {median}");
        }
        // Drawn back: a tenth zeros, the rest about the expectation.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<f64> = (0..4000).map(|_| r.draw(0.3, 15.0, &mut rng)).collect();
        let zeros = draws.iter().filter(|&&v| v == 0.0).count() as f64 / draws.len() as f64;
        assert!((zeros - truth).abs() < 0.03, "{zeros}");
    }

    /// A synthetic scan whose returns below the scan's median intensity stray from their
    /// value by U(-60 %, 60 %) and those above by U(-10 %, 10 %): what is drawn for a dim
    /// expectation strays as the dim returns do, for a bright one as the bright ones do.
    #[test]
    fn the_spread_of_a_value_about_its_level_is_read_level_by_level() {
        use rand::{Rng, SeedableRng};
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let mut values: Vec<f64> = points.iter().map(|p| p[3] as f64).collect();
        let median_value = median(&mut values).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        for p in &mut points {
            let a = if (p[3] as f64) < median_value {
                0.6
            } else {
                0.1
            };
            p[3] *= (1.0 + a * rng.random_range(-1.0..1.0)) as f32;
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let r = IntensityResponse::estimate(&points, &sensor).unwrap();
        let spread = |expected: f64, rng: &mut rand_chacha::ChaCha8Rng| {
            let mut v: Vec<f64> = (0..4000)
                .map(|_| r.draw(expected, 15.0, rng))
                .filter(|&v| v > 0.0)
                .map(|v| v / expected)
                .collect();
            v.sort_by(f64::total_cmp);
            let q = |f: f64| v[(f * v.len() as f64) as usize];
            (q(0.75) - q(0.25)) / q(0.5)
        };
        let (lo, hi) = (r.level_edges[0] * 0.9, r.level_edges[LEVELS - 2] * 1.1);
        let (dim, bright) = (spread(lo, &mut rng), spread(hi, &mut rng));
        eprintln!("ratio IQR over median: dim {dim:.3}, bright {bright:.3}");
        // U(-a, a) has an interquartile range of a; the neighbours' mean strays a little too.
        assert!((0.5..0.9).contains(&dim), "dim {dim}");
        assert!((0.08..0.2).contains(&bright), "bright {bright}");
    }

    /// A synthetic scan with one dark surface, a 10° sector of it at a tenth of its intensity
    /// (under 3 % of its returns), where 0.6 of the returns read 0 besides the sensor's tenth
    /// everywhere: what is drawn for an expectation as dim as the sector's is 0 as often (the
    /// octiles alone pool the sector with three times as many brighter returns: about 0.22).
    #[test]
    fn a_dim_expectation_reads_0_as_often_as_the_scans_dimmest_returns_do() {
        use rand::{Rng, SeedableRng};
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut dark = Vec::new();
        for p in &mut points {
            let az = crate::math::atan2(p[1] as f64, p[0] as f64).to_degrees();
            if (30.0..35.0).contains(&az) {
                p[3] = ((p[3] * 10.0).round() / 100.0).max(0.01) * (p[3] > 0.0) as u8 as f32;
                if rng.random::<f64>() < 0.6 {
                    p[3] = 0.0;
                }
                dark.push(p[3] as f64);
            }
        }
        assert!((dark.len() as f64) < 0.03 * points.len() as f64);
        let mut lit: Vec<f64> = dark.into_iter().filter(|&v| v > 0.0).collect();
        let level = median(&mut lit).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let r = IntensityResponse::estimate(&points, &sensor).unwrap();
        let zeros_at = |expected: f64, range: f64, rng: &mut rand_chacha::ChaCha8Rng| {
            let n = (0..4000)
                .filter(|_| r.draw(expected, range, rng) == 0.0)
                .count();
            n as f64 / 4000.0
        };
        // Near the car and beyond 20 m, where the sector's returns are; 10-20 m out, where it
        // has two, the level's share over all ranges.
        for range in [5.0, 25.0, 15.0] {
            let (low, bright) = (
                zeros_at(level, range, &mut rng),
                zeros_at(10.0 * level, range, &mut rng),
            );
            eprintln!(
                "zeros drawn {range} m out at {level}: {low:.3}, at ten times that: {bright:.3}"
            );
            let floor = if range == 15.0 { 0.25 } else { 0.45 };
            assert!(low > floor, "{range} m: dark {low}");
            assert!((0.05..0.16).contains(&bright), "{range} m: bright {bright}");
        }
    }

    /// Each real object's own response is kept (its zero share, its ratios to its mean), and
    /// an inserted object takes one of the five of its range bin nearest to it in size.
    #[test]
    fn an_inserted_object_reads_as_a_real_object_of_its_range_and_size() {
        // Seven objects 15 m out of 10, 20, ... 640 returns, object k reading 0 for k tenths
        // of them, the rest 0.2 or 0.6 in turn; one of 12 returns 40 m out.
        let (mut points, mut object_of) = (Vec::new(), Vec::new());
        for k in 0..7u32 {
            let n = 10usize << k;
            for t in 0..n {
                let value = if t * 10 < k as usize * n {
                    0.0
                } else {
                    [0.2, 0.6][t % 2]
                };
                points.push([15.0, t as f32 * 0.01, 0.0, value]);
                object_of.push(Some(k));
            }
        }
        for t in 0..12 {
            points.push([40.0, t as f32 * 0.01, 0.0, 0.5]);
            object_of.push(Some(99));
        }
        let r = IntensityResponse::estimate_on_objects(&points, &object_of).unwrap();
        assert_eq!(r.objects.len(), 8);
        for (k, o) in r.objects.iter().take(7).enumerate() {
            assert_eq!(o.returns, 10 << k);
            assert_eq!(o.range_bin, 1);
            assert!((o.zero_share - k as f64 / 10.0).abs() < 1e-12, "{o:?}");
            // The non-zero values 0.2 and 0.6 about their mean 0.4 (an odd count tips it).
            let (lo, hi) = (o.ratios[0], o.ratios[o.ratios.len() - 1]);
            assert!(
                (lo - 0.5).abs() < 0.05 && (hi - 1.5).abs() < 0.15,
                "{lo} {hi}"
            );
        }
        assert_eq!((r.objects[7].range_bin, r.objects[7].zero_share), (3, 0.0));
        // An object of 100 returns 15 m out: sizes 40, 80, 160, 20 and 320 are nearest.
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut drawn = std::collections::BTreeSet::new();
        for _ in 0..200 {
            match r.for_object(15.0, 100, &mut rng) {
                ObjectDraw::Like { zero_share, .. } => {
                    drawn.insert((zero_share * 10.0).round() as u32)
                }
                ObjectDraw::Pooled(_) => panic!("read on objects"),
            };
        }
        assert_eq!(drawn.into_iter().collect::<Vec<_>>(), vec![1, 2, 3, 4, 5]);
        // 40 m out the bin has one object: the nearest five of the whole scan stand in.
        let like = |d: ObjectDraw| match d {
            ObjectDraw::Like { zero_share, .. } => zero_share,
            ObjectDraw::Pooled(_) => f64::NAN,
        };
        assert!((0..50).all(|_| like(r.for_object(40.0, 12, &mut rng)) <= 0.4));
        // Read on surfaces, the pooled response, and no draw taken.
        let pooled = IntensityResponse {
            objects: Vec::new(),
            ..r.clone()
        };
        let before = rng.clone();
        assert!(matches!(
            pooled.for_object(15.0, 100, &mut rng),
            ObjectDraw::Pooled(_)
        ));
        assert_eq!(rng, before);
    }

    /// On the synthetic KITTI-like sensor's cars (its real objects), which read 0 with
    /// probability 0.1 like every surface: the response read on them gives 0.1 in every range
    /// bin it can tell, whatever the rest of the scan reads (here every other return is made
    /// to read 0).
    #[test]
    fn the_response_is_read_on_the_real_objects_when_the_scan_has_them() {
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let truth = imperfections(&profile).zero_share;
        let (mut points, labels) = synthetic_scan(&profile, 0, 1).unwrap();
        let car = |l: u16| l == 10;
        for (p, l) in points.iter_mut().zip(&labels) {
            if !car(l.semantic()) {
                p[3] = 0.0;
            }
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let ground = |l: u16| l == 40;
        let e = ScanEffects::estimate(&points, &labels, &sensor, ground, car).unwrap();
        assert_eq!(e.response_source, ResponseSource::RealObjects);
        let r = &e.intensity;
        let total: usize = r.returns.iter().map(|n| n[0]).sum();
        assert!(total >= MIN_OBJECT_RETURNS, "{total} car returns");
        for (b, (row, n)) in r.zero_share.iter().zip(&r.returns).enumerate() {
            let from = if n[0] >= MIN_BIN_RETURNS { n[0] } else { total };
            let tolerance = 4.0 * (truth * (1.0 - truth) / from as f64).sqrt();
            assert!(row.iter().all(|&z| z == row[0]), "one level: {row:?}");
            assert!(
                (row[0] - truth).abs() <= tolerance,
                "range bin {b}: {} from {from} returns",
                row[0]
            );
        }
        // Ratios to each car's mean: about 1 on average, none from the zeroed surfaces.
        for v in &r.ratios {
            assert!(!v.is_empty() && v.iter().all(|&x| x > 0.0));
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            assert!(
                (0.8..=1.25).contains(&mean),
                "mean ratio {mean} of {}",
                v.len()
            );
        }
        // Their holes: the synthetic sensor loses 4 % of its firings, each on its own.
        let runs = &e.ray_drop.runs.as_ref().expect("read on the cars").all;
        assert!(
            (0.02..=0.07).contains(&runs.rate()),
            "car drop {}",
            runs.rate()
        );
        let sizes = runs.hole_sizes();
        assert_eq!(sizes[sizes.len() / 2], 1, "{sizes:?}");
        // Without real objects the scan's (zeroed) surfaces give it.
        let objects = e.intensity;
        let e = ScanEffects::estimate(&points, &labels, &sensor, ground, |_| false).unwrap();
        assert_eq!(e.response_source, ResponseSource::Surfaces);
        assert_eq!(e.intensity.level_edges.len(), LEVELS - 1);
        // ... pooled, so an inserted object takes no draw of its own (`scan` keeps its bytes).
        assert!(e.intensity.objects.is_empty() && !objects.objects.is_empty());
        assert!(e.intensity.zero_share != objects.zero_share);
        assert!(e.ray_drop.runs.is_none());
    }
}
