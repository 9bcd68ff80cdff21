//! Stage "occlude" of the `raycast` mode: the scan's native grid and its object layer.
//!
//! The grid comes from the scan's own sensor (`rings::estimate`): one cell per ring and
//! azimuth step, each real point in the cell of its ring nearest its azimuth. A cell whose beam
//! can reach a placed object casts one ray, from its laser's offset origin along its beam,
//! against the object's mesh; the hit is the object's point there. Where the cell holds a real
//! return, the ray goes from the laser through it (the beam that fired there went through that
//! point); elsewhere along the ring's model beam. A ring that fired half a step after the last
//! has two returns in a cell, two firings: where the cell's ray hits, a second goes through its
//! other return (half a step or more from the first, near the beam), and returns from the object
//! too if that lies in front of it. Occlusion is §4's, per native cell: a real point of the cell
//! nearer than the hit blocks it, the real points behind the hit are removed, and a cell without
//! a hit keeps its points untouched.

use parry3d::math::{Isometry, Point as PPoint, Vector};
use parry3d::query::{Ray, RayCast};

use crate::io::Point;
use crate::manifest::PlacementRules;
use crate::math::{asin, atan2, hypot, sin_cos};
use crate::rings::{RingSource, SensorEstimate, SweepMotion};

use super::azimuth::{mark_buckets, rectangle_buckets, AZIMUTH_BUCKETS};
use super::beams::{ObjectBeams, PlacedMesh};
use super::firing::{is_no_return, no_return_azimuth};
use super::index::ScanIndex;
use super::order::StoredRings;
use super::place::Pose;
use super::record::Rejection;
use super::shade::BeamHit;

/// Longest ray cast (m): past every object a placement can hold (50 m radius, and its height).
const MAX_RAY_M: f64 = 200.0;
/// A cell's ray goes through its nearest real return only if that return lies within this of
/// the ring's model beam (deg); farther off, the model's beam is cast. The return is the
/// ring's own (by the file's order), and the ring's static model can be a degree off it: near
/// the sweep's cut, behind the car, a motion-compensated near return is seen from up to 0.4 m
/// away (SemanticKITTI). Only a return past a few ring spacings is taken for an outlier.
const MAX_RETURN_OFF_BEAM_DEG: f64 = 3.0;

/// One ring's beams: elevation θ, vertical offset h, and the azimuth grid offset + j step for
/// j in `first .. first + count`, within atan2's range.
#[derive(Debug, Clone, Copy)]
struct RingBeams {
    sin_el: f64,
    cos_el: f64,
    /// Height of the cone's apex: z = d tan θ + h / cos θ at horizontal distance d.
    tan_el: f64,
    apex: f64,
    h: f64,
    step: f64,
    offset: f64,
    first: i64,
    count: usize,
    /// The ring's first cell in the grid's numbering.
    base: usize,
}

impl RingBeams {
    /// The ring's cell nearest azimuth `az` (radians, within atan2's range).
    fn cell(&self, az: f64) -> usize {
        let j = ((az - self.offset) / self.step).round() as i64;
        let j = j.clamp(self.first, self.first + self.count as i64 - 1);
        self.base + (j - self.first) as usize
    }

    /// The beam of the ring's j-th step: its origin (the laser, h off the sensor origin,
    /// perpendicular to the beam) and unit direction.
    fn beam(&self, j: i64) -> ([f64; 3], [f64; 3]) {
        let (sa, ca) = sin_cos(self.offset + j as f64 * self.step);
        let (se, ce, h) = (self.sin_el, self.cos_el, self.h);
        ([-h * se * ca, -h * se * sa, h * ce], [ce * ca, ce * sa, se])
    }

    /// Distance from the laser of a point in the plane of its own azimuth: the laser sits at
    /// (−h sin θ, h cos θ) in (horizontal, vertical) coordinates of that plane.
    fn distance(&self, horizontal: f64, z: f64) -> f64 {
        let (dx, dz) = (horizontal + self.h * self.sin_el, z - self.h * self.cos_el);
        (dx * dx + dz * dz).sqrt()
    }

    /// Steps j whose azimuth lies within [lo, hi] (radians, lo ≤ hi, both within atan2's
    /// range).
    fn steps_within(&self, lo: f64, hi: f64) -> std::ops::RangeInclusive<i64> {
        let last = self.first + self.count as i64 - 1;
        let a = (((lo - self.offset) / self.step).ceil() as i64).max(self.first);
        let b = (((hi - self.offset) / self.step).floor() as i64).min(last);
        a..=b
    }
}

/// The scan's native grid: its rings' beams, cell by cell.
#[derive(Debug, Clone, Default)]
pub struct NativeGrid {
    rings: Vec<RingBeams>,
    cells: usize,
}

impl NativeGrid {
    pub fn new(sensor: &SensorEstimate) -> Self {
        let pi = std::f64::consts::PI;
        let mut base = 0;
        let rings = sensor
            .rings
            .iter()
            .map(|r| {
                let (sin_el, cos_el) = sin_cos(r.elevation_deg.to_radians());
                let step = r.azimuth_step_deg.to_radians();
                let offset = r.azimuth_offset_deg.to_radians();
                // Azimuths offset + j step in [-π, π).
                let first = ((-pi - offset) / step).ceil() as i64;
                let mut last = ((pi - offset) / step).floor() as i64;
                if offset + last as f64 * step >= pi {
                    last -= 1;
                }
                let count = (last - first + 1).max(1) as usize;
                let ring = RingBeams {
                    sin_el,
                    cos_el,
                    tan_el: sin_el / cos_el,
                    apex: r.vertical_offset_m / cos_el,
                    h: r.vertical_offset_m,
                    step,
                    offset,
                    first,
                    count,
                    base,
                };
                base += count;
                ring
            })
            .collect();
        NativeGrid { rings, cells: base }
    }

    pub fn cells(&self) -> usize {
        self.cells
    }

    /// The cell of a point of ring `ring`, and its distance from the ring's laser; None for a
    /// point at the origin (nuScenes keeps the beams without a return there).
    pub fn cell_of(&self, ring: usize, p: &Point) -> Option<(usize, f64)> {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        if is_no_return(p) {
            return None;
        }
        let r = &self.rings[ring];
        Some((r.cell(atan2(y, x)), r.distance((x * x + y * y).sqrt(), z)))
    }
}

/// The object layer over the native grid: which object won each cell, with its hit. Mirrors
/// `occlude::ObjectLayer`, cell by native cell. Real points are put in their cells lazily, only
/// in the azimuth sectors objects are tried in.
#[derive(Default)]
pub struct NativeLayer {
    grid: NativeGrid,
    ring_of: Vec<u16>,
    source: Option<RingSource>,
    /// Per point: its cell, `NO_CELL` (at the origin) or `NOT_YET` (not looked at).
    cell_of_point: Vec<u32>,
    /// Per cell: the nearest real point's distance from the laser, over the points looked at
    /// (all of a cell's points once any proposal's sector covered it), and which point it is.
    scan_min: Vec<f64>,
    scan_nearest: Vec<u32>,
    /// Per cell: the second nearest real point, and its distance: a ring that fired half a
    /// step after the last has two returns in a cell, two firings.
    scan_second_min: Vec<f64>,
    scan_second: Vec<u32>,
    /// Per cell: how many of the scan's points (returns, and in a firing-order scan its
    /// no-return slots) are in it, saturating, and the last of them.
    slots: Vec<u8>,
    slot: Vec<u32>,
    /// A scan stored firing by firing (nuScenes): its period, the number of lasers. Each of its
    /// points is one laser's slot in one firing, an object point takes the slot of the one
    /// point of its cell, and only cells of exactly one slot are cast (so the file keeps its
    /// period and order).
    firing_period: Option<usize>,
    /// Azimuth buckets of the committed objects' sectors.
    marked: Vec<bool>,
    owner: Vec<u16>,
    hit: Vec<Hit>,
    /// Per cell, while an object owns it: the hit of the ray through the cell's second return.
    second_hit: Vec<Option<Hit>>,
    /// Cells each committed object won (some may be stolen later by a nearer object).
    cells_of: Vec<Vec<u32>>,
    visible: Vec<usize>,
    /// This attempt's hits, one per cell, in ring-major cell order, each with the hit through
    /// the cell's second return, if any.
    trial: Vec<(u32, Hit, Option<Hit>)>,
    /// `raycast-moving`: the sweep's motion; rays start where the sensor was at their firing.
    motion: Option<SweepMotion>,
    /// `raycast-moving`: the scan's points as the sensor saw them (`seen_from_sensor`).
    seen: Vec<Point>,
}

const NO_CELL: u32 = u32::MAX;
const NOT_YET: u32 = u32::MAX - 1;

/// One ray's hit: distance from the laser, the written point, the beam direction and the face
/// normal.
#[derive(Debug, Clone, Copy, Default)]
struct Hit {
    range: f64,
    point: [f32; 3],
    direction: [f64; 3],
    normal: [f64; 3],
}

impl NativeLayer {
    /// Make the layer the scan's, for a moving sensor: the rings refitted on the points as the
    /// sensor saw them (its still models would be bent by the motion), every point put in its
    /// cell at once (seen from the sensor, a near point's azimuth moves by degrees, past the
    /// sectors the lazy placement reads), rays cast from where the sensor was.
    pub fn prepare_moving(
        &mut self,
        sensor: SensorEstimate,
        motion: SweepMotion,
        points: &[Point],
    ) -> crate::Result<()> {
        let mut seen = std::mem::take(&mut self.seen);
        seen.clear();
        seen.extend(points.iter().map(|p| motion.seen_from_sensor(p)));
        let still = crate::rings::estimate_on_rings(&seen, sensor.ring_of, sensor.source)?;
        self.prepare_grid(still);
        self.marked.fill(true);
        for i in 0..seen.len() {
            self.place_point(i, &seen);
        }
        self.seen = seen;
        self.motion = Some(motion);
        Ok(())
    }

    /// Make the layer the scan's: its grid and rings; no return is in a cell yet (a
    /// firing-order scan's no-return slots are, at once: they sit at the origin, in no
    /// azimuth sector).
    pub fn prepare(&mut self, sensor: SensorEstimate, points: &[Point]) {
        self.prepare_grid(sensor);
        if self.firing_period.is_some() {
            for i in 0..points.len() {
                if is_no_return(&points[i]) {
                    self.place_point(i, points);
                }
            }
        }
    }

    fn prepare_grid(&mut self, sensor: SensorEstimate) {
        self.motion = None;
        self.grid = NativeGrid::new(&sensor);
        let n = self.grid.cells();
        self.scan_min.clear();
        self.scan_min.resize(n, f64::INFINITY);
        self.scan_nearest.clear();
        self.scan_nearest.resize(n, NO_CELL);
        self.scan_second_min.clear();
        self.scan_second_min.resize(n, f64::INFINITY);
        self.scan_second.clear();
        self.scan_second.resize(n, NO_CELL);
        self.slots.clear();
        self.slots.resize(n, 0);
        self.slot.clear();
        self.slot.resize(n, NO_CELL);
        self.owner.clear();
        self.owner.resize(n, 0);
        // A cell's hit is only read while an object owns it: stale ones need no clearing.
        if self.hit.len() < n {
            self.hit.resize(n, Hit::default());
            self.second_hit.resize(n, None);
        }
        self.cells_of.clear();
        self.visible.clear();
        self.cell_of_point.clear();
        self.cell_of_point.resize(sensor.ring_of.len(), NOT_YET);
        self.ring_of = sensor.ring_of;
        self.source = Some(sensor.source);
        self.firing_period =
            (sensor.source == RingSource::FiringOrder).then_some(self.grid.rings.len());
        self.marked.clear();
        self.marked.resize(AZIMUTH_BUCKETS, false);
    }

    /// Put every real point of the marked sector in its cell (those not looked at yet).
    fn place_points(
        &mut self,
        marked: &[bool; AZIMUTH_BUCKETS],
        points: &[Point],
        index: &ScanIndex,
    ) {
        index.points_in(marked, |i| self.place_point(i, points));
    }

    /// Put real point `i` in its cell, unless it was already.
    fn place_point(&mut self, i: usize, points: &[Point]) {
        if self.cell_of_point[i] != NOT_YET {
            return;
        }
        let ring = self.ring_of[i] as usize;
        self.cell_of_point[i] = match self.grid.cell_of(ring, &points[i]) {
            Some((c, r)) => {
                if r < self.scan_min[c] {
                    self.scan_second_min[c] = self.scan_min[c];
                    self.scan_second[c] = self.scan_nearest[c];
                    self.scan_min[c] = r;
                    self.scan_nearest[c] = i as u32;
                } else if r < self.scan_second_min[c] {
                    self.scan_second_min[c] = r;
                    self.scan_second[c] = i as u32;
                }
                self.take_slot(c, i);
                c as u32
            }
            // A firing-order scan's no-return slot: in its laser's cell at its firing's
            // azimuth (the laser's returns of the firings around it), blocking nothing.
            None => match self.no_return_azimuth(i, points) {
                Some(az) => {
                    let c = self.grid.rings[ring].cell(az);
                    self.take_slot(c, i);
                    c as u32
                }
                None => NO_CELL,
            },
        };
    }

    fn take_slot(&mut self, c: usize, i: usize) {
        self.slots[c] = self.slots[c].saturating_add(1);
        self.slot[c] = i as u32;
    }

    /// Where a firing-order scan's no-return point `i` would have been: the azimuth of the
    /// same laser's nearest return in the firings before or after (up to 4 firings away).
    fn no_return_azimuth(&self, i: usize, points: &[Point]) -> Option<f64> {
        no_return_azimuth(points, self.firing_period?, i)
    }

    /// Try to add a placed object: cast the rays of every cell that can reach it. On success it
    /// becomes object number `id`; cells it wins from earlier objects are taken from them (they
    /// must keep `min_visible_points` cells). A hit whose written point lies past the radius
    /// takes no part, so the visible count is the number of cells the object emits from (a cell
    /// its ring fired twice in emits two points).
    pub fn try_add(
        &mut self,
        object: &PlacedMesh,
        points: &[Point],
        index: &ScanIndex,
        rules: &PlacementRules,
    ) -> Result<usize, Rejection> {
        // A moving sensor sees the object from up to `reach` off the origin.
        let reach = self.motion.as_ref().map_or(0.0, SweepMotion::reach_m);
        let Some(bounds) = Bounds::of(object.placed, reach) else {
            return Err(Rejection::TooFewVisiblePoints);
        };
        let mut marked = [false; AZIMUTH_BUCKETS];
        mark_buckets(&mut marked, bounds.sector);
        // The real points of the object's sector (one azimuth bucket of slack each side: more
        // than half a native step) are all in their cells before any is compared; a moving
        // sensor's were all placed at once.
        if self.motion.is_none() {
            self.place_points(&marked, points, index);
        }
        self.cast_rays(object, &bounds, points, rules.radius_m);
        // Cells this object would win: strictly nearer than the scan (ties go to the scan)
        // and than any earlier object.
        let mut wins = 0usize;
        let mut stolen = vec![0usize; self.cells_of.len()];
        for (c, hit, _) in &self.trial {
            let c = *c as usize;
            if hit.range < self.scan_min[c] && (self.owner[c] == 0 || hit.range < self.hit[c].range)
            {
                wins += 1;
                if self.owner[c] != 0 {
                    stolen[self.owner[c] as usize - 1] += 1;
                }
            }
        }
        if wins < rules.min_visible_points {
            return Err(Rejection::TooFewVisiblePoints);
        }
        if stolen
            .iter()
            .zip(&self.visible)
            .any(|(s, v)| *s > 0 && v - s < rules.min_visible_points)
        {
            return Err(Rejection::OccludesObject);
        }
        let id = self.cells_of.len();
        let mut cells = Vec::with_capacity(wins);
        for (c, hit, second) in &self.trial {
            let c = *c as usize;
            if hit.range < self.scan_min[c] && (self.owner[c] == 0 || hit.range < self.hit[c].range)
            {
                self.owner[c] = (id + 1) as u16;
                self.hit[c] = *hit;
                self.second_hit[c] = *second;
                cells.push(c as u32);
            }
        }
        for (k, s) in stolen.iter().enumerate() {
            self.visible[k] -= s;
        }
        self.cells_of.push(cells);
        self.visible.push(wins);
        for (m, n) in self.marked.iter_mut().zip(marked) {
            *m |= n;
        }
        Ok(id)
    }

    /// One ray per cell whose beam can reach the object's bounding volume (through the cell's
    /// nearest real return, `points` as stored, when it has one near the beam); the hits within
    /// the radius go to `trial`.
    fn cast_rays(&mut self, object: &PlacedMesh, bounds: &Bounds, points: &[Point], radius: f64) {
        self.trial.clear();
        let Some(mesh) = object.mesh.ray_mesh() else {
            return;
        };
        let to_model = ModelFrame::new(object.pose);
        let min_cos = MAX_RETURN_OFF_BEAM_DEG.to_radians().cos();
        // A ray through a return leaves the model's cone by up to the same angle.
        let slack = bounds.d_max * MAX_RETURN_OFF_BEAM_DEG.to_radians().tan();
        for ring in &self.grid.rings {
            // The ring's cone over the object's horizontal distances, against its heights.
            let (za, zb) = (
                bounds.d_min * ring.tan_el + ring.apex,
                bounds.d_max * ring.tan_el + ring.apex,
            );
            if za.max(zb) + slack < bounds.z_min || za.min(zb) - slack > bounds.z_max {
                continue;
            }
            for &(lo, hi) in bounds.azimuths.iter().flatten() {
                // Half a step of slack each side: a cell's return, up to half a step off its
                // centre, may lie on the object while the centre does not (its points are
                // placed: the sector has a bucket of slack, more than a step).
                for j in ring.steps_within(lo - 0.5 * ring.step, hi + 0.5 * ring.step) {
                    let (mut o, d) = ring.beam(j);
                    if let Some(m) = &self.motion {
                        let at = m.position_at(ring.offset + j as f64 * ring.step);
                        o[0] += at[0];
                        o[1] += at[1];
                    }
                    let cell = ring.base + (j - ring.first) as usize;
                    // A firing-order scan fires once per slot: a cell of no slot has no beam,
                    // a cell of two would emit one point for two slots.
                    if self.firing_period.is_some() && self.slots[cell] != 1 {
                        continue;
                    }
                    let hit_along = |d: [f64; 3]| {
                        let (range, normal) = to_model.cast(mesh, o, d)?;
                        let p = [0, 1, 2].map(|k| (o[k] + range * d[k]) as f32);
                        (hypot(p[0] as f64, p[1] as f64) <= radius).then_some(Hit {
                            range,
                            point: p,
                            direction: d,
                            normal,
                        })
                    };
                    let through = |i: u32| {
                        (i != NO_CELL)
                            .then(|| through_return(&points[i as usize], o, d, min_cos))
                            .flatten()
                    };
                    let nearest = self.scan_nearest[cell];
                    let Some(hit) = hit_along(through(nearest).unwrap_or(d)) else {
                        continue;
                    };
                    // A ring that fired half a step after the last has two returns in the
                    // cell: the second firing's ray goes through the other one, and returns
                    // from the object if that lies in front of it (a firing-order scan's slots
                    // fire once).
                    let other = self.scan_second[cell];
                    let second = (self.firing_period.is_none()
                        && other != NO_CELL
                        && two_firings_apart(points, nearest, other, ring.step))
                    .then(|| through(other))
                    .flatten()
                    .and_then(hit_along)
                    .filter(|h| h.range < self.scan_second_min[cell]);
                    self.trial.push((cell as u32, hit, second));
                }
            }
        }
    }

    /// The rings of the scan as its file stores them.
    pub fn stored_rings(&self) -> StoredRings<'_> {
        StoredRings {
            ring_of: &self.ring_of,
            source: self.source.expect("prepared"),
        }
    }

    /// Object `id`'s cells at the end, ascending.
    fn final_cells(&self, id: usize) -> impl Iterator<Item = u32> + '_ {
        let mut cells: Vec<u32> = self.cells_of[id]
            .iter()
            .copied()
            .filter(|&c| self.owner[c as usize] as usize == id + 1)
            .collect();
        cells.sort_unstable();
        cells.into_iter()
    }

    /// The points object `id` emits at the end, in cell order, with what shading needs, their
    /// rings and (firing order) the slots they take.
    pub fn object_beams(&self, id: usize) -> ObjectBeams {
        let rings = &self.grid.rings;
        let ring_of = |c: u32| (rings.partition_point(|r| r.base <= c as usize) - 1) as u16;
        // Each cell's point, then the second firing's where its ring fired twice in it.
        let cells: Vec<(u32, &Hit)> = (self.final_cells(id))
            .flat_map(|c| {
                let second = self.second_hit[c as usize].as_ref();
                std::iter::once((c, &self.hit[c as usize])).chain(second.map(|h| (c, h)))
            })
            .collect();
        let (xyz, hits) = (cells.iter())
            .map(|&(_, h)| {
                let beam = BeamHit {
                    direction: h.direction,
                    range: h.range,
                    normal: h.normal,
                };
                (h.point, beam)
            })
            .unzip();
        ObjectBeams {
            xyz,
            hits,
            rings: cells.iter().map(|&(c, _)| ring_of(c)).collect(),
            replaces: self
                .firing_period
                .map(|_| cells.iter().map(|&(c, _)| self.slot[c as usize]).collect()),
            on_scan_firings: Vec::new(),
        }
    }

    /// Whether the object that won cell `c` hides the cell's real point `i`: the return its
    /// ray went through (or, far off the beam, the cell's nearest), one return seen twice with
    /// it, or the return of the ring's second firing in the cell where that firing's ray hit
    /// the object in front of it too. A second firing whose ray missed the object, or met it
    /// behind its return, keeps its return, as does a firing no ray was cast for: removed,
    /// they left the ring a hole of one firing where the object emits nothing (135 of the
    /// 62,525 returns removed at 240 real KITTI scans, `raycast-moving --sensor-effects scan`).
    fn hides(&self, c: usize, i: u32, points: &[Point]) -> bool {
        let nearest = self.scan_nearest[c];
        let step = self.grid.rings[self.ring_of[i as usize] as usize].step;
        i == nearest
            || !two_firings_apart(points, nearest, i, step)
            || (i == self.scan_second[c] && self.second_hit[c].is_some())
    }

    /// The real points object-won cells hide (`hides`), ascending, and how many each object
    /// removed; in a firing-order scan also the no-return slots objects took (the beam now
    /// returns from the object).
    pub fn occluded_scan_points(
        &self,
        index: &ScanIndex,
        points: &[Point],
    ) -> (Vec<u32>, Vec<usize>) {
        let mut removed = Vec::new();
        let mut per_object = vec![0; self.cells_of.len()];
        let marked: &[bool; AZIMUTH_BUCKETS] = self.marked.as_slice().try_into().expect("sized");
        index.points_in(marked, |i| {
            let c = self.cell_of_point[i];
            if c < NOT_YET
                && self.owner[c as usize] != 0
                && !is_no_return(&points[i])
                && self.hides(c as usize, i as u32, points)
            {
                removed.push(i as u32);
                per_object[self.owner[c as usize] as usize - 1] += 1;
            }
        });
        if self.firing_period.is_some() {
            for (id, count) in per_object.iter_mut().enumerate() {
                for c in self.final_cells(id) {
                    let i = self.slot[c as usize];
                    if is_no_return(&points[i as usize]) {
                        removed.push(i);
                        *count += 1;
                    }
                }
            }
        }
        removed.sort_unstable();
        (removed, per_object)
    }
}

/// The unit direction from the laser at `o` through return `p`, when it lies within the angle
/// of `min_cos` of the beam `d` (the return is the beam's); None otherwise.
fn through_return(p: &Point, o: [f64; 3], d: [f64; 3], min_cos: f64) -> Option<[f64; 3]> {
    let v = [p[0] as f64 - o[0], p[1] as f64 - o[1], p[2] as f64 - o[2]];
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (l > 0.0 && (v[0] * d[0] + v[1] * d[1] + v[2] * d[2]) >= min_cos * l)
        .then(|| [v[0] / l, v[1] / l, v[2] / l])
}

/// Whether returns `a` and `b` of one cell lie a quarter of a `step` (radians) or more apart in
/// azimuth: two firings, not one return seen twice.
fn two_firings_apart(points: &[Point], a: u32, b: u32, step: f64) -> bool {
    let az = |i: u32| atan2(points[i as usize][1] as f64, points[i as usize][0] as f64);
    let d = (az(a) - az(b)).abs();
    d.min(std::f64::consts::TAU - d) >= 0.25 * step
}

/// What bounds the cells that can reach a placed object: its azimuth interval (split in two
/// where it crosses the ±π seam), horizontal distances and heights; and the azimuth buckets its
/// xy bounding box covers, as `mark_buckets` takes them.
struct Bounds {
    azimuths: [Option<(f64, f64)>; 2],
    sector: (u16, u16),
    d_min: f64,
    d_max: f64,
    z_min: f64,
    z_max: f64,
}

impl Bounds {
    /// The bounds of the placed mesh's vertices `placed`, seen from anywhere within `reach`
    /// (m) of the origin horizontally.
    fn of(placed: &[[f64; 3]], reach: f64) -> Option<Bounds> {
        let pi = std::f64::consts::PI;
        let first = placed.first()?;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in placed {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        // The points of a triangle lie within its corners' azimuths (seen from above, the
        // origin outside it), measured around one corner's to stay off the seam.
        let centre = atan2(first[1], first[0]);
        let (mut a_lo, mut a_hi) = (0.0f64, 0.0f64);
        let mut d_max = 0.0f64;
        for v in placed {
            let mut a = atan2(v[1], v[0]) - centre;
            if a > pi {
                a -= std::f64::consts::TAU;
            } else if a < -pi {
                a += std::f64::consts::TAU;
            }
            a_lo = a_lo.min(a);
            a_hi = a_hi.max(a);
            d_max = d_max.max(hypot(v[0], v[1]));
        }
        // Nearest point of the xy box to the sensor.
        let nx = 0.0f64.clamp(lo[0], hi[0]);
        let ny = 0.0f64.clamp(lo[1], hi[1]);
        let mut d_min = hypot(nx, ny);
        if reach > 0.0 {
            // Seen from up to `reach` off the origin, a point d away moves by up to
            // asin(reach / d) in azimuth and `reach` in distance.
            let widen = if d_min > reach {
                asin(reach / d_min)
            } else {
                pi
            };
            (a_lo, a_hi) = (a_lo - widen, a_hi + widen);
            (d_min, d_max) = ((d_min - reach).max(0.0), d_max + reach);
        }
        let azimuths = if a_hi - a_lo >= pi || d_min == 0.0 {
            [Some((-pi, pi)), None] // around the sensor: every step
        } else {
            let (lo, hi) = (centre + a_lo, centre + a_hi);
            if lo < -pi {
                [Some((lo + std::f64::consts::TAU, pi)), Some((-pi, hi))]
            } else if hi >= pi {
                [Some((lo, pi)), Some((-pi, hi - std::f64::consts::TAU))]
            } else {
                [Some((lo, hi)), None]
            }
        };
        Some(Bounds {
            azimuths,
            sector: rectangle_buckets(lo[0], hi[0], lo[1], hi[1]),
            d_min,
            d_max,
            z_min: lo[2],
            z_max: hi[2],
        })
    }
}

/// The placed object's frame: a world ray is cast in model coordinates (the mesh's BVH is
/// built once per model), the world point is the pose applied to the model's, q = R s m + t.
pub(super) struct ModelFrame {
    sin_yaw: f64,
    cos_yaw: f64,
    scale: f64,
    t: [f64; 3],
}

impl ModelFrame {
    pub(super) fn new(pose: &Pose) -> Self {
        let (s, c) = sin_cos(pose.yaw);
        ModelFrame {
            sin_yaw: s,
            cos_yaw: c,
            scale: pose.scale,
            t: [pose.x, pose.y, pose.z],
        }
    }

    /// Range (m) and unit world normal of the first hit of the world ray (o, d), d unit.
    pub(super) fn cast(
        &self,
        mesh: &parry3d::shape::TriMesh,
        o: [f64; 3],
        d: [f64; 3],
    ) -> Option<(f64, [f64; 3])> {
        let (s, c, k) = (self.sin_yaw, self.cos_yaw, 1.0 / self.scale);
        // R⁻¹ rotates by −yaw.
        let inv = |v: [f64; 3]| [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]];
        let mo = inv([o[0] - self.t[0], o[1] - self.t[1], o[2] - self.t[2]]).map(|x| x * k);
        let md = inv(d);
        let ray = Ray::new(
            PPoint::new(mo[0] as f32, mo[1] as f32, mo[2] as f32),
            Vector::new(md[0] as f32, md[1] as f32, md[2] as f32),
        );
        let hit = mesh.cast_ray_and_get_normal(
            &Isometry::identity(),
            &ray,
            (MAX_RAY_M * k) as f32,
            false,
        )?;
        let n = [
            hit.normal.x as f64,
            hit.normal.y as f64,
            hit.normal.z as f64,
        ];
        let n = [c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let normal = if l > 0.0 {
            [n[0] / l, n[1] / l, n[2] / l]
        } else {
            [0.0, 0.0, 1.0]
        };
        Some((hit.time_of_impact as f64 * self.scale, normal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rings::{Ring, RingSource};

    fn ring(elevation_deg: f64, h: f64, step_deg: f64, offset_deg: f64) -> Ring {
        Ring {
            elevation_deg,
            vertical_offset_m: h,
            azimuth_step_deg: step_deg,
            azimuth_offset_deg: offset_deg,
            points: 0,
            median_residual_deg: 0.0,
        }
    }

    fn grid(rings: Vec<Ring>) -> NativeGrid {
        NativeGrid::new(&SensorEstimate {
            rings,
            ring_of: vec![],
            source: RingSource::PointOrder,
        })
    }

    #[test]
    fn the_grid_covers_each_turn_once_within_atan2s_range() {
        // 0.2° from an offset of 0.05°: azimuths 0.05 + 0.2 j in [-180, 180).
        let g = grid(vec![ring(-5.0, 0.2, 0.2, 0.05), ring(-6.0, 0.2, 0.25, 0.0)]);
        let (a, b) = (&g.rings[0], &g.rings[1]);
        assert_eq!(a.count, 1800);
        assert_eq!(b.count, 1440);
        assert_eq!(b.base, 1800);
        assert_eq!(g.cells(), 3240);
        let az = |r: &RingBeams, j: i64| (r.offset + j as f64 * r.step).to_degrees();
        assert!(az(a, a.first) >= -180.0 && az(a, a.first) - 0.2 < -180.0);
        let last = a.first + a.count as i64 - 1;
        assert!(az(a, last) < 180.0 && az(a, last) + 0.2 >= 180.0);
        // A point's cell is the nearest step; the ends clamp.
        for j in [a.first, 0, 17, last] {
            let c = a.cell((az(a, j) + 0.07).to_radians());
            assert_eq!(c, (j - a.first) as usize);
        }
        assert_eq!(a.cell(std::f64::consts::PI), a.count - 1);
        assert_eq!(b.cell(0.0), b.base + (0 - b.first) as usize);
        // Steps within an interval: both ends included when on the grid.
        let steps = a.steps_within(0.05f64.to_radians(), 1.05f64.to_radians());
        assert_eq!(steps, 0..=5);
    }

    #[test]
    fn a_beam_starts_at_its_laser_and_its_points_follow_the_ring_model() {
        let r = grid(vec![ring(-8.0, 0.2, 0.2, 0.0)]).rings[0];
        let (o, d) = r.beam(450); // azimuth 90°
        let (se, ce) = sin_cos((-8.0f64).to_radians());
        assert!((o[0]).abs() < 1e-12 && (o[1] + 0.2 * se).abs() < 1e-12);
        assert!((o[2] - 0.2 * ce).abs() < 1e-12);
        assert!((d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - 1.0).abs() < 1e-12);
        // Seen from the origin, a point t along the beam has el = θ + asin(h / R).
        for t in [3.0, 10.0, 40.0] {
            let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
            let rr = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let el = (p[2] / (p[0] * p[0] + p[1] * p[1]).sqrt())
                .atan()
                .to_degrees();
            let model = -8.0 + (0.2 / rr).asin().to_degrees();
            assert!((el - model).abs() < 1e-9, "t {t}: {el} against {model}");
            // Its distance from the laser is t, and the cone test's height matches.
            let horizontal = (p[0] * p[0] + p[1] * p[1]).sqrt();
            assert!((r.distance(horizontal, p[2]) - t).abs() < 1e-9);
            assert!((horizontal * r.tan_el + r.apex - p[2]).abs() < 1e-9);
        }
    }

    #[test]
    fn bounds_split_at_the_seam_and_cover_the_sensor_when_around_it() {
        let pi = std::f64::consts::PI;
        // A box straddling the negative x axis: two intervals, ending at ±π.
        let behind = [[-10.0, -1.0, 0.0], [-10.0, 1.0, 0.0], [-12.0, 1.0, 1.0]];
        let b = Bounds::of(&behind, 0.0).unwrap();
        let [Some((lo1, hi1)), Some((lo2, hi2))] = b.azimuths else {
            panic!("{:?}", b.azimuths)
        };
        assert!(lo1 > 0.0 && (hi1 - pi).abs() < 1e-12);
        assert!((lo2 + pi).abs() < 1e-12 && hi2 < 0.0);
        assert!((b.d_min - 10.0).abs() < 1e-12 && b.z_max == 1.0);
        // In front: one interval.
        let ahead = [[10.0, -1.0, 0.0], [10.0, 1.0, 0.0]];
        let b = Bounds::of(&ahead, 0.0).unwrap();
        assert!(b.azimuths[1].is_none());
        let (lo, hi) = b.azimuths[0].unwrap();
        assert!((lo + 0.1f64.atan()).abs() < 1e-12 && (hi - 0.1f64.atan()).abs() < 1e-12);
        // Around the sensor: every step.
        let around = [[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]];
        assert_eq!(
            Bounds::of(&around, 0.0).unwrap().azimuths[0],
            Some((-pi, pi))
        );
    }
}
