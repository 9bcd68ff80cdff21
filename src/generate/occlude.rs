//! Stage "occlude": one z-buffer over the scan and the placed objects' surface samples
//! (§4). Only the cells an object touches are ever examined.

use crate::io::Point;
use crate::manifest::PlacementRules;

use crate::math::hypot;
use crate::rings::SensorPath;

use super::azimuth::{column_buckets, mark_buckets, AZIMUTH_BUCKETS};
use super::project::Projection;
use super::record::Rejection;
use super::sensor_view::PointsBySector;
use super::surface::SurfaceSample;

/// A placed mesh as the z-buffer sees it: its dense surface samples, with the placed vertices
/// and triangles they lie on (for the winning face's normal).
#[derive(Clone, Copy)]
pub struct PlacedSurface<'a> {
    pub samples: &'a [SurfaceSample],
    pub placed: &'a [[f64; 3]],
    pub triangles: &'a [[u32; 3]],
}

/// The object layer of the range image: which object won each cell, at what range, with
/// which surface normal. Scan ranges are filled in lazily, only for touched cells.
pub struct ObjectLayer {
    proj: Projection,
    owner: Vec<u16>,
    range: Vec<f64>,
    normal: Vec<[f64; 3]>,
    scan_min: Vec<f64>,
    /// The scan's returns in each cell (counted with `scan_min`).
    scan_count: Vec<u32>,
    scan_known: Vec<bool>,
    /// Visibility counts the scan's returns in the cells an object wins, not the cells: a scan
    /// stored firing by firing has its objects emit one point per hidden firing (`firing`).
    count_returns: bool,
    /// Where the image is the sensor's view (`sensor_view`), the sensor's path, which puts its
    /// points back in the scan's frame as they are written.
    path: Option<SensorPath>,
    /// Per attempt: best sample per cell, and a stamp to know which cells this attempt touched.
    stamp: Vec<u32>,
    attempt: u32,
    best_range: Vec<f64>,
    best_tri: Vec<u32>,
    touched: Vec<u32>,
    /// Cells each committed object won (some may be stolen later by a nearer object).
    pub cells_of: Vec<Vec<u32>>,
    pub visible: Vec<usize>,
    /// Azimuth buckets any committed object touched.
    marked: Box<[bool; AZIMUTH_BUCKETS]>,
    column_buckets: Vec<(u16, u16)>,
    /// Every cell any attempt touched, so a reset costs only what was used.
    dirty: Vec<u32>,
}

impl ObjectLayer {
    pub fn new(proj: Projection) -> Self {
        let n = proj.h * proj.w;
        ObjectLayer {
            proj,
            owner: vec![0; n],
            range: vec![f64::INFINITY; n],
            normal: vec![[0.0; 3]; n],
            scan_min: vec![f64::INFINITY; n],
            scan_count: vec![0; n],
            scan_known: vec![false; n],
            count_returns: false,
            path: None,
            stamp: vec![0; n],
            attempt: 0,
            best_range: vec![f64::INFINITY; n],
            best_tri: vec![0; n],
            touched: Vec::new(),
            cells_of: Vec::new(),
            visible: Vec::new(),
            marked: Box::new([false; AZIMUTH_BUCKETS]),
            column_buckets: column_buckets(&proj),
            dirty: Vec::new(),
        }
    }

    pub fn fits(&self, proj: &Projection) -> bool {
        self.proj.h == proj.h
            && self.proj.w == proj.w
            && self.proj.cell_angles(0) == proj.cell_angles(0)
    }

    /// Forget every object, touching only the cells that were used; visibility will count
    /// cells, or with `count_returns` the scan's returns in them. With `path` the image is the
    /// sensor's view along it.
    pub fn reset(&mut self, count_returns: bool, path: Option<SensorPath>) {
        for &c in &self.dirty {
            let c = c as usize;
            self.owner[c] = 0;
            self.range[c] = f64::INFINITY;
            self.scan_min[c] = f64::INFINITY;
            self.scan_count[c] = 0;
            self.scan_known[c] = false;
        }
        self.count_returns = count_returns;
        self.path = path;
        self.dirty.clear();
        self.cells_of.clear();
        self.visible.clear();
        self.marked.fill(false);
    }

    /// Try to add an object given its surface samples and placed triangles. On success it
    /// becomes object number `cells_of.len() - 1`; cells it wins from earlier objects are
    /// taken from them (they must keep `min_visible_points` cells). A cell whose re-projected
    /// point would lie past the radius takes no part: it is decided before anything is
    /// counted, so the visible count is exactly the number of points the object emits, and
    /// the scan points of such a cell stay.
    pub fn try_add(
        &mut self,
        surface: &PlacedSurface,
        points: &[Point],
        index: &dyn PointsBySector,
        rules: &PlacementRules,
    ) -> Result<usize, Rejection> {
        let PlacedSurface {
            samples,
            placed,
            triangles,
        } = *surface;
        let min_visible = rules.min_visible_points;
        self.attempt += 1;
        let stamp = self.attempt;
        self.touched.clear();
        let mut marked = Box::new([false; AZIMUTH_BUCKETS]);
        let mut last_column = usize::MAX;
        for s in samples {
            let (c, r) = self.proj.cell(s.p[0], s.p[1], s.p[2]);
            if self.stamp[c] != stamp {
                self.stamp[c] = stamp;
                self.best_range[c] = r;
                self.best_tri[c] = s.tri;
                self.touched.push(c as u32);
                let u = c % self.proj.w;
                if u != last_column {
                    mark_buckets(&mut marked, self.column_buckets[u]);
                    last_column = u;
                }
            } else if r < self.best_range[c] {
                self.best_range[c] = r;
                self.best_tri[c] = s.tri;
            }
        }
        // Scan minimum range for the touched cells not known yet.
        let (proj, scan_min, scan_count, scan_known, st) = (
            &self.proj,
            &mut self.scan_min,
            &mut self.scan_count,
            &mut self.scan_known,
            &self.stamp,
        );
        index.each_in(&marked, &mut |i| {
            let (c, r) = proj.cell_of_point(&points[i]);
            if st[c] == stamp && !scan_known[c] {
                scan_count[c] += 1;
                if r < scan_min[c] {
                    scan_min[c] = r;
                }
            }
        });
        // Seen from the sensor, a point is written up to the sensor's reach farther out.
        let slack = 1e-3 + self.path.map_or(0.0, |p| p.reach_m());
        for &c in &self.touched {
            let c = c as usize;
            self.scan_known[c] = true;
            // The horizontal distance never exceeds the range: only cells at the radius's
            // edge need the exact test (on the float32 point that would be written).
            let r = self.best_range[c];
            if r > rules.radius_m - slack && !self.emits_within(c, r, rules.radius_m) {
                self.best_range[c] = f64::INFINITY; // never nearer than anything: no part
            }
        }
        self.dirty.extend_from_slice(&self.touched);
        // Cells this object would win: strictly nearer than the scan (ties go to the scan,
        // which comes first in index order) and than any earlier object.
        let mut wins = 0usize;
        let mut stolen = vec![0usize; self.cells_of.len()];
        for &c in &self.touched {
            let c = c as usize;
            let r = self.best_range[c];
            if r < self.scan_min[c] && r < self.range[c] {
                let counted = if self.count_returns {
                    self.scan_count[c] as usize
                } else {
                    1
                };
                wins += counted;
                if self.owner[c] != 0 {
                    stolen[self.owner[c] as usize - 1] += counted;
                }
            }
        }
        if wins < min_visible {
            return Err(Rejection::TooFewVisiblePoints);
        }
        if stolen
            .iter()
            .zip(&self.visible)
            .any(|(s, v)| *s > 0 && v - s < min_visible)
        {
            return Err(Rejection::OccludesObject);
        }
        let id = self.cells_of.len();
        let mut cells = Vec::with_capacity(wins);
        for &c in &self.touched {
            let c = c as usize;
            let r = self.best_range[c];
            if r < self.scan_min[c] && r < self.range[c] {
                self.owner[c] = (id + 1) as u16;
                self.range[c] = r;
                self.normal[c] = face_normal(placed, triangles[self.best_tri[c] as usize]);
                cells.push(c as u32);
            }
        }
        for (k, s) in stolen.iter().enumerate() {
            self.visible[k] -= s;
        }
        cells.sort_unstable();
        self.cells_of.push(cells);
        self.visible.push(wins);
        for (m, n) in self.marked.iter_mut().zip(marked.iter()) {
            *m |= *n;
        }
        Ok(id)
    }

    /// Cells object `id` holds at the end, in row-major order, with range and normal.
    pub fn final_cells(&self, id: usize) -> impl Iterator<Item = (usize, f64, [f64; 3])> + '_ {
        self.cells_of[id]
            .iter()
            .map(|&c| c as usize)
            .filter(move |&c| self.owner[c] as usize == id + 1)
            .map(move |c| (c, self.range[c], self.normal[c]))
    }

    /// The scan points that lie in object-won cells (they are behind an object), ascending,
    /// and how many each object removed.
    pub fn occluded_scan_points(
        &self,
        points: &[Point],
        index: &dyn PointsBySector,
    ) -> (Vec<u32>, Vec<usize>) {
        let mut removed = Vec::new();
        let mut per_object = vec![0; self.cells_of.len()];
        index.each_in(&self.marked, &mut |i| {
            let (c, _) = self.proj.cell_of_point(&points[i]);
            if self.owner[c] != 0 {
                removed.push(i as u32);
                per_object[self.owner[c] as usize - 1] += 1;
            }
        });
        removed.sort_unstable();
        (removed, per_object)
    }

    pub fn projection(&self) -> &Projection {
        &self.proj
    }

    /// The sensor's path, where the image is its view.
    pub fn path(&self) -> Option<SensorPath> {
        self.path
    }

    /// The point `cell` emits at `range`, as written (float32, in the scan's frame).
    pub fn emitted_point(&self, cell: usize, range: f64) -> [f32; 3] {
        match self.path {
            None => self.proj.emitted_point(cell, range),
            Some(path) => {
                let p = path.in_scan_frame(self.proj.reproject(cell, range));
                p.map(|x| x as f32)
            }
        }
    }

    /// Whether the point `cell` emits at `range` lies within `radius` horizontally, judged on
    /// the float32 coordinates that are written.
    fn emits_within(&self, cell: usize, range: f64, radius: f64) -> bool {
        let p = self.emitted_point(cell, range);
        hypot(p[0] as f64, p[1] as f64) <= radius
    }

    /// The object whose cell the direction (x, y, z) from the origin falls in, with the cell's
    /// range and normal; None where no object won the cell.
    pub fn hider(&self, x: f64, y: f64, z: f64) -> Option<(usize, f64, [f64; 3])> {
        let (c, _) = self.proj.cell(x, y, z);
        let owner = self.owner[c] as usize;
        (owner != 0).then(|| (owner - 1, self.range[c], self.normal[c]))
    }
}

/// Unit normal of a placed triangle.
pub fn face_normal(placed: &[[f64; 3]], t: [u32; 3]) -> [f64; 3] {
    let [a, b, c] = t.map(|i| placed[i as usize]);
    let n = crate::mesh::triangle_cross(a, b, c);
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if l > 0.0 {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0, 0.0, 1.0]
    }
}
