//! Points by azimuth: a monotone stand-in for atan2 and the bucket arithmetic the scan index
//! and the z-buffer use to look only at an object's own sector.

use crate::math::sin_cos;

use super::project::Projection;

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
