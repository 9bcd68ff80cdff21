//! Stage "place": where an object may stand (PROTOCOL.md section 3).
//!
//! A 2D grid over the scan indexes every point near the sensor once per scan; proposals are
//! uniform over the *area* of occupied allowed-surface cells, and every check touches only the
//! cells under the object.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::io::{Label, Point};
use crate::manifest::{LabelTable, PlacementRules};
use crate::math::{atan, hypot, sin_cos};

use super::index::Buckets;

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

pub use super::record::Rejection;

/// Every point near the sensor binned into a square grid, plus which points are allowed surface.
/// Built by `ScanIndex` into memory reused from scan to scan.
#[derive(Default)]
pub struct SurfaceGrid {
    cell: f64,
    half: f64,
    n: usize,
    /// Point indices by grid cell.
    points_of: Buckets,
    pub allowed: Vec<bool>,
    /// Cells holding allowed-surface points, with centres inside the proposal annulus.
    candidates: Vec<u32>,
    /// Each point's cell (`OUTSIDE` beyond the grid), and which cells hold allowed surface.
    cells: Vec<u32>,
    has_allowed: Vec<bool>,
    /// Cells whose centres lie in the proposal annulus (depends on the rules only).
    annulus: Vec<u32>,
    annulus_rules: Option<(f64, f64, f64)>,
}

const OUTSIDE: u32 = u32::MAX;

/// Which semantic ids an object may stand on: the split's surfaces, and ids of the same
/// learning class (lane marking is road). Built once per run.
pub struct AllowedSurfaces(Box<[bool]>);

impl AllowedSurfaces {
    pub fn new(surfaces: &[u16], table: &LabelTable) -> Self {
        let learning: Vec<usize> = surfaces
            .iter()
            .map(|&s| table.learning(s))
            .filter(|&l| l != 0)
            .collect();
        let mut allowed = vec![false; 1 << 16].into_boxed_slice();
        for l in &table.labels {
            if l.learning != 0 && learning.contains(&l.learning) {
                allowed[l.id as usize] = true;
            }
        }
        for &s in surfaces {
            allowed[s as usize] = true;
        }
        AllowedSurfaces(allowed)
    }

    #[inline]
    pub fn contains(&self, label: Label) -> bool {
        self.0[label.semantic() as usize]
    }
}

impl SurfaceGrid {
    /// Index a scan, reusing this grid's memory: each point's cell, the points of each cell,
    /// which cells hold allowed surface, and the proposal candidates.
    pub fn rebuild(
        &mut self,
        points: &[Point],
        labels: &[Label],
        surfaces: &AllowedSurfaces,
        rules: &PlacementRules,
    ) {
        let cell = rules.grid_cell_m;
        let half = rules.radius_m + 2.0 * cell;
        let n = (2.0 * half / cell).ceil() as usize;
        (self.cell, self.half, self.n) = (cell, half, n);
        let key = (cell, rules.min_range_m, rules.radius_m);
        if self.annulus_rules != Some(key) {
            self.annulus = (0..n * n)
                .filter(|&k| {
                    let (cx, cy) = (
                        ((k % n) as f64 + 0.5) * cell - half,
                        ((k / n) as f64 + 0.5) * cell - half,
                    );
                    let r2 = cx * cx + cy * cy;
                    r2 >= rules.min_range_m * rules.min_range_m
                        && r2 <= rules.radius_m * rules.radius_m
                })
                .map(|k| k as u32)
                .collect();
            self.annulus_rules = Some(key);
        }
        self.allowed.clear();
        self.allowed
            .extend(labels.iter().map(|&l| surfaces.contains(l)));
        let (inv, lim) = (1.0 / cell, n as f64);
        self.cells.resize(points.len(), 0);
        // Branch-free over two slices, so the loop vectorises: clamp in floating point (by
        // comparison; the input is finite), then convert.
        for (c, p) in self.cells.iter_mut().zip(points) {
            let (x, y) = (p[0] as f64 + half, p[1] as f64 + half);
            let clamp = |v: f64| {
                let v = if v > -1.0 { v } else { -1.0 };
                if v < lim {
                    v
                } else {
                    lim
                }
            };
            let (fx, fy) = (clamp(x * inv), clamp(y * inv));
            let inside = (x >= 0.0) & (y >= 0.0) & (fx < lim) & (fy < lim);
            // SAFETY: fx and fy are in [-1, n] (a NaN would also have been mapped to a bound:
            // every comparison with it is false), so they fit an i32; truncation is the floor
            // on [0, n). (A plain `as` adds saturation checks, half the loop's cost.)
            let (i, j) = unsafe { (fx.to_int_unchecked::<i32>(), fy.to_int_unchecked::<i32>()) };
            *c = if inside {
                j as u32 * n as u32 + i as u32
            } else {
                OUTSIDE
            };
        }
        self.points_of.reset(n * n);
        for &k in &self.cells {
            if k != OUTSIDE {
                self.points_of.count(k);
            }
        }
        self.points_of.offsets();
        for (i, &k) in self.cells.iter().enumerate().rev() {
            if k != OUTSIDE {
                self.points_of.place(k, i as u32);
            }
        }
        self.points_of.finish();
        self.has_allowed.clear();
        self.has_allowed.resize(n * n, false);
        for (&k, &a) in self.cells.iter().zip(&self.allowed) {
            if a && k != OUTSIDE {
                self.has_allowed[k as usize] = true;
            }
        }
        let has_allowed = &self.has_allowed;
        self.candidates.clear();
        self.candidates.extend(
            self.annulus
                .iter()
                .copied()
                .filter(|&k| has_allowed[k as usize]),
        );
    }

    /// Whether point `i` of the indexed scan lies beyond the grid.
    #[inline]
    pub fn is_outside(&self, i: usize) -> bool {
        self.cells[i] == OUTSIDE
    }

    /// (cell size, half width, cells per side): cell (i, j) covers
    /// [i * cell - half, (i + 1) * cell - half) x [j * cell - half, (j + 1) * cell - half).
    pub fn geometry(&self) -> (f64, f64, usize) {
        (self.cell, self.half, self.n)
    }

    #[inline]
    pub fn points_in_cell(&self, k: usize) -> &[u32] {
        self.points_of.of(k)
    }

    pub fn candidate_cells(&self) -> usize {
        self.candidates.len()
    }

    /// A position uniform over the area of the candidate cells.
    pub fn propose(&self, rng: &mut ChaCha8Rng) -> Option<(f64, f64)> {
        if self.candidates.is_empty() {
            return None;
        }
        let k = self.candidates[rng.random_range(0..self.candidates.len())] as usize;
        let (fx, fy): (f64, f64) = (rng.random(), rng.random());
        Some((
            ((k % self.n) as f64 + fx) * self.cell - self.half,
            ((k / self.n) as f64 + fy) * self.cell - self.half,
        ))
    }

    /// Indices of points whose grid cell intersects the axis-aligned box [x0, x1] x [y0, y1].
    pub fn for_each_in_box(&self, x0: f64, x1: f64, y0: f64, y1: f64, mut f: impl FnMut(usize)) {
        let to = |v: f64| (((v + self.half) / self.cell).floor().max(0.0) as usize).min(self.n - 1);
        let (i0, i1, j0, j1) = (to(x0), to(x1), to(y0), to(y1));
        for j in j0..=j1 {
            for i in i0..=i1 {
                for &p in self.points_of.of(j * self.n + i) {
                    f(p as usize);
                }
            }
        }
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
