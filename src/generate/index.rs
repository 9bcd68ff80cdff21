//! Before the stages: index the base scan once, for everything a stage looks up in it: the
//! surface grid (place), the points by azimuth (project, occlude), the intensity statistics
//! (shade) and the highest instance id (label).

use std::cell::Cell;

use crate::intensity::IntensityGrid;
use crate::io::{Label, Point};
use crate::manifest::PlacementRules;

use super::azimuth::{azimuth_bucket, for_each_bucket, rectangle_buckets, AZIMUTH_BUCKETS};
use super::grid::{AllowedSurfaces, Buckets, SurfaceGrid};
use super::shade::ScanIntensity;

/// Scan points by azimuth bucket, so an object looks only at the points in its own sector.
/// Points on the surface grid are found through the grid: which grid cells a bucket's sector
/// crosses depends only on the grid's geometry, so that table is made once per run, and only
/// the points beyond the grid are bucketed per scan.
#[derive(Default)]
pub struct AzimuthIndex {
    /// Grid cells each bucket's sector crosses, for the grid geometry in `geometry`.
    cells_of: Buckets,
    geometry: Option<(f64, f64, usize)>,
    /// Points beyond the grid, by bucket, and their (point, bucket) in ascending point order.
    far_of: Buckets,
    far: Vec<(u32, u16)>,
    /// Grid cells a query has visited (a bucket's cells overlap its neighbours').
    visited: Vec<Cell<u32>>,
    query: Cell<u32>,
}

impl AzimuthIndex {
    fn prepare(&mut self, grid: &SurfaceGrid) {
        let (cell, half, n) = grid.geometry();
        if self.geometry != Some((cell, half, n)) {
            let span = |k: usize| {
                let (x0, y0) = ((k % n) as f64 * cell - half, (k / n) as f64 * cell - half);
                rectangle_buckets(x0, x0 + cell, y0, y0 + cell)
            };
            self.cells_of.reset(AZIMUTH_BUCKETS);
            for k in 0..n * n {
                for_each_bucket(span(k), |b| self.cells_of.count(b as u32));
            }
            self.cells_of.offsets();
            for k in (0..n * n).rev() {
                for_each_bucket(span(k), |b| self.cells_of.place(b as u32, k as u32));
            }
            self.cells_of.finish();
            self.visited = (0..n * n).map(|_| Cell::new(0)).collect();
            self.query.set(0);
            self.geometry = Some((cell, half, n));
        }
        self.far.clear();
        self.far_of.reset(AZIMUTH_BUCKETS);
    }

    /// Record point `i`, beyond the grid, at (x, y).
    #[inline]
    fn count_far(&mut self, i: usize, p: &Point) {
        let b = azimuth_bucket(p[0] as f64, p[1] as f64) as u16;
        self.far.push((i as u32, b));
        self.far_of.count(b as u32);
    }

    fn finish_far(&mut self) {
        self.far_of.offsets();
        for &(i, b) in self.far.iter().rev() {
            self.far_of.place(b as u32, i);
        }
        self.far_of.finish();
    }

    /// Every point in the marked buckets, each once (in no particular order).
    pub fn points_in(
        &self,
        grid: &SurfaceGrid,
        marked: &[bool; AZIMUTH_BUCKETS],
        mut f: impl FnMut(usize),
    ) {
        let mut q = self.query.get().wrapping_add(1);
        if q == 0 {
            // The stamps wrapped: start over.
            self.visited.iter().for_each(|v| v.set(0));
            q = 1;
        }
        self.query.set(q);
        for (b, _) in marked.iter().enumerate().filter(|(_, &m)| m) {
            for &k in self.cells_of.of(b) {
                let v = &self.visited[k as usize];
                if v.get() != q {
                    v.set(q);
                    for &i in grid.points_in_cell(k as usize) {
                        f(i as usize);
                    }
                }
            }
            for &i in self.far_of.of(b) {
                f(i as usize);
            }
        }
    }
}

/// Everything the stages look up in the base scan, rebuilt per scan into the same memory.
#[derive(Default)]
pub struct ScanIndex {
    pub grid: SurfaceGrid,
    azimuth: AzimuthIndex,
    pub intensity: ScanIntensity,
    /// Highest instance id in the scan (inserted objects take the ids above it).
    pub max_instance: u16,
}

impl ScanIndex {
    pub fn rebuild(
        &mut self,
        points: &[Point],
        labels: &[Label],
        surfaces: &AllowedSurfaces,
        rules: &PlacementRules,
    ) {
        self.grid.rebuild(points, labels, surfaces, rules);
        self.azimuth.prepare(&self.grid);
        let (grid, azimuth) = (&self.grid, &mut self.azimuth);
        let (mut sum, mut lo, mut hi) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
        let mut max_instance = 0u16;
        for (i, (p, l)) in points.iter().zip(labels).enumerate() {
            if grid.is_outside(i) {
                azimuth.count_far(i, p);
            }
            let v = p[3] as f64;
            sum += v;
            // Comparisons, not f64::min/max: the input is finite, and these compile to
            // single instructions where min/max need NaN handling.
            if v < lo {
                lo = v;
            }
            if v > hi {
                hi = v;
            }
            max_instance = max_instance.max(l.instance());
        }
        self.intensity = ScanIntensity {
            mean: sum / points.len().max(1) as f64,
            min: lo,
            max: hi,
            grid: IntensityGrid::detect(points.iter().map(|p| p[3])),
        };
        self.max_instance = max_instance;
        azimuth.finish_far();
    }

    /// Every scan point in the marked azimuth buckets, each once.
    pub fn points_in(&self, marked: &[bool; AZIMUTH_BUCKETS], f: impl FnMut(usize)) {
        self.azimuth.points_in(&self.grid, marked, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::Manifest;
    use crate::math::sin_cos;
    use rand::{Rng, SeedableRng};

    #[test]
    fn sector_query_finds_every_point_of_the_marked_buckets_once() {
        let m = Manifest::load("semantickitti-ood").unwrap();
        let surfaces = AllowedSurfaces::new(&m.split("single").unwrap().surfaces, &m.labels);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // Near, far (beyond the grid), on cell boundaries and on the axes.
        let mut points: Vec<Point> = (0..20_000)
            .map(|_| {
                let r = 120.0 * rng.random::<f64>().powi(2);
                let (s, c) = sin_cos(rng.random_range(0.0..std::f64::consts::TAU));
                [(r * c) as f32, (r * s) as f32, -1.5, 0.3]
            })
            .collect();
        points.extend([
            [0.5, 0.0, 0.0, 0.1],
            [-0.5, 0.0, 0.0, 0.1],
            [0.0, -3.0, 0.0, 0.1],
        ]);
        points.extend([
            [10.0, 7.5, 0.0, 0.1],
            [-51.0, 2.0, 0.0, 0.1],
            [0.0, 0.0, 1.0, 0.1],
        ]);
        let labels = vec![Label::new(40, 0); points.len()];
        let mut index = ScanIndex::default();
        index.rebuild(&points, &labels, &surfaces, &m.file.placement);
        for (first, span) in [(0usize, 0usize), (100, 3), (1020, 8), (511, 1), (0, 1023)] {
            let mut marked = [false; AZIMUTH_BUCKETS];
            for k in 0..=span {
                marked[(first + k) % AZIMUTH_BUCKETS] = true;
            }
            let mut seen = vec![0u32; points.len()];
            index.points_in(&marked, |i| seen[i] += 1);
            for (i, p) in points.iter().enumerate() {
                assert!(seen[i] <= 1, "point {i} visited twice");
                if marked[azimuth_bucket(p[0] as f64, p[1] as f64)] {
                    assert_eq!(seen[i], 1, "point {i} {p:?} of a marked bucket missed");
                }
            }
        }
    }

    #[test]
    fn counting_sort_is_stable_and_complete() {
        let keys = [3u32, 0, 3, 1, 0, 3];
        let mut b = Buckets::default();
        b.reset(5);
        for &k in &keys {
            b.count(k);
        }
        b.offsets();
        for (i, &k) in keys.iter().enumerate().rev() {
            b.place(k, i as u32);
        }
        b.finish();
        assert_eq!(b.of(0), &[1, 4]);
        assert_eq!(b.of(1), &[3]);
        assert_eq!(b.of(2), &[] as &[u32]);
        assert_eq!(b.of(3), &[0, 2, 5]);
        assert_eq!(b.of(4), &[] as &[u32]);
    }
}
