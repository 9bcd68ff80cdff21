//! The surface grid: every point near the sensor binned into a square 2D grid once per scan,
//! which points and cells are allowed surface, and the cells placement proposes from (§3.1).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::io::{Label, Point};
use crate::manifest::{LabelTable, PlacementRules};

/// Stable counting sort of point indices by a small integer key, reusing its memory:
/// the points with key k are `of(k)`, in ascending index order.
#[derive(Default)]
pub struct Buckets {
    start: Vec<u32>,
    order: Vec<u32>,
}

impl Buckets {
    /// Start counting for `keys` keys.
    pub fn reset(&mut self, keys: usize) {
        self.start.clear();
        self.start.resize(keys + 1, 0);
    }

    #[inline]
    pub fn count(&mut self, key: u32) {
        self.start[key as usize + 1] += 1;
    }

    /// After counting: turn counts into offsets.
    pub fn offsets(&mut self) {
        let mut acc = 0u32;
        for s in &mut self.start {
            acc += *s;
            *s = acc;
        }
        self.order.clear();
        self.order.resize(acc as usize, 0);
    }

    /// After `offsets`, place point `i` (call in descending index order): each key's range is
    /// filled from its end, so the order within a key is ascending.
    #[inline]
    pub fn place(&mut self, key: u32, i: u32) {
        let slot = &mut self.start[key as usize + 1];
        *slot -= 1;
        self.order[*slot as usize] = i;
    }

    /// After every point is placed, `start[k + 1]` holds key k's start: shift back by one.
    pub fn finish(&mut self) {
        let total = self.order.len() as u32;
        self.start.copy_within(1.., 0);
        *self.start.last_mut().expect("reset first") = total;
    }

    #[inline]
    pub fn of(&self, key: usize) -> &[u32] {
        &self.order[self.start[key] as usize..self.start[key + 1] as usize]
    }
}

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
