//! Sensor effects estimated from a scan itself (`generate --sensor-effects scan`, PROTOCOL.md
//! §5b): inserted objects as imperfect as the real surfaces around them. The paper's mode
//! (`none`, the default) leaves objects perfect; its outputs are unchanged by this module.
//!
//! Six effects. **Range noise per ring.** On the scan's own locally planar surfaces
//! (the ground classes the split allows objects on), three consecutive returns of a ring,
//! each within 1.5 native steps of the next, give the second difference of their ranges,
//! e = r_b − (r_a + r_c) / 2. On a plane seen along a ring the ranges' own curvature is far
//! below a millimetre at these steps, so e is the noise: with independent range noise of
//! deviation σ per return, var e = 1.5 σ², and σ = 1.4826 MAD(e) / √1.5 (the median absolute
//! deviation, robust to edges and the odd non-planar triple). A ring with fewer than
//! `MIN_TRIPLES` triples takes the median σ of the rings that have them. Each object point then
//! moves along its beam by N(0, σ of its ring), drawn from the scan's stream.
//!
//! **The intensity response** (`IntensityResponse`): how often the scan reads exactly 0, by
//! range and by the level its neighbours read, and how far a non-zero value lies from that
//! level (by range and level too); an object point's Lambertian value is then its expectation,
//! in place of the paper's Gaussian noise.
//!
//! **Ray drop** (`RayDrop`): how often a ring's laser fires at a surface and gets nothing back,
//! from the holes in the scan's own surfaces; object points are lost at that rate. With
//! `scan-objects` the intensity response and the holes (`HoleRuns`, ring by ring) are read on
//! the scan's real objects instead, and each inserted object reads as one real object of its
//! range and size does (`ObjectResponse`: its zeros and spread, whole).
//!
//! **Firing-azimuth jitter** (`AzimuthJitter`): how far a ring's returns stray in azimuth from
//! an even step, from the second differences of its azimuths; object points whose azimuths are
//! a model's (the range image's even columns) are turned about the sensor's axis by as much.
//!
//! **Half steps** (`HalfSteps`): how often a ring's next return comes half a native step after
//! the last (a phase shift of its firings: 15 % of the gaps on the real KITTI scans); the range
//! image's object rows are fired along the ring as often (`generate::row_firings`).
//!
//! **Ring elevation** (`RingElevation`): the range image's even rows are not the rings, and the
//! raycast modes' rays go through the returns behind the objects; in every mode an object point
//! is put on the beam of the ring it is written in, off it as the ring's own returns at its
//! range stray. With `scan-objects`, off it as the scan's real objects' returns are at that ring
//! and range (the beams' fit is the ground's).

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
    /// Estimated per scan from the scan itself, the intensity response on its surfaces.
    Scan,
    /// As `Scan`, with the intensity response and ray drop read on the scan's real objects
    /// where it has enough of them (their zeros, spread and holes).
    ScanObjects,
}

impl SensorEffects {
    pub fn is_none(&self) -> bool {
        *self == SensorEffects::None
    }

    pub fn as_str(self) -> &'static str {
        match self {
            SensorEffects::None => "none",
            SensorEffects::Scan => "scan",
            SensorEffects::ScanObjects => "scan-objects",
        }
    }
}

impl std::str::FromStr for SensorEffects {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(SensorEffects::None),
            "scan" => Ok(SensorEffects::Scan),
            "scan-objects" => Ok(SensorEffects::ScanObjects),
            _ => Err(format!("{s:?}: expected none, scan or scan-objects")),
        }
    }
}

/// Every effect of one scan, as `--sensor-effects scan` gives it to the objects.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanEffects {
    pub range_noise: RangeNoise,
    pub intensity: IntensityResponse,
    pub ray_drop: RayDrop,
    pub azimuth_jitter: AzimuthJitter,
    pub half_steps: HalfSteps,
    /// The rings' beams, for the object points of every mode, off them as the scan's returns
    /// (`scan-objects`: its real objects') are (set by the layer; None for the range image of
    /// a scan stored firing by firing, whose objects take its firings' own beams).
    pub on_rings: Option<RingElevation>,
    /// What the intensity response was read on.
    pub response_source: ResponseSource,
}

/// Each point's real object: its whole label (class and instance) when `real_object` takes its
/// class.
pub fn real_object_of(labels: &[Label], real_object: impl Fn(u16) -> bool) -> Vec<Option<u32>> {
    (labels.iter())
        .map(|l| real_object(l.semantic()).then_some(l.0))
        .collect()
}

/// What a scan's intensity response was read on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResponseSource {
    /// The scan's real objects (the dataset's panoptic "things"): objects respond as the
    /// scan's objects do.
    RealObjects,
    /// The scan's surfaces, for a scan with too few real-object returns (or a dataset whose
    /// label table names no real objects).
    Surfaces,
}

impl ScanEffects {
    /// Estimate every effect from the scan (`ground`: the labels range noise is read on;
    /// `real_object`: the labels of the real objects the response is read on, when they have
    /// enough returns); what cannot be estimated is named.
    pub fn estimate(
        points: &[Point],
        labels: &[Label],
        sensor: &SensorEstimate,
        ground: impl Fn(u16) -> bool,
        real_object: impl Fn(u16) -> bool,
    ) -> Result<Self, String> {
        // Every effect reads the rings along their turns: gathered once, with each point's
        // azimuth.
        let turns = Turns::of(points, sensor);
        let range_noise = RangeNoise::estimate_on(points, labels, sensor, &turns, ground)
            .ok_or("too little allowed ground on any ring to read the sensor's range noise from")?;
        let object_of = real_object_of(labels, real_object);
        let (intensity, response_source) =
            match IntensityResponse::estimate_on_objects(points, &object_of) {
                Some(intensity) => (intensity, ResponseSource::RealObjects),
                None => (
                    IntensityResponse::estimate_on(points, sensor, &turns).ok_or(
                        "too few returns with ring neighbours to read the intensity response from",
                    )?,
                    ResponseSource::Surfaces,
                ),
            };
        // `scan-objects`: the real objects' holes, ring by ring (a window, a dark panel: the
        // same share lost firing by firing would riddle the objects with single holes); else
        // the surfaces'.
        let mut ray_drop = RayDrop::estimate_on(points, sensor, &turns);
        if response_source == ResponseSource::RealObjects {
            ray_drop.runs = HoleRuns::estimate_on(points, sensor, &turns, &object_of);
        }
        let azimuth_jitter = AzimuthJitter::estimate_on(points, sensor, &turns);
        let half_steps = HalfSteps::estimate_on(points, sensor, &turns);
        Ok(ScanEffects {
            range_noise,
            intensity,
            ray_drop,
            azimuth_jitter,
            half_steps,
            on_rings: None,
            response_source,
        })
    }
}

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
    fn estimate_on(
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
    fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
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
    fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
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
    fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Self {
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
    fn estimate_on(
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

/// Range bins of the intensity response: upper edges, m.
const RESPONSE_RANGES_M: [f64; 4] = [10.0, 20.0, 35.0, f64::INFINITY];
/// Expected-intensity bins: this many, between quantiles of the scan's expected values.
const LEVELS: usize = 8;
/// A bin's zero share is read from at least this many returns (else its range bin's).
const MIN_BIN_RETURNS: usize = 50;
/// At most this many ratios are kept per range bin (evenly over the scan).
const MAX_RATIOS: usize = 4096;
/// A return's neighbours: up to this many on each side along its ring, within
/// `NEIGHBOUR_STEPS` native steps of the next.
const NEIGHBOURS: usize = 2;
/// The scan's real objects give the response when they have at least this many returns
/// 2.5 m out or more (else the scan's surfaces do).
const MIN_OBJECT_RETURNS: usize = 200;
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
    /// Inner edges between the expected-intensity bins (quantiles of the scan's).
    pub level_edges: Vec<f64>,
    /// Per range bin (`RESPONSE_RANGES_M`), per level bin: the share of returns that read 0.
    pub zero_share: Vec<[f64; LEVELS]>,
    /// Per range bin, per level bin: the returns each share was read from (a bin of fewer than
    /// `MIN_BIN_RETURNS` took its range bin's share, from the range bin's total).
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
    fn estimate_on(points: &[Point], sensor: &SensorEstimate, turns: &Turns) -> Option<Self> {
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
        let level_edges: Vec<f64> = (1..LEVELS)
            .map(|q| levels[q * levels.len() / LEVELS])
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
        let zero_share = (0..bins)
            .map(|b| {
                let (z, c): (usize, usize) = (zeros[b].iter().sum(), counts[b].iter().sum());
                let overall = if c > 0 { z as f64 / c as f64 } else { 0.0 };
                let mut row = [overall; LEVELS];
                for l in 0..LEVELS {
                    if counts[b][l] >= MIN_BIN_RETURNS {
                        row[l] = zeros[b][l] as f64 / counts[b][l] as f64;
                    }
                }
                row
            })
            .collect();
        Some(IntensityResponse {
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
    fn estimate_on_objects(points: &[Point], object_of: &[Option<u32>]) -> Option<Self> {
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

/// Each bin's values, sorted, at most `max` of them taken evenly; a bin of fewer than `min`
/// takes `all`.
fn kept_evenly(bins: Vec<Vec<f64>>, all: &[f64], min: usize, max: usize) -> Vec<Vec<f64>> {
    (bins.into_iter())
        .map(|v| sorted_evenly(if v.len() < min { all.to_vec() } else { v }, max))
        .collect()
}

/// At most `max` of `v`, taken evenly, sorted.
fn sorted_evenly(v: Vec<f64>, max: usize) -> Vec<f64> {
    let stride = v.len().div_ceil(max).max(1);
    let mut kept: Vec<f64> = v.into_iter().step_by(stride).collect();
    kept.sort_by(f64::total_cmp);
    kept
}

fn range_bin(r: f64) -> usize {
    RESPONSE_RANGES_M
        .iter()
        .position(|&e| r < e)
        .unwrap_or(RESPONSE_RANGES_M.len() - 1)
}

fn level_bin(edges: &[f64], e: f64) -> usize {
    edges.partition_point(|&x| x <= e)
}

fn range_m(p: &Point) -> f64 {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    (x * x + y * y + z * z).sqrt()
}

/// Each ring's points along its turn (the stored order, or azimuth order for rings found by
/// clustering elevations), with every point's azimuth, computed once for all the estimators.
struct Turns {
    members: Vec<Vec<u32>>,
    azimuth_deg: Vec<f64>,
}

impl Turns {
    fn of(points: &[Point], sensor: &SensorEstimate) -> Self {
        let azimuth_deg: Vec<f64> = (points.iter())
            .map(|p| crate::math::atan2(p[1] as f64, p[0] as f64).to_degrees())
            .collect();
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); sensor.rings.len()];
        for (i, &r) in sensor.ring_of.iter().enumerate() {
            members[r as usize].push(i as u32);
        }
        if sensor.source == RingSource::ElevationClusters {
            let az = |i: &u32| azimuth_deg[*i as usize];
            for m in &mut members {
                m.sort_by(|a, b| az(a).total_cmp(&az(b)));
            }
        }
        Turns {
            members,
            azimuth_deg,
        }
    }

    /// The signed azimuth from a to b (degrees) along the turn, in (-180, 180].
    fn signed_gap(a: f64, b: f64) -> f64 {
        let d = b - a;
        d - 360.0 * (d / 360.0).round()
    }

    /// The azimuth between points a and b, degrees in [0, 180].
    fn gap_deg(&self, a: u32, b: u32) -> f64 {
        let d = (self.azimuth_deg[a as usize] - self.azimuth_deg[b as usize]).abs();
        d.min(360.0 - d)
    }
}

/// Returns per ring the spread of a ring's elevations is read from (about).
const SPREAD_SAMPLES: usize = 256;

/// How a scan's returns lie on its rings: each ring's beam model, seen from where the sensor
/// was when the sweep's motion explains the rings (el = θ + h / R, `rings::SweepMotion`), from
/// the origin otherwise (`Ring::elevation_at`), and how far the ring's returns stray from it in
/// elevation, ring by ring and range bin by range bin (their signed residuals, 2.5 m out or
/// more, about `SPREAD_SAMPLES` returns a ring evenly over the scan; σ = 1.4826 MAD of a
/// ring's). The paper's range image re-projects an object point at its row's centre, between
/// the rings; with effects it is put on the beam of the ring it is written in, as the sensor
/// would have seen it (`put_on_ring`).
#[derive(Debug, Clone, PartialEq)]
pub struct RingElevation {
    model: RingModel,
    /// Per ring: σ of its returns' elevations about the model, rad.
    pub sigma_rad: Vec<f64>,
    /// Per ring, per range bin (`OFFSET_RANGES_M`): the signed residuals of the ring's sampled
    /// returns at that range, rad, sorted: how far off its beam the ring's returns lie there.
    pub residual_rad: Vec<Vec<Vec<f64>>>,
    /// Per range bin: every ring's sampled residuals there, sorted (at most
    /// `MAX_SPREAD_SAMPLES`, taken evenly), for a (ring, bin) of fewer than
    /// `MIN_CELL_RESIDUALS`; a bin of fewer than `MIN_OFFSET_RETURNS` takes all the bins'.
    pub pooled_residual_rad: Vec<Vec<f64>>,
    /// `scan-objects`: per ring, per range bin (`OFFSET_RANGES_M`), how far the real objects'
    /// returns lie off the model, rad (`on_real_objects`); empty: on the beam.
    pub offset_rad: Vec<Vec<f64>>,
}

/// The range bins the real objects' offsets are read in: lower edges, m.
const OFFSET_RANGES_M: [f64; 11] = [
    2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0,
];
/// A (ring, range bin) of fewer real-object returns takes the range bin's offset over all rings.
const MIN_OFFSET_RETURNS: usize = 30;
/// A range bin's pooled residuals are at most this many, taken evenly.
const MAX_SPREAD_SAMPLES: usize = 1024;
/// A (ring, range bin) of at least this many sampled returns lends their residuals; fewer, and
/// the range bin's over all rings stand in.
const MIN_CELL_RESIDUALS: usize = 16;

fn offset_bin(r: f64) -> usize {
    OFFSET_RANGES_M
        .partition_point(|&e| e <= r)
        .saturating_sub(1)
}

/// The rings' beams, as the moving sensor had them or as the still one has them.
#[derive(Debug, Clone, PartialEq)]
enum RingModel {
    Moving(crate::rings::SweepMotion),
    Still(Vec<crate::rings::Ring>),
}

impl RingElevation {
    /// The rings of `sensor` on the scan's `points`, with the sweep's motion when it explains
    /// them.
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Self {
        Self::with_motion(points, sensor, crate::rings::sweep_motion(points, sensor))
    }

    /// As `estimate`, with the sweep's motion already fitted (`rings::sweep_motion`).
    pub fn with_motion(
        points: &[Point],
        sensor: &SensorEstimate,
        motion: Option<crate::rings::SweepMotion>,
    ) -> Self {
        let model = match motion {
            Some(m) if m.explains_the_rings() => RingModel::Moving(m),
            _ => RingModel::Still(sensor.rings.clone()),
        };
        let mut ring = RingElevation {
            model,
            sigma_rad: Vec::new(),
            residual_rad: Vec::new(),
            pooled_residual_rad: Vec::new(),
            offset_rad: Vec::new(),
        };
        // Each ring's spread from up to about `SPREAD_SAMPLES` of its returns, evenly over the
        // scan (seeing a point from the moving sensor takes a few steps).
        let rings = sensor.rings.len();
        let stride = (points.len() / (SPREAD_SAMPLES * rings).max(1)).max(1);
        let mut residuals: Vec<Vec<f64>> = vec![Vec::new(); rings];
        let bins = OFFSET_RANGES_M.len();
        let mut by_cell: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); bins]; rings];
        for (p, &k) in points.iter().zip(&sensor.ring_of).step_by(stride) {
            if range_m(p) < MIN_RANGE_M {
                continue;
            }
            let (_, r, el, _) = ring.seen(p);
            let d = el - ring.elevation(k as usize, r);
            residuals[k as usize].push(d);
            by_cell[k as usize][offset_bin(r)].push(d);
        }
        ring.sigma_rad = residuals.iter_mut().map(|v| mad_sigma(v)).collect();
        ring.pooled_residual_rad = pooled_by_range(&by_cell);
        for v in by_cell.iter_mut().flatten() {
            v.sort_by(f64::total_cmp);
        }
        ring.residual_rad = by_cell;
        ring
    }

    /// The model fitted on the scan's returns, the ground's mostly, leaves an object's returns
    /// off it: on the real KITTI scans a ring's car, building and pole returns lie 0.005-0.018°
    /// off, one way at one range and the other at another, where the ground at the same ring
    /// and range lies within 0.004°. `scan-objects` reads that offset per ring and range bin on
    /// the real objects of the scan (`object_of`: each point's object, None for the rest): the
    /// median signed residual of their returns 2.5 m out or more; a (ring, bin) of fewer than
    /// `MIN_OFFSET_RETURNS` takes the bin's over all rings, a bin without one is on the beam.
    pub fn on_real_objects(
        mut self,
        points: &[Point],
        sensor: &SensorEstimate,
        object_of: &[Option<u32>],
    ) -> Self {
        let (rings, bins) = (self.sigma_rad.len(), OFFSET_RANGES_M.len());
        let mut by_cell: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); bins]; rings];
        for ((p, &k), o) in points.iter().zip(&sensor.ring_of).zip(object_of) {
            if o.is_none() || range_m(p) < MIN_RANGE_M {
                continue;
            }
            let (_, r, el, _) = self.seen(p);
            by_cell[k as usize][offset_bin(r)].push(el - self.elevation(k as usize, r));
        }
        let by_bin: Vec<f64> = (0..bins)
            .map(|b| {
                let mut all: Vec<f64> = by_cell.iter().flat_map(|c| c[b].iter().copied()).collect();
                if all.len() >= MIN_OFFSET_RETURNS {
                    median(&mut all).unwrap_or(0.0)
                } else {
                    0.0
                }
            })
            .collect();
        self.offset_rad = (by_cell.iter_mut())
            .map(|cells| {
                (cells.iter_mut().zip(&by_bin))
                    .map(|(v, &fallback)| {
                        if v.len() >= MIN_OFFSET_RETURNS {
                            median(v).unwrap_or(fallback)
                        } else {
                            fallback
                        }
                    })
                    .collect()
            })
            .collect();
        self
    }

    /// A point as the sensor saw it: where the sensor was (x, y), its range, elevation and
    /// azimuth from there (rad).
    fn seen(&self, p: &Point) -> ([f64; 2], f64, f64, f64) {
        let q = match &self.model {
            RingModel::Moving(m) => m.seen_from_sensor(p),
            RingModel::Still(_) => *p,
        };
        let o = [(p[0] - q[0]) as f64, (p[1] - q[1]) as f64];
        let (x, y, z) = (q[0] as f64, q[1] as f64, q[2] as f64);
        let d = (x * x + y * y).sqrt();
        let atan2 = crate::math::atan2;
        (o, (d * d + z * z).sqrt(), atan2(z, d), atan2(y, x))
    }

    /// Ring `k`'s beam elevation at range `r` from where the sensor was, rad.
    fn elevation(&self, k: usize, r: f64) -> f64 {
        match &self.model {
            RingModel::Moving(m) => {
                let [theta, h] = m.rings[k];
                theta + h / r
            }
            RingModel::Still(rings) => rings[k].elevation_at(r).to_radians(),
        }
    }

    /// Point `p` moved onto ring `k`'s beam at its range and azimuth as the sensor saw it, off
    /// it as one of the ring's returns at that range lies off it (one draw among the ring's
    /// sampled residuals there, or the range bin's over all rings where the ring has too few);
    /// with the real objects' offsets (`scan-objects`), by their offset there and N(0, σ of the
    /// ring), one draw. (The real objects' own spread about those offsets is narrower: a
    /// (ring, bin) holds a car or two, whose median it tracks; drawn from it, the objects'
    /// median residual was 0.0055° against the real objects' 0.0085° on the real KITTI scans,
    /// where the ring's σ gives 0.0101°.)
    pub fn put_on_ring(&self, p: &Point, k: usize, rng: &mut impl rand::Rng) -> [f32; 3] {
        let (o, r, _, az) = self.seen(p);
        let b = offset_bin(r);
        let sigma = self.sigma_rad.get(k).copied().unwrap_or(0.0);
        let off = match self.offset_rad.get(k) {
            Some(o) => o[b] + crate::math::gaussian(rng, sigma),
            None => {
                let cell = (self.residual_rad.get(k)).map_or(&[][..], |c| c[b].as_slice());
                let from = if cell.len() >= MIN_CELL_RESIDUALS {
                    cell
                } else {
                    (self.pooled_residual_rad.get(b)).map_or(&[][..], |v| v.as_slice())
                };
                match from.len() {
                    0 => 0.0,
                    n => from[rng.random_range(0..n)],
                }
            }
        };
        let el = self.elevation(k, r) + off;
        let ((se, ce), (sa, ca)) = (crate::math::sin_cos(el), crate::math::sin_cos(az));
        [
            (o[0] + r * ce * ca) as f32,
            (o[1] + r * ce * sa) as f32,
            (r * se) as f32,
        ]
    }
}

/// Per range bin, every ring's sampled residuals there, sorted, at most `MAX_SPREAD_SAMPLES` of
/// them taken evenly; a bin of fewer than `MIN_OFFSET_RETURNS` takes all the bins'. A ring's
/// returns do not stray alike at every range: on the real KITTI scans one 5-7.5 m out, the
/// road's, lies 0.003° off its ring (median), one 10-15 m out, among cars and walls, 0.008°;
/// one σ per ring put the range image's objects nearer their rings than the scan's returns at
/// their range.
fn pooled_by_range(by_cell: &[Vec<Vec<f64>>]) -> Vec<Vec<f64>> {
    let bins = OFFSET_RANGES_M.len();
    let by_bin: Vec<Vec<f64>> = (0..bins)
        .map(|b| by_cell.iter().flat_map(|c| c[b].iter().copied()).collect())
        .collect();
    let all: Vec<f64> = by_bin.iter().flatten().copied().collect();
    kept_evenly(by_bin, &all, MIN_OFFSET_RETURNS, MAX_SPREAD_SAMPLES)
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

    /// The synthetic KITTI-like sensor's known imperfections (`manifests/synthetic-sensors.toml`).
    fn imperfections(profile: &SensorProfile) -> crate::synth::Imperfections {
        profile
            .imperfections
            .expect("the built-in KITTI-like sensor is imperfect")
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
        // from (its own, or its range bin's when it had too few).
        for (b, (row, n)) in r.zero_share.iter().zip(&r.returns).enumerate() {
            let total: usize = n.iter().sum();
            for (l, z) in row.iter().enumerate() {
                let from = if n[l] >= MIN_BIN_RETURNS { n[l] } else { total };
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

    /// A synthetic scan whose returns are each moved off their ring in elevation by N(0, 0.002°)
    /// nearer than 10 m and N(0, 0.008°) farther (the road near the car against the walls
    /// beyond, as on the real KITTI scans): a point put on a ring at 6 m lies off it by the
    /// first, at 20 m by the second (median over the rings within 10 %, nearly every ring
    /// within 0.75-1.33x: a (ring, bin) lends 16 or more sampled residuals).
    #[test]
    fn a_point_put_on_a_ring_strays_as_the_scans_returns_at_its_range_do() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let truth = |r: f64| if r < 10.0 { 0.002f64 } else { 0.008 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for p in &mut points {
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            let (d, r) = (x.hypot(y), (x * x + y * y + z * z).sqrt());
            let el = z.atan2(d) + crate::math::gaussian(&mut rng, truth(r)).to_radians();
            let (c, s) = (el.cos() * r / d, el.sin() * r);
            [p[0], p[1], p[2]] = [(x * c) as f32, (y * c) as f32, s as f32];
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let on = RingElevation::estimate(&points, &sensor);
        assert!(matches!(on.model, RingModel::Still(_)));
        let mut ratios: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
        for k in 0..sensor.rings.len() {
            for (i, r) in [6.0f64, 20.0].into_iter().enumerate() {
                let el = sensor.rings[k].elevation_at(r).to_radians();
                let p = [(r * el.cos()) as f32, 0.0, (r * el.sin()) as f32, 0.0];
                let mut off: Vec<f64> = (0..2000)
                    .map(|_| {
                        let q = on.put_on_ring(&p, k, &mut rng);
                        let got = (q[2] as f64).atan2((q[0] as f64).hypot(q[1] as f64));
                        (got - el).to_degrees()
                    })
                    .collect();
                ratios[i].push(mad_sigma(&mut off) / truth(r));
            }
        }
        for (r, v) in [6, 20].iter().zip(ratios.iter_mut()) {
            let within = v.iter().filter(|x| (0.75..=1.33).contains(*x)).count();
            let med = median(v).unwrap();
            eprintln!(
                "{r} m: median {med:.3}x the truth, {within} of {} rings within",
                v.len()
            );
            assert!((0.9..=1.1).contains(&med), "{r} m: {med}x");
            assert!(
                within >= 58,
                "{r} m: {within} of 64 rings near the truth: {v:?}"
            );
        }
    }

    /// The synthetic sensor's rings are exact (a laser's elevation is constant, seen from its
    /// offset origin): their returns stray by nothing, and a point between two rings is put on
    /// the beam of the one it is given, at its range and azimuth.
    #[test]
    fn a_point_between_the_rings_is_put_on_its_rings_beam() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let on = RingElevation::estimate(&points, &sensor);
        assert!(
            matches!(on.model, RingModel::Still(_)),
            "the synthetic sensor stands still"
        );
        let mut sigma = on.sigma_rad.clone();
        assert!(median(&mut sigma).unwrap().to_degrees() < 1e-3, "{sigma:?}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for k in [5usize, 40] {
            let (a, b) = (&sensor.rings[k], &sensor.rings[k + 1]);
            // Halfway between ring k and the next, 12 m out at azimuth 30°.
            let el = ((a.elevation_deg + b.elevation_deg) / 2.0).to_radians();
            let (r, az) = (12.0f64, 30f64.to_radians());
            let p = [
                (r * el.cos() * az.cos()) as f32,
                (r * el.cos() * az.sin()) as f32,
                (r * el.sin()) as f32,
                0.0,
            ];
            let q = on.put_on_ring(&p, k, &mut rng);
            let (x, y, z) = (q[0] as f64, q[1] as f64, q[2] as f64);
            let d = (x * x + y * y).sqrt();
            assert!(((d * d + z * z).sqrt() - r).abs() < 1e-4);
            assert!((y.atan2(x) - az).abs() < 1e-5);
            let want = a.elevation_at(r);
            let got = z.atan2(d).to_degrees();
            assert!((got - want).abs() < 2e-3, "ring {k}: {got} for {want}");
            assert!(
                (got - el.to_degrees()).abs() > 0.1,
                "it moved onto the ring"
            );
        }
    }

    /// `scan-objects`: the synthetic sensor's cars lifted 0.01° off their rings read back as
    /// each (ring, range bin)'s offset, and a point put on a ring there lies that far off it;
    /// range bins without cars stay on the beam.
    #[test]
    fn the_real_objects_offset_from_their_rings_is_read_back_and_given() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, labels) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let lift = 0.01f64.to_radians();
        let car = |l: u16| l == 10;
        for (p, l) in points.iter_mut().zip(&labels) {
            if car(l.semantic()) {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                let (d, r) = (x.hypot(y), (x * x + y * y + z * z).sqrt());
                let el = z.atan2(d) + lift;
                let (c, s) = (el.cos() * r / d, el.sin() * r);
                [p[0], p[1], p[2]] = [(x * c) as f32, (y * c) as f32, s as f32];
            }
        }
        let object_of = real_object_of(&labels, car);
        let on =
            RingElevation::estimate(&points, &sensor).on_real_objects(&points, &sensor, &object_of);
        let mut with_cars = vec![0usize; OFFSET_RANGES_M.len()];
        for (p, o) in points.iter().zip(&object_of) {
            if o.is_some() && range_m(p) >= MIN_RANGE_M {
                with_cars[offset_bin(range_m(p))] += 1;
            }
        }
        let mut lifted = 0;
        for row in &on.offset_rad {
            for (b, &o) in row.iter().enumerate() {
                if with_cars[b] >= MIN_OFFSET_RETURNS {
                    assert!((o - lift).abs() < 0.001f64.to_radians(), "bin {b}: {o}");
                    lifted += 1;
                } else {
                    assert_eq!(o, 0.0, "bin {b} has no cars");
                }
            }
        }
        assert!(lifted > 0, "the synthetic scan has cars");
        let (k, b) = (
            30usize,
            with_cars
                .iter()
                .position(|&n| n >= MIN_OFFSET_RETURNS)
                .unwrap(),
        );
        let r = OFFSET_RANGES_M[b] + 0.5;
        let el = sensor.rings[k].elevation_at(r).to_radians();
        let p = [(r * el.cos()) as f32, 0.0, (r * el.sin()) as f32, 0.0];
        let q = on.put_on_ring(&p, k, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let got = (q[2] as f64).atan2(q[0] as f64);
        assert!(
            (got - el - lift).abs() < 0.002f64.to_radians(),
            "{got} for {}",
            el + lift
        );
    }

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
