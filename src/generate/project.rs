//! Stage "project": the spherical range image of PROTOCOL.md section 4.

use crate::io::Point;
use crate::manifest::Sensor;
use crate::math::{asin, atan2, hypot, sin_cos};

/// Geometry of the H x W range image.
#[derive(Debug, Clone, Copy)]
pub struct Projection {
    pub h: usize,
    pub w: usize,
    fov_down: f64,
    fov: f64,
}

impl Projection {
    pub fn new(s: &Sensor) -> Self {
        let (up, down) = (s.fov_up_deg.to_radians(), s.fov_down_deg.to_radians());
        Projection {
            h: s.beams,
            w: s.width,
            fov_down: down,
            fov: up - down,
        }
    }

    /// Row-major cell index (v * W + u) and range of a point.
    #[inline]
    pub fn cell(&self, x: f64, y: f64, z: f64) -> (usize, f64) {
        let r = (x * x + y * y + z * z).sqrt();
        let u = 0.5 * (1.0 - atan2(y, x) / std::f64::consts::PI) * self.w as f64;
        let s = if r > 0.0 {
            (z / r).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let v = (1.0 - (asin(s) - self.fov_down) / self.fov) * self.h as f64;
        // floor, then clamp: the cast truncates, which differs from floor only on (-1, 0), and
        // that clamps to 0 either way; it saves a libm call (baseline x86-64 has no roundsd).
        // max/min (not clamp) also map NaN to a bound.
        let u = u.max(0.0).min((self.w - 1) as f64);
        let v = v.max(0.0).min((self.h - 1) as f64);
        // SAFETY: u in [0, W - 1] and v in [0, H - 1], not NaN: both fit an i32. (A plain `as`
        // adds saturation checks that cost more than the trigonometry here.)
        let (u, v) = unsafe { (u.to_int_unchecked::<i32>(), v.to_int_unchecked::<i32>()) };
        (v as usize * self.w + u as usize, r)
    }

    #[inline]
    pub fn cell_of_point(&self, p: &Point) -> (usize, f64) {
        self.cell(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// Beam elevation of row v and azimuth of column u, at the cell centre.
    pub fn cell_angles(&self, cell: usize) -> (f64, f64) {
        let (v, u) = (cell / self.w, cell % self.w);
        let el = self.fov_down + self.fov * (1.0 - (v as f64 + 0.5) / self.h as f64);
        let az = std::f64::consts::PI * (1.0 - 2.0 * (u as f64 + 0.5) / self.w as f64);
        (el, az)
    }

    /// The point at `range` along the beam of `cell`.
    pub fn reproject(&self, cell: usize, range: f64) -> [f64; 3] {
        let (el, az) = self.cell_angles(cell);
        let (se, ce) = sin_cos(el);
        let (sa, ca) = sin_cos(az);
        [range * ce * ca, range * ce * sa, range * se]
    }

    /// The point `cell` emits at `range`, as written (float32).
    pub fn emitted_point(&self, cell: usize, range: f64) -> [f32; 3] {
        let p = self.reproject(cell, range);
        [p[0] as f32, p[1] as f32, p[2] as f32]
    }

    /// Whether the point `cell` emits at `range` lies within `radius` horizontally, judged on
    /// the float32 coordinates that are written.
    pub fn emits_within(&self, cell: usize, range: f64, radius: f64) -> bool {
        let p = self.emitted_point(cell, range);
        hypot(p[0] as f64, p[1] as f64) <= radius
    }

    /// Angular cell size (azimuth, elevation) in radians.
    pub fn cell_size(&self) -> (f64, f64) {
        (
            std::f64::consts::TAU / self.w as f64,
            self.fov / self.h as f64,
        )
    }
}

/// Monotone stand-in for atan2 without trigonometry ("diamond angle"), in [0, 4): one quadrant
/// per unit, counter-clockwise from +x. Quadrant q gives q + (|y| or |x|) / (|x| + |y|);
/// written without branches so a loop over a scan vectorises.
#[inline]
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let s = ax + ay;
    let (upper, right) = (y >= 0.0, x >= 0.0);
    let num = if upper == right { ay } else { ax };
    let quadrant = match (upper, right) {
        (true, true) => 0.0,
        (true, false) => 1.0,
        (false, false) => 2.0,
        (false, true) => 3.0,
    };
    if s == 0.0 {
        0.0
    } else {
        quadrant + num / s
    }
}

pub const AZIMUTH_BUCKETS: usize = 1024;

/// The azimuth bucket of a direction in the ground plane (a monotone stand-in for atan2).
#[inline]
pub fn azimuth_bucket(x: f64, y: f64) -> usize {
    bucket_of_pseudo_angle(pseudo_angle(x, y))
}

#[inline]
fn bucket_of_pseudo_angle(a: f64) -> usize {
    let b = (a * (AZIMUTH_BUCKETS as f64 / 4.0))
        .max(0.0)
        .min((AZIMUTH_BUCKETS - 1) as f64);
    // SAFETY: b is in [0, AZIMUTH_BUCKETS - 1] and not NaN (max/min return the non-NaN
    // operand), so it fits an i32.
    unsafe { b.to_int_unchecked::<i32>() as usize }
}

/// The buckets the sector of an axis-aligned rectangle not containing the sensor covers, as
/// (first, span) for `mark_buckets`, with one bucket of slack on each side for rounding;
/// every bucket if the rectangle contains the sensor (or touches it).
pub fn rectangle_buckets(x0: f64, x1: f64, y0: f64, y1: f64) -> (u16, u16) {
    if x0 <= 0.0 && 0.0 <= x1 && y0 <= 0.0 && 0.0 <= y1 {
        return (0, (AZIMUTH_BUCKETS - 1) as u16);
    }
    // Seen from outside, a rectangle spans less than half a turn (2 pseudo-angle units):
    // measure its corners from the first one, on the circle.
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)].map(|(x, y)| pseudo_angle(x, y));
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for a in &corners[1..] {
        let mut d = a - corners[0];
        if d > 2.0 {
            d -= 4.0;
        } else if d <= -2.0 {
            d += 4.0;
        }
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let wrap = |a: f64| {
        if a < 0.0 {
            a + 4.0
        } else if a >= 4.0 {
            a - 4.0
        } else {
            a
        }
    };
    let b0 = bucket_of_pseudo_angle(wrap(corners[0] + lo));
    let b1 = bucket_of_pseudo_angle(wrap(corners[0] + hi));
    let first = (b0 + AZIMUTH_BUCKETS - 1) % AZIMUTH_BUCKETS;
    let span = ((b1 + AZIMUTH_BUCKETS - b0) % AZIMUTH_BUCKETS + 2).min(AZIMUTH_BUCKETS - 1);
    (first as u16, span as u16)
}

/// For each image column, the azimuth buckets its points can fall in (one bucket of slack on
/// each side for rounding), so an object marks buckets per touched cell, not per sample.
pub fn column_buckets(proj: &Projection) -> Vec<(u16, u16)> {
    (0..proj.w)
        .map(|u| {
            let az = |c: f64| std::f64::consts::PI * (1.0 - 2.0 * c / proj.w as f64);
            let (hi, lo) = (az(u as f64), az(u as f64 + 1.0));
            let (s0, c0) = sin_cos(lo);
            let (s1, c1) = sin_cos(hi);
            let b0 = azimuth_bucket(c0, s0);
            let b1 = azimuth_bucket(c1, s1);
            let first = (b0 + AZIMUTH_BUCKETS - 1) % AZIMUTH_BUCKETS;
            let span = (b1 + AZIMUTH_BUCKETS - b0) % AZIMUTH_BUCKETS + 2;
            (first as u16, span as u16)
        })
        .collect()
}

/// Mark `span + 1` buckets from `first` on, wrapping around.
pub fn mark_buckets(marked: &mut [bool; AZIMUTH_BUCKETS], (first, span): (u16, u16)) {
    for_each_bucket((first, span), |b| marked[b] = true);
}

/// The `span + 1` buckets from `first` on, wrapping around.
pub fn for_each_bucket((first, span): (u16, u16), mut f: impl FnMut(usize)) {
    for k in 0..=span as usize {
        f((first as usize + k) % AZIMUTH_BUCKETS);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kitti() -> Projection {
        Projection::new(&Sensor {
            beams: 64,
            fov_up_deg: 3.0,
            fov_down_deg: -25.0,
            width: 2048,
        })
    }

    #[test]
    fn protocol_formula_at_known_directions() {
        let p = kitti();
        // Straight ahead at the horizon: u = W/2, v = (1 - 25/28) * 64 = 6.857 -> 6.
        let (c, r) = p.cell(10.0, 0.0, 0.0);
        assert_eq!((c / 2048, c % 2048), (6, 1024));
        assert!((r - 10.0).abs() < 1e-12);
        // Left (+y) is azimuth +90 deg: u = 0.5 * (1 - 0.5) * W = 512.
        assert_eq!(p.cell(0.0, 5.0, 0.0).0 % 2048, 512);
        // Far below the fov clamps to the last row.
        assert_eq!(p.cell(1.0, 0.0, -10.0).0 / 2048, 63);
    }

    #[test]
    fn reprojection_lands_in_its_own_cell() {
        let p = kitti();
        for cell in [
            0,
            77,
            2047,
            6 * 2048 + 1024,
            63 * 2048 + 5,
            40 * 2048 + 1999,
        ] {
            let q = p.reproject(cell, 12.5);
            assert_eq!(p.cell(q[0], q[1], q[2]).0, cell);
        }
    }

    #[test]
    fn pseudo_angle_is_monotone_in_azimuth() {
        let mut prev = -1.0;
        for k in 0..3600 {
            let a = k as f64 * std::f64::consts::TAU / 3600.0 + 1e-9;
            let pa = pseudo_angle(a.cos(), a.sin());
            assert!(pa > prev, "at {a}");
            prev = pa;
        }
    }
}
