//! Ray drop: how often a ring's laser fires at a surface and gets nothing back (`RayDrop`),
//! and with `scan-objects` the runs of holes in the scan's real objects, ring by ring
//! (`HoleRuns`).

use super::intensity::{range_bin, MIN_OBJECT_RETURNS, RESPONSE_RANGES_M};
use super::{range_m, Turns, MIN_RANGE_M, NEIGHBOUR_STEPS};
use crate::io::Point;
use crate::rings::{RingSource, SensorEstimate};

/// A hole in a ring is a drop on a surface when the returns on either side are this close in
/// range (m); a wider step is an edge, where the beam may have gone past everything.
const SURFACE_STEP_M: f64 = 0.3;
/// Drops are counted among returns up to this range (beyond, the sky and the range limit).
const DROP_RANGE_M: f64 = 50.0;

/// How often each ring's laser fires at a surface and gets nothing back, read from the scan's
/// own holes: between two consecutive returns of a ring on one surface (their ranges within
/// 0.3 m, both 2.5-50 m out), a gap of k native steps (rounded, k ≥ 2) lost k − 1 firings;
/// the ring's drop rate is lost / (returns + lost). A scan stored firing by firing keeps its
/// no-returns as points, and its objects keep every return (rate 0).
#[derive(Debug, Clone, PartialEq)]
pub struct RayDrop {
    pub rate: Vec<f64>,
    /// `scan-objects`: the holes of the scan's real objects, ring by ring (a window, a dark
    /// panel); None: each firing is lost on its own at its ring's rate.
    pub runs: Option<HoleRuns>,
}

/// How a scan's real objects lose firings, ring by ring: each run of consecutive returns of
/// one object along a ring (2.5-50 m out), as the firings it spans and its holes (a gap of k
/// native steps, rounded, k ≥ 2, lost k − 1 firings). A window or a dark panel is a share of
/// an object's side, so an inserted object's ring takes one real run's holes, at the same
/// places along it relative to its length (`RealRun::lost_of`). Read per range bin
/// (`RESPONSE_RANGES_M`, by the run's middle return); a bin of fewer than `MIN_BIN_RUNS` runs
/// takes every bin's.
#[derive(Debug, Clone, PartialEq)]
pub struct HoleRuns {
    /// None: too few runs in the bin, which takes `all`.
    pub bins: Vec<Option<RealRuns>>,
    /// Every range bin's runs together.
    pub all: RealRuns,
}

/// A range bin's runs, drawn in proportion to the firings they span (as a firing of the real
/// objects would be).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RealRuns {
    pub runs: Vec<RealRun>,
    /// Firings of the runs up to and including each.
    cumulative: Vec<u64>,
}

/// One real object's run of returns on a ring.
#[derive(Debug, Clone, PartialEq)]
pub struct RealRun {
    /// Firings from its first return (firing 0) to its last, both included.
    pub firings: u32,
    /// Its holes: (first lost firing, lost firings).
    pub holes: Vec<(u32, u32)>,
}

/// Fewer runs than this in a range bin and it takes every bin's.
const MIN_BIN_RUNS: usize = 20;

impl RealRun {
    /// Which of `m` points along an inserted object's ring fall in this run's holes, the run
    /// stretched over them: firing f of the run lies at (f / (firings − 1)), point k at
    /// k / (m − 1), and a hole takes the points within half a firing of its own. The first
    /// and last points stay (a hole lies between two returns), and the share lost is the
    /// run's, whatever m.
    pub fn lost_of(&self, m: usize) -> Vec<bool> {
        let mut lost = vec![false; m];
        if m < 3 || self.firings < 3 {
            return lost;
        }
        let (n, m1) = ((self.firings - 1) as f64, (m - 1) as f64);
        for &(first, len) in &self.holes {
            let lo = ((first as f64 - 0.5) / n * m1).ceil().max(1.0) as usize;
            let hi = (((first + len) as f64 - 0.5) / n * m1).ceil() as usize;
            for l in lost.iter_mut().take(hi.min(m - 1)).skip(lo) {
                *l = true;
            }
        }
        lost
    }
}

impl RealRuns {
    pub fn new(runs: Vec<RealRun>) -> Self {
        let cumulative = (runs.iter())
            .scan(0u64, |sum, r| {
                *sum += r.firings as u64;
                Some(*sum)
            })
            .collect();
        RealRuns { runs, cumulative }
    }

    /// One run, in proportion to its firings (one draw).
    pub fn draw(&self, rng: &mut impl rand::Rng) -> Option<&RealRun> {
        let total = *self.cumulative.last()?;
        let u = rng.random::<f64>() * total as f64;
        let k = self.cumulative.partition_point(|&c| c as f64 <= u);
        self.runs.get(k.min(self.runs.len() - 1))
    }

    /// The share of firings lost: lost over the firings the runs span.
    pub fn rate(&self) -> f64 {
        let lost: u64 = (self.runs.iter())
            .flat_map(|r| &r.holes)
            .map(|&(_, l)| l as u64)
            .sum();
        lost as f64 / self.cumulative.last().copied().unwrap_or(0).max(1) as f64
    }

    /// The holes' sizes, sorted.
    pub fn hole_sizes(&self) -> Vec<u32> {
        let mut v: Vec<u32> = (self.runs.iter())
            .flat_map(|r| r.holes.iter().map(|&(_, l)| l))
            .collect();
        v.sort_unstable();
        v
    }
}

impl HoleRuns {
    /// The runs of the objects of `object_of` along the rings; None with fewer than
    /// `MIN_OBJECT_RETURNS` returns in runs, or a scan stored firing by firing (its no-returns
    /// are points of their own).
    pub(super) fn estimate_on(
        points: &[Point],
        sensor: &SensorEstimate,
        turns: &Turns,
        object_of: &[Option<u32>],
    ) -> Option<Self> {
        if sensor.source == RingSource::FiringOrder {
            return None;
        }
        let within = |i: u32| (MIN_RANGE_M..=DROP_RANGE_M).contains(&range_m(&points[i as usize]));
        let mut bins: Vec<Vec<RealRun>> = vec![Vec::new(); RESPONSE_RANGES_M.len()];
        let mut returns = 0;
        for (k, m) in turns.members.iter().enumerate() {
            let step = sensor.rings[k].azimuth_step_deg;
            // Runs: maximal stretches of the ring's returns of one object, all within range.
            let mut from = 0;
            while from < m.len() {
                let object = object_of[m[from] as usize];
                let mut to = from + 1;
                if object.is_some() && within(m[from]) {
                    while to < m.len() && object_of[m[to] as usize] == object && within(m[to]) {
                        to += 1;
                    }
                }
                let run = &m[from..to];
                if object.is_some() && run.len() >= 2 {
                    let (mut firing, mut holes) = (0u32, Vec::new());
                    for w in run.windows(2) {
                        let steps = turns.gap_deg(w[0], w[1]) / step;
                        let gap = if steps > NEIGHBOUR_STEPS {
                            (steps.round() as u32).max(2)
                        } else {
                            1
                        };
                        if gap > 1 {
                            holes.push((firing + 1, gap - 1));
                        }
                        firing += gap;
                    }
                    returns += run.len();
                    let middle = &points[run[run.len() / 2] as usize];
                    bins[range_bin(range_m(middle))].push(RealRun {
                        firings: firing + 1,
                        holes,
                    });
                }
                from = to;
            }
        }
        if returns < MIN_OBJECT_RETURNS {
            return None;
        }
        let all = RealRuns::new(bins.concat());
        let bins = (bins.into_iter())
            .map(|runs| (runs.len() >= MIN_BIN_RUNS).then(|| RealRuns::new(runs)))
            .collect();
        Some(HoleRuns { bins, all })
    }

    /// The runs of the range bin of a return `range_m` out.
    pub fn at(&self, range_m: f64) -> &RealRuns {
        self.bins[range_bin(range_m)].as_ref().unwrap_or(&self.all)
    }
}

impl RayDrop {
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Self {
        Self::estimate_on(points, sensor, &Turns::of(points, sensor))
    }

    /// [`RayDrop::estimate`] on the rings' points along their turns.
    pub(super) fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
        if sensor.source == RingSource::FiringOrder {
            return RayDrop {
                rate: vec![0.0; sensor.rings.len()],
                runs: None,
            };
        }
        let rate = (turns.members.iter().enumerate())
            .map(|(k, m)| {
                let step = sensor.rings[k].azimuth_step_deg;
                let (mut returns, mut lost) = (0usize, 0usize);
                for w in m.windows(2) {
                    let (a, b) = (&points[w[0] as usize], &points[w[1] as usize]);
                    let (ra, rb) = (range_m(a), range_m(b));
                    if !(MIN_RANGE_M..=DROP_RANGE_M).contains(&ra)
                        || !(MIN_RANGE_M..=DROP_RANGE_M).contains(&rb)
                        || (ra - rb).abs() > SURFACE_STEP_M
                    {
                        continue;
                    }
                    returns += 1;
                    let gap = turns.gap_deg(w[0], w[1]) / step;
                    if gap > NEIGHBOUR_STEPS {
                        lost += (gap.round() as usize).saturating_sub(1);
                    }
                }
                if returns + lost == 0 {
                    0.0
                } else {
                    lost as f64 / (returns + lost) as f64
                }
            })
            .collect();
        RayDrop { rate, runs: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rings::median;
    use crate::synth::{synthetic_scan, SensorProfile};

    /// The synthetic KITTI-like sensor drops 4 % of its firings: the estimate reads that ring
    /// by ring from the holes in its surfaces.
    #[test]
    fn ray_drop_is_read_back_from_a_synthetic_scan_of_known_dropout() {
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        assert_eq!(profile.dropout, 0.04);
        let (points, _) = synthetic_scan(&profile, 0, 2).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let drop = RayDrop::estimate(&points, &sensor);
        let mut rates = drop.rate.clone();
        let med = median(&mut rates).unwrap();
        assert!((0.03..=0.05).contains(&med), "median drop rate {med}");
        let within = drop
            .rate
            .iter()
            .filter(|r| (0.02..=0.06).contains(*r))
            .count();
        assert!(
            within >= 56,
            "{within} of 64 rings near 4 %: {:?}",
            drop.rate
        );
    }
}
