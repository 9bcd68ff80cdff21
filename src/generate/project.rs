//! Stage "project": the spherical range image of §4.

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

    /// The image column coordinate of the direction (x, y), continuous: column u spans
    /// [u, u + 1), as `cell` puts points in columns.
    pub fn column(&self, x: f64, y: f64) -> f64 {
        0.5 * (1.0 - atan2(y, x) / std::f64::consts::PI) * self.w as f64
    }

    #[inline]
    pub fn cell_of_point(&self, p: &Point) -> (usize, f64) {
        self.cell(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// The row a beam at elevation `el` (radians, seen from the origin) falls in, as `cell`
    /// puts points in rows; None outside the image's field of view.
    pub fn row_of_elevation(&self, el: f64) -> Option<usize> {
        let v = (1.0 - (el - self.fov_down) / self.fov) * self.h as f64;
        (0.0..self.h as f64).contains(&v).then_some(v as usize)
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

    /// The range image of a scan as the sensor saw it: per cell, the index and range of the
    /// point nearest the sensor (the first of equals), None for an empty cell.
    pub fn nearest_points(&self, points: &[Point]) -> Vec<Option<(usize, f64)>> {
        let mut nearest: Vec<Option<(usize, f64)>> = vec![None; self.h * self.w];
        for (i, p) in points.iter().enumerate() {
            let (c, r) = self.cell_of_point(p);
            if nearest[c].is_none_or(|(_, best)| r < best) {
                nearest[c] = Some((i, r));
            }
        }
        nearest
    }

    /// Angular cell size (azimuth, elevation) in radians.
    pub fn cell_size(&self) -> (f64, f64) {
        (
            std::f64::consts::TAU / self.w as f64,
            self.fov / self.h as f64,
        )
    }
}

/// SemanticKITTI's range image, for the unit tests of the stages.
#[cfg(test)]
pub(crate) fn kitti() -> Projection {
    Projection::new(&Sensor {
        beams: 64,
        fov_up_deg: 3.0,
        fov_down_deg: -25.0,
        width: 2048,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
