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

mod drop;
mod firing;
mod intensity;
mod range_noise;
mod ring_elevation;

pub use drop::{HoleRuns, RayDrop, RealRun, RealRuns};
pub use firing::{half_and_whole_steps, AzimuthJitter, HalfSteps};
pub use intensity::{IntensityResponse, ObjectDraw, ObjectResponse};
pub use range_noise::RangeNoise;
pub use ring_elevation::RingElevation;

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
/// 1.4826 × the median absolute deviation from the median: σ for Gaussian values.
fn mad_sigma(v: &mut [f64]) -> f64 {
    let m = median(v).unwrap_or(0.0);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    1.4826 * median(&mut dev).unwrap_or(0.0)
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

/// The synthetic KITTI-like sensor's known imperfections (`manifests/synthetic-sensors.toml`).
#[cfg(test)]
fn imperfections(profile: &crate::synth::SensorProfile) -> crate::synth::Imperfections {
    profile
        .imperfections
        .expect("the built-in KITTI-like sensor is imperfect")
}
