//! How the sensor moved during its sweep, as far as the rings tell.
//!
//! A spinning LiDAR fires its lasers over a whole turn (0.1 s for KITTI's HDL-64E, 0.05 s for
//! nuScenes's HDL-32E) while the car moves, and datasets store the points in one frame: each
//! firing was seen from where the sensor was at its time. Seen from the frame's origin instead,
//! a ring is then no longer one line el = θ + asin(h / R): it bends with azimuth, by as much as
//! ±1° on nuScenes's lower rings, whose points are 5 m away. The motion is modelled as the
//! sensor's horizontal position moving linearly over the turn: o(φ) = start + τ(φ) per_turn,
//! τ the fraction of the turn since the azimuth `cut` where time wraps (either direction of
//! spin: the other one is the same line run backwards). Seen from o(φ), a point's elevation
//! is, to first order, its elevation from the origin plus g · o(φ), g = z (x, y) / (R² d), so
//! the rings' θ_k, h_k and the four motion numbers are one linear least-squares problem
//! (the rings' own unknowns eliminated per ring), robust by iterated Huber weights, for each
//! cut on a 15° grid; the best cut is kept.
//!
//! This measures; the `raycast` mode does not use it yet: its beams are the static models.

use super::{range_m, SensorEstimate};
use crate::io::Point;
use crate::math::{atan2, hypot};

/// Points per ring the motion is fitted on (evenly spaced over the ring), beyond this range.
const POINTS_PER_RING: usize = 64;
const MIN_RANGE_M: f64 = 2.5;
/// The cut is searched on a coarse grid with a short fit, then on a fine one around the best.
const COARSE_CUT_STEP_DEG: f64 = 45.0;
const CUT_STEP_DEG: f64 = 15.0;
const COARSE_HUBER_PASSES: usize = 3;
const HUBER_PASSES: usize = 6;
/// Fits from the points seen from the motion found so far.
const REFINE_PASSES: usize = 3;

/// The sweep's motion, and how much of the rings' scatter it explains.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepMotion {
    /// The azimuth where the turn starts (where time wraps), degrees.
    pub cut_deg: f64,
    /// The sensor's horizontal position at the cut, in the scan's frame, m.
    pub start_m: [f64; 2],
    /// Its horizontal displacement over the turn, m.
    pub per_turn_m: [f64; 2],
    /// Median |el − model| of the fitted points with the motion modelled, degrees.
    pub residual_deg: f64,
    /// The same with the sensor held still (the rings' static models refitted on the same
    /// points), degrees.
    pub static_residual_deg: f64,
    /// Per ring, (θ rad, h m) of el = θ + h / R seen from where the sensor was.
    #[serde(skip)]
    pub rings: Vec<[f64; 2]>,
}

impl SweepMotion {
    /// How far the sensor moved over the turn, m.
    pub fn distance_m(&self) -> f64 {
        hypot(self.per_turn_m[0], self.per_turn_m[1])
    }

    /// Whether the motion explains the rings: the sensor moved at least a centimetre, and the
    /// rings' residual with the motion is under half the still sensor's.
    pub fn explains_the_rings(&self) -> bool {
        self.distance_m() >= 0.01 && self.residual_deg < 0.5 * self.static_residual_deg
    }

    /// The farthest the sensor was from the scan's origin during the turn, m.
    pub fn reach_m(&self) -> f64 {
        self.path().reach_m()
    }

    /// Where the sensor was (horizontally, in the scan's frame) when it fired at azimuth
    /// `azimuth_rad`.
    pub fn position_at(&self, azimuth_rad: f64) -> [f64; 2] {
        position(azimuth_rad.to_degrees(), self.cut_deg, self.motion())
    }

    /// A point as the sensor saw it, from where it was when it fired at the point: the point
    /// less that position, the firing's azimuth found by fixed-point steps from the point's
    /// own.
    pub fn seen_from_sensor(&self, p: &Point) -> Point {
        // A beam without a return (nuScenes keeps it at the origin) stays where it is: it is in
        // no native cell.
        if p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0 {
            return *p;
        }
        let (x, y) = (p[0] as f64, p[1] as f64);
        let (o, _) = firing(x, y, self.cut_deg, self.motion());
        [(x - o[0]) as f32, (y - o[1]) as f32, p[2], p[3]]
    }

    /// The sensor's path over the turn, without the rings: what maps points between the
    /// scan's frame and the sensor's view.
    pub fn path(&self) -> SensorPath {
        SensorPath {
            cut_deg: self.cut_deg,
            motion: self.motion(),
        }
    }

    fn motion(&self) -> [f64; 4] {
        [
            self.start_m[0],
            self.start_m[1],
            self.per_turn_m[0],
            self.per_turn_m[1],
        ]
    }

    /// |el − model| of a point to the nearest ring, seen from where the sensor was at the
    /// point's azimuth, degrees: how far off the moving sensor's beams it lies.
    pub fn residual_deg(&self, p: &Point) -> f64 {
        let s = sample_of(p, 0, Some((self.cut_deg, self.motion())));
        self.rings
            .iter()
            .map(|[theta, h]| (s.el - theta - h * s.u).abs())
            .fold(f64::INFINITY, f64::min)
            .to_degrees()
    }
}

/// Where the sensor was over its turn (`SweepMotion::path`): a point of the scan's frame seen
/// from where the sensor was when it fired at it, and back. Seen so, the whole sweep is one
/// view from one origin, each return on the ray that fired it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPath {
    cut_deg: f64,
    motion: [f64; 4],
}

impl SensorPath {
    /// The point (x, y, z) of the scan's frame less where the sensor was when it fired at it
    /// (as `SweepMotion::seen_from_sensor`).
    pub fn seen(&self, p: [f64; 3]) -> [f64; 3] {
        if p == [0.0; 3] {
            return p;
        }
        let (o, _) = firing(p[0], p[1], self.cut_deg, self.motion);
        [p[0] - o[0], p[1] - o[1], p[2]]
    }

    /// The inverse of `seen`: a point seen from the sensor, fired at its own azimuth, put in
    /// the scan's frame.
    pub fn in_scan_frame(&self, q: [f64; 3]) -> [f64; 3] {
        let o = self.sensor_at(q);
        [q[0] + o[0], q[1] + o[1], q[2]]
    }

    /// Where the sensor was (in the scan's frame, at its height) when it fired along the
    /// direction `d` seen from it.
    pub fn sensor_at(&self, d: [f64; 3]) -> [f64; 3] {
        let o = position(atan2(d[1], d[0]).to_degrees(), self.cut_deg, self.motion);
        [o[0], o[1], 0.0]
    }

    /// The farthest the sensor was from the scan's origin during the turn, m.
    pub fn reach_m(&self) -> f64 {
        let [x, y, dx, dy] = self.motion;
        hypot(x, y).max(hypot(x + dx, y + dy))
    }
}

/// One fitted point: its ring, elevation (rad), 1 / R, motion gradient g and azimuth.
struct Sample {
    ring: usize,
    el: f64,
    u: f64,
    g: [f64; 2],
    azimuth_deg: f64,
}

/// The motion of the sweep `points` whose rings are `est`; None with too few points to tell.
pub fn sweep_motion(points: &[Point], est: &SensorEstimate) -> Option<SweepMotion> {
    let rings = est.rings.len();
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); rings];
    for (i, &r) in est.ring_of.iter().enumerate() {
        if range_m(&points[i]) >= MIN_RANGE_M {
            members[r as usize].push(i);
        }
    }
    let mut chosen: Vec<(usize, usize)> = Vec::new(); // (ring, point)
    for (ring, m) in members.iter().enumerate() {
        let stride = m.len().div_ceil(POINTS_PER_RING).max(1);
        chosen.extend(m.iter().step_by(stride).map(|&i| (ring, i)));
    }
    if chosen.len() < 300 {
        return None;
    }
    // The cut on its grid, with the first-order fit from the origin.
    let first = samples_from(points, &chosen, None);
    let still = fit(&first, rings, None, HUBER_PASSES).residual;
    let best_of = |cuts: &mut dyn Iterator<Item = f64>, passes: usize| {
        let mut best: Option<(f64, [f64; 4], f64)> = None;
        for cut in cuts {
            let found = fit(&first, rings, Some(cut), passes);
            if best.is_none_or(|b| found.residual < b.2) {
                best = Some((cut, found.q, found.residual));
            }
        }
        best
    };
    let coarse = (0..(360.0 / COARSE_CUT_STEP_DEG) as usize)
        .map(|k| -180.0 + COARSE_CUT_STEP_DEG * k as f64);
    let (around, _, _) = best_of(&mut coarse.into_iter(), COARSE_HUBER_PASSES)?;
    let fine = (-2..=2).map(|k| {
        let c = around + CUT_STEP_DEG * k as f64;
        (c + 180.0).rem_euclid(360.0) - 180.0
    });
    let (cut, q, _) = best_of(&mut fine.into_iter(), HUBER_PASSES)?;
    // el from the origin = el from o(φ) − g · o(φ): the fitted coefficients are −o. The
    // first-order answer is refined by seeing the points from it and fitting what is left.
    let mut motion = [-q[0], -q[1], -q[2], -q[3]];
    for _ in 0..REFINE_PASSES {
        let seen = samples_from(points, &chosen, Some((cut, motion)));
        let dq = fit(&seen, rings, Some(cut), HUBER_PASSES).q;
        for (m, d) in motion.iter_mut().zip(dq) {
            *m -= d;
        }
    }
    // The rings' models seen from where the sensor was.
    let seen = fit(
        &samples_from(points, &chosen, Some((cut, motion))),
        rings,
        None,
        HUBER_PASSES,
    );
    Some(SweepMotion {
        cut_deg: cut,
        start_m: [motion[0], motion[1]],
        per_turn_m: [motion[2], motion[3]],
        residual_deg: seen.residual.to_degrees(),
        static_residual_deg: still.to_degrees(),
        rings: seen.rings,
    })
}

/// The sensor's horizontal position at azimuth `a` (degrees) under `motion` (start, per turn).
fn position(a: f64, cut: f64, motion: [f64; 4]) -> [f64; 2] {
    let t = turn_fraction(a, cut);
    [motion[0] + t * motion[2], motion[1] + t * motion[3]]
}

/// Where the sensor was when it fired at the point (x, y), and the firing's azimuth (degrees):
/// two fixed-point steps from the point's own azimuth. The position moves by about a
/// centimetre a degree, so each step shrinks the error by d / 0.13 m (20x at 3 m).
fn firing(x: f64, y: f64, cut: f64, motion: [f64; 4]) -> ([f64; 2], f64) {
    let a0 = atan2(y, x).to_degrees();
    let o = position(a0, cut, motion);
    let a1 = atan2(y - o[1], x - o[0]).to_degrees();
    (position(a1, cut, motion), a1)
}

/// The chosen (ring, point) pairs as fitted samples, seen from the origin or, with `from`
/// (cut, motion), from where the sensor was at each point's azimuth.
fn samples_from(
    points: &[Point],
    chosen: &[(usize, usize)],
    from: Option<(f64, [f64; 4])>,
) -> Vec<Sample> {
    (chosen.iter())
        .map(|&(ring, i)| sample_of(&points[i], ring, from))
        .collect()
}

/// One point of ring `ring` as a fitted sample (see `samples_from`).
fn sample_of(p: &Point, ring: usize, from: Option<(f64, [f64; 4])>) -> Sample {
    let (mut x, mut y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    let mut azimuth_deg = atan2(y, x).to_degrees();
    if let Some((cut, motion)) = from {
        let (o, a) = firing(x, y, cut, motion);
        (x, y, azimuth_deg) = (x - o[0], y - o[1], a);
    }
    let d = hypot(x, y);
    let r2 = d * d + z * z;
    Sample {
        ring,
        el: atan2(z, d),
        u: 1.0 / r2.sqrt(),
        g: [z * x / (r2 * d), z * y / (r2 * d)],
        azimuth_deg,
    }
}

/// The fraction of the turn since `cut` at azimuth `a` (degrees).
fn turn_fraction(a: f64, cut: f64) -> f64 {
    (a - cut).rem_euclid(360.0) / 360.0
}

/// Robust least squares of el = θ_k + h_k u + f · q, f = (g, τ g) (no motion terms without a
/// cut): q (the motion's start and per-turn displacement, negated) and the median |residual|
/// (rad).
fn fit(samples: &[Sample], rings: usize, cut: Option<f64>, passes: usize) -> Fitted {
    let features = |s: &Sample| -> [f64; 4] {
        match cut {
            Some(c) => {
                let t = turn_fraction(s.azimuth_deg, c);
                [s.g[0], s.g[1], t * s.g[0], t * s.g[1]]
            }
            None => [0.0; 4],
        }
    };
    let f: Vec<[f64; 4]> = samples.iter().map(features).collect();
    let mut w = vec![1.0; samples.len()];
    let mut q = [0.0; 4];
    let mut residuals = vec![0.0; samples.len()];
    let mut ring_models = Vec::new();
    for _ in 0..passes {
        // Per ring, the weighted means and the 1 / R column, to take θ_k and h_k out of the
        // rest: each column is replaced by its residual on (1, u) within the ring.
        let mut sums = vec![[0.0f64; 3]; rings]; // w, w u, w u²
        for (s, &wi) in samples.iter().zip(&w) {
            let a = &mut sums[s.ring];
            a[0] += wi;
            a[1] += wi * s.u;
            a[2] += wi * s.u * s.u;
        }
        // Per ring, the weighted least squares of a per-sample value v on (1, u).
        let coefs = |v: &dyn Fn(usize) -> f64| -> Vec<[f64; 2]> {
            let mut b = vec![[0.0f64; 2]; rings];
            for (i, s) in samples.iter().enumerate() {
                b[s.ring][0] += w[i] * v(i);
                b[s.ring][1] += w[i] * s.u * v(i);
            }
            (0..rings)
                .map(|k| {
                    let [n, su, suu] = sums[k];
                    let det = n * suu - su * su;
                    if det.abs() < 1e-300 {
                        return [if n > 0.0 { b[k][0] / n } else { 0.0 }, 0.0];
                    }
                    [
                        (suu * b[k][0] - su * b[k][1]) / det,
                        (n * b[k][1] - su * b[k][0]) / det,
                    ]
                })
                .collect()
        };
        // The fitted part of v.
        let project = |v: &dyn Fn(usize) -> f64| -> Vec<f64> {
            let coef = coefs(v);
            samples
                .iter()
                .map(|s| coef[s.ring][0] + coef[s.ring][1] * s.u)
                .collect()
        };
        let el_fit = project(&|i| samples[i].el);
        let e: Vec<f64> = (0..samples.len())
            .map(|i| samples[i].el - el_fit[i])
            .collect();
        if cut.is_some() {
            let cols: Vec<Vec<f64>> = (0..4)
                .map(|c| {
                    let fit_c = project(&|i| f[i][c]);
                    (0..samples.len()).map(|i| f[i][c] - fit_c[i]).collect()
                })
                .collect();
            let mut ata = nalgebra::Matrix4::<f64>::zeros();
            let mut atb = nalgebra::Vector4::<f64>::zeros();
            for i in 0..samples.len() {
                for r in 0..4 {
                    atb[r] += w[i] * cols[r][i] * e[i];
                    for c in 0..4 {
                        ata[(r, c)] += w[i] * cols[r][i] * cols[c][i];
                    }
                }
            }
            if let Some(sol) = ata.lu().solve(&atb) {
                q = [sol[0], sol[1], sol[2], sol[3]];
            }
            for i in 0..samples.len() {
                residuals[i] = e[i] - (0..4).map(|c| cols[c][i] * q[c]).sum::<f64>();
            }
        } else {
            residuals.copy_from_slice(&e);
        }
        ring_models = coefs(&|i| samples[i].el - (0..4).map(|c| f[i][c] * q[c]).sum::<f64>());
        let mut abs: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
        let mad = super::median(&mut abs).unwrap_or(0.0);
        let c = (1.345 * 1.4826 * mad).max(1e-9);
        for (wi, r) in w.iter_mut().zip(&residuals) {
            *wi = if r.abs() <= c { 1.0 } else { c / r.abs() };
        }
    }
    let mut abs: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
    Fitted {
        q,
        residual: super::median(&mut abs).unwrap_or(f64::NAN),
        rings: ring_models,
    }
}

/// What `fit` found: the motion terms, the median |residual| (rad) and per ring (θ rad, h m).
struct Fitted {
    q: [f64; 4],
    residual: f64,
    rings: Vec<[f64; 2]>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_without_a_return_stays_at_the_origin() {
        let m = SweepMotion {
            cut_deg: -180.0,
            start_m: [-0.4, 0.0],
            per_turn_m: [0.8, 0.0],
            residual_deg: 0.0,
            static_residual_deg: 1.0,
            rings: vec![[0.0, 0.0]],
        };
        assert_eq!(
            m.seen_from_sensor(&[0.0, 0.0, 0.0, 0.5]),
            [0.0, 0.0, 0.0, 0.5]
        );
        // Straight ahead is half a turn from the cut at the back: the sensor was at the origin.
        let p = m.seen_from_sensor(&[10.0, 0.0, -1.0, 0.5]);
        assert!((p[0] - 10.0).abs() < 1e-6 && p[1].abs() < 1e-6, "{p:?}");
        // Just past the cut at the back the sensor was 0.4 m back: a point 10 m behind the
        // origin is 9.6 m behind it.
        let p = m.seen_from_sensor(&[-10.0, -0.001, -1.0, 0.5]);
        assert!((p[0] + 9.6).abs() < 1e-3, "{p:?}");
    }

    /// KITTI 00/000000's motion: a point seen from the sensor and put back in the scan's frame
    /// is where it was (within a millimetre: two fixed-point steps at 3 m), `seen` agrees with
    /// `seen_from_sensor`, and the sensor for a direction is the one that fired along it.
    #[test]
    fn the_sensors_view_and_the_scans_frame_are_inverse() {
        let m = SweepMotion {
            cut_deg: -180.0,
            start_m: [0.40307808, 0.0030665],
            per_turn_m: [-0.80731628, -0.03965817],
            residual_deg: 0.0,
            static_residual_deg: 1.0,
            rings: vec![[0.0, 0.0]],
        };
        let path = m.path();
        assert!((path.reach_m() - m.reach_m()).abs() < 1e-12);
        for (k, r) in (0..72).flat_map(|k| [(k, 3.0), (k, 12.0), (k, 48.0)]) {
            let a = (k as f64 * 5.0 + 0.3).to_radians();
            let p = [r * a.cos(), r * a.sin(), -1.2];
            let q = path.seen(p);
            let f = m.seen_from_sensor(&[p[0] as f32, p[1] as f32, p[2] as f32, 0.0]);
            assert!((q[0] - f[0] as f64).abs() < 1e-5 && (q[1] - f[1] as f64).abs() < 1e-5);
            let back = path.in_scan_frame(q);
            let err = (back[0] - p[0]).hypot(back[1] - p[1]);
            assert!(err < 1e-3, "{p:?}: back at {back:?}");
            // The sensor that fired along q, plus q, is the point.
            let o = path.sensor_at(q);
            assert!((o[0] + q[0] - back[0]).abs() < 1e-12 && o[2] == 0.0);
        }
        assert_eq!(path.seen([0.0; 3]), [0.0; 3]);
    }

    #[test]
    fn the_turn_starts_at_the_cut() {
        assert_eq!(turn_fraction(-180.0, -180.0), 0.0);
        assert_eq!(turn_fraction(0.0, -180.0), 0.5);
        assert!((turn_fraction(179.0, 180.0) - 359.0 / 360.0).abs() < 1e-12);
        assert_eq!(turn_fraction(90.0, 90.0), 0.0);
    }
}
