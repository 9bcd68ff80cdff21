//! Stage "place": where an object may stand (§3).
//!
//! Proposals come from the surface grid (uniform over the *area* of occupied allowed-surface
//! cells); every check touches only the grid cells under the object.

use serde::Serialize;

use crate::io::Point;
use crate::manifest::PlacementRules;
use crate::math::{atan, hypot, sin_cos};

use super::grid::SurfaceGrid;
use super::record::Rejection;

/// Where and how an object stands: yaw about z, then scale, then translation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    /// Height of the object's lowest point (on the fitted ground plane).
    pub z: f64,
    pub yaw: f64,
    /// Metres per file unit.
    pub scale: f64,
}

impl Pose {
    /// The mesh's prepared vertices placed in the scan: yaw about z, scale, translation.
    pub fn apply(&self, vertices: &[[f64; 3]], out: &mut Vec<[f64; 3]>) {
        out.clear();
        let (s, c) = sin_cos(self.yaw);
        out.extend(vertices.iter().map(|v| {
            let (x, y, z) = (v[0] * self.scale, v[1] * self.scale, v[2] * self.scale);
            [c * x - s * y + self.x, s * x + c * y + self.y, z + self.z]
        }));
    }
}

/// The oriented footprint rectangle of a placed object, with its height.
#[derive(Debug, Clone, Copy)]
pub struct Footprint {
    pub cx: f64,
    pub cy: f64,
    pub yaw: f64,
    pub hx: f64,
    pub hy: f64,
    pub height: f64,
}

impl Footprint {
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = sin_cos(self.yaw);
        [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].map(|(a, b)| {
            let (lx, ly) = (a * self.hx, b * self.hy);
            [self.cx + c * lx - s * ly, self.cy + s * lx + c * ly]
        })
    }

    /// Point in the footprint's frame.
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = sin_cos(self.yaw);
        let (dx, dy) = (x - self.cx, y - self.cy);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// Separating-axis test between two oriented rectangles grown by `margin`.
    pub fn overlaps(&self, other: &Footprint, margin: f64) -> bool {
        let grow = |f: &Footprint| Footprint {
            hx: f.hx + margin,
            hy: f.hy + margin,
            ..*f
        };
        let (a, b) = (grow(self), grow(other));
        let (ca, cb) = (a.corners(), b.corners());
        for f in [&a, &b] {
            let (s, c) = sin_cos(f.yaw);
            for axis in [[c, s], [-s, c]] {
                let proj = |pts: &[[f64; 2]; 4]| {
                    pts.iter()
                        .map(|p| p[0] * axis[0] + p[1] * axis[1])
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                            (lo.min(v), hi.max(v))
                        })
                };
                let (pa, pb) = (proj(&ca), proj(&cb));
                if pa.1 < pb.0 || pb.1 < pa.0 {
                    return false;
                }
            }
        }
        true
    }
}

/// z = a x + b y + c
#[derive(Debug, Clone, Copy, Serialize)]
pub struct GroundPlane {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

impl GroundPlane {
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
    pub fn slope_deg(&self) -> f64 {
        atan(hypot(self.a, self.b)).to_degrees()
    }
}

/// Least-squares plane through the allowed-surface points within `radius` of (x, y).
pub fn fit_ground(
    grid: &SurfaceGrid,
    points: &[Point],
    x: f64,
    y: f64,
    radius: f64,
    rules: &PlacementRules,
) -> Result<GroundPlane, Rejection> {
    // Centred sums keep the normal equations well conditioned.
    let (mut n, mut sx, mut sy, mut sz, mut sxx, mut sxy, mut syy, mut sxz, mut syz) =
        (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let r2 = radius * radius;
    grid.for_each_in_box(x - radius, x + radius, y - radius, y + radius, |i| {
        if !grid.allowed[i] {
            return;
        }
        let p = points[i];
        let (dx, dy, z) = (p[0] as f64 - x, p[1] as f64 - y, p[2] as f64);
        if dx * dx + dy * dy > r2 {
            return;
        }
        n += 1.0;
        sx += dx;
        sy += dy;
        sz += z;
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxz += dx * z;
        syz += dy * z;
    });
    if (n as usize) < rules.min_support_points.max(3) {
        return Err(Rejection::TooFewSupportPoints);
    }
    // Solve [sxx sxy sx; sxy syy sy; sx sy n] [a b c]' = [sxz syz sz]' by Cramer's rule.
    let m = [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]];
    let rhs = [sxz, syz, sz];
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(m);
    if d.abs() < 1e-9 * (n * n * n).max(1.0) * 1e-6 {
        // Collinear support (a single scan line): not enough to know the slope.
        return Err(Rejection::TooFewSupportPoints);
    }
    let col = |k: usize| {
        let mut mm = m;
        for r in 0..3 {
            mm[r][k] = rhs[r];
        }
        det3(mm) / d
    };
    let (a, b, c0) = (col(0), col(1), col(2));
    let plane = GroundPlane {
        a,
        b,
        c: c0 - a * x - b * y,
    };
    if plane.slope_deg() > rules.max_slope_deg {
        return Err(Rejection::TooSteep);
    }
    Ok(plane)
}

/// No scan point that is not allowed surface inside the object's prism (footprint grown by
/// the margin, from just below the ground to the top): the object neither intersects the
/// scene nor stands on a surface it may not stand on.
pub fn free_space(
    grid: &SurfaceGrid,
    points: &[Point],
    fp: &Footprint,
    plane: &GroundPlane,
    rules: &PlacementRules,
) -> Result<(), Rejection> {
    let m = rules.free_space_margin_m;
    let reach = hypot(fp.hx, fp.hy) + m;
    let mut hit = false;
    grid.for_each_in_box(
        fp.cx - reach,
        fp.cx + reach,
        fp.cy - reach,
        fp.cy + reach,
        |i| {
            if hit || grid.allowed[i] {
                return;
            }
            let p = points[i];
            let (x, y) = (p[0] as f64, p[1] as f64);
            let (lx, ly) = fp.local(x, y);
            if lx.abs() > fp.hx + m || ly.abs() > fp.hy + m {
                return;
            }
            let h = p[2] as f64 - plane.height(x, y);
            if h >= -GROUND_TOLERANCE_M && h <= fp.height + m {
                hit = true;
            }
        },
    );
    if hit {
        Err(Rejection::Collision)
    } else {
        Ok(())
    }
}

/// Points this far below the fitted plane still count as "under the footprint".
pub const GROUND_TOLERANCE_M: f64 = 0.15;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangles_overlap_by_sat() {
        let a = Footprint {
            cx: 0.0,
            cy: 0.0,
            yaw: 0.0,
            hx: 1.0,
            hy: 1.0,
            height: 1.0,
        };
        let b = Footprint {
            cx: 2.5,
            cy: 0.0,
            yaw: 0.0,
            ..a
        };
        assert!(!a.overlaps(&b, 0.0));
        assert!(a.overlaps(&b, 0.3));
        let c = Footprint {
            cx: 2.3,
            cy: 0.0,
            yaw: std::f64::consts::FRAC_PI_4,
            ..a
        };
        assert!(a.overlaps(&c, 0.0)); // the rotated corner reaches x = 2.3 - sqrt(2) < 1
    }
}
