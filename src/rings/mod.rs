//! The scan's own sensor, estimated from its points (issue: fidelity mode `raycast`): which
//! ring each point belongs to, each ring's beam model and its native azimuth grid.
//!
//! A laser k at elevation θ_k mounted h_k above the sensor origin puts a point at horizontal
//! distance d cos θ − h sin θ and height d sin θ + h cos θ, so seen from the origin at range R
//! its elevation is el = θ_k + asin(h_k / R): near points of one ring look higher than far ones.
//! The range image of §4 assumes h = 0 and evenly spaced rows; real rings are neither.
//!
//! Rings are found by the scan's tag grid where it has one (SemanticPOSS: the cell of every
//! point in its 40 x 1800 image), else by the point order: KITTI stores each ring as one
//! counter-clockwise turn starting straight ahead (a ring starts where the azimuth crosses from
//! negative to non-negative); nuScenes stores one firing of all 32 lasers after the other (point
//! i is laser i mod 32), also after nuscenes2kitti, which drops the ring column but keeps the
//! order. A scan in none of these orders has its rings found by clustering its elevations
//! (`clusters`), checked before they are used.

mod clusters;
mod motion;

pub use motion::{sweep_motion, SensorPath, SweepMotion};

use crate::error::{Error, Result};
use crate::io::Point;
// The estimate shapes the raycast mode's output bytes: the portable functions (§7).
use crate::math::{asin, atan2, hypot, sin_cos};

/// Points nearer than this are not used to fit a ring (the ego vehicle; STU's evaluation starts
/// here too). A ring with too few points beyond it is fitted on all of its points beyond
/// `LAST_RESORT_RANGE_M`.
const MIN_FIT_RANGE_M: f64 = 2.5;
const LAST_RESORT_RANGE_M: f64 = 0.5;
/// A native azimuth step outside this range (degrees) is not a spinning LiDAR's (the finest
/// today's are about 0.1°): such a ring is an error, not a grid of millions of cells.
const MIN_STEP_DEG: f64 = 0.05;
const MAX_STEP_DEG: f64 = 10.0;
/// At most about this many points of a ring are used to fit its model, and its grid's phase.
const FIT_POINTS: usize = 256;

/// One ring's beam model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Ring {
    /// θ_k.
    pub elevation_deg: f64,
    /// h_k.
    pub vertical_offset_m: f64,
    /// The ring's native azimuth step (the median step between consecutive returns).
    pub azimuth_step_deg: f64,
    /// Where the ring's azimuth grid starts: returns are at offset + j step.
    pub azimuth_offset_deg: f64,
    pub points: usize,
    /// Median |el − model| of the ring's fitted points.
    pub median_residual_deg: f64,
}

impl Ring {
    /// The elevation this ring's beam has, seen from the origin, at range `r`.
    pub fn elevation_at(&self, r: f64) -> f64 {
        self.elevation_deg + asin((self.vertical_offset_m / r).clamp(-1.0, 1.0)).to_degrees()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RingSource {
    /// One counter-clockwise turn per ring, in point order (KITTI).
    PointOrder,
    /// One firing of every laser after the other, in laser order (nuScenes sweeps, also after
    /// nuscenes2kitti, which keeps the order and drops the ring column).
    FiringOrder,
    /// The row of each point's cell in the scan's tag grid (SemanticPOSS).
    TagGrid,
    /// Clusters of the points' elevations as lines el = θ + asin(h / R), for points in no
    /// known order (`clusters`).
    ElevationClusters,
}

/// A range-image grid stored beside a scan, as SemanticPOSS's `tag` files are: one byte per
/// cell of a `rows` x columns image, row-major, non-zero where the cell holds a point; the
/// scan's points are the set cells' points, in that order (its loaders do `proj[tags] = points`).
#[derive(Debug, Clone, Copy)]
pub struct TagGrid<'a> {
    pub cells: &'a [u8],
    pub rows: usize,
}

impl TagGrid<'_> {
    /// Whether the grid describes a scan of `points` points; what is wrong if not.
    pub fn check(&self, points: usize) -> std::result::Result<(), String> {
        if self.rows == 0 || self.cells.is_empty() || !self.cells.len().is_multiple_of(self.rows) {
            return Err(format!(
                "{} bytes are not a grid of {} rows",
                self.cells.len(),
                self.rows
            ));
        }
        let set = self.cells.iter().filter(|&&c| c != 0).count();
        if set != points {
            return Err(format!(
                "the tag grid marks {set} cells, the scan has {points} points"
            ));
        }
        Ok(())
    }

    /// Each point's row.
    fn rows_of_points(&self) -> Vec<usize> {
        let columns = self.cells.len() / self.rows;
        (self.cells.iter().enumerate())
            .filter(|(_, &c)| c != 0)
            .map(|(i, _)| i / columns)
            .collect()
    }
}

/// The sensor a scan was taken with, as far as its points tell.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SensorEstimate {
    /// Top to bottom.
    pub rings: Vec<Ring>,
    /// Each point's ring (an index into `rings`).
    #[serde(skip)]
    pub ring_of: Vec<u16>,
    pub source: RingSource,
}

fn elevation_deg(p: &Point) -> f64 {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    atan2(z, hypot(x, y)).to_degrees()
}

/// Whether a real point is among those object points are compared with: 4-50 m away.
pub(crate) fn compared(p: &Point) -> bool {
    (4.0..=50.0).contains(&range_m(p))
}

/// A point's distance from the origin, m.
fn range_m(p: &Point) -> f64 {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    (x * x + y * y + z * z).sqrt()
}

fn azimuth_deg(p: &Point) -> f64 {
    atan2(p[1] as f64, p[0] as f64).to_degrees()
}

/// Whether a point lies at least `MIN_FIT_RANGE_M` away (no square root).
fn beyond_fit_range(p: &Point) -> bool {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    x * x + y * y + z * z >= MIN_FIT_RANGE_M * MIN_FIT_RANGE_M
}

/// How far round a turn a point is, counter-clockwise from straight ahead, without
/// trigonometry: the "diamond angle" in [0, 4), a quarter turn per unit, monotonic in the
/// azimuth though not proportional to it (20° is 0.18-0.36 units).
pub(crate) fn turn_progress(p: &Point) -> f64 {
    let (x, y) = (p[0] as f64, p[1] as f64);
    if x == 0.0 && y == 0.0 {
        return 0.0;
    }
    match (x >= 0.0, y >= 0.0) {
        (true, true) => y / (x + y),
        (false, true) => 1.0 - x / (y - x),
        (false, false) => 2.0 - y / (-x - y),
        (true, false) => 3.0 + x / (x - y),
    }
}

/// A new turn starts where the progress falls back by more than this (about 20-30°). Within a
/// turn of a real KITTI scan it falls back by at most 7° (motion compensation moves near points).
const TURN_FALLBACK: f64 = 0.3;

/// The upper median (the element at len / 2 in sorted order).
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Estimate the sensor of a scan read from disk, with its tag file (SemanticPOSS: a grid of
/// `rows` rows, the manifest sensor's beams) when it has one. A tag file that cannot be read or
/// does not describe the scan is an error naming it; so are rings found by clustering
/// elevations that are not `rows` many.
pub fn estimate_scan(
    points: &[Point],
    tag: Option<&std::path::Path>,
    rows: usize,
) -> Result<SensorEstimate> {
    let Some(path) = tag else {
        let est = estimate(points)?;
        // Clusters are a guess that the sensor's beam count can confirm.
        if est.source == RingSource::ElevationClusters && est.rings.len() != rows {
            return Err(Error::usage(format!(
                "the points are in no known ring order, and clustering their elevations found \
                 {} rings where the sensor has {rows}",
                est.rings.len()
            )));
        }
        return Ok(est);
    };
    let cells = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let grid = TagGrid {
        cells: &cells,
        rows,
    };
    grid.check(points.len())
        .map_err(|m| Error::invalid(path, m))?;
    estimate_with(points, Some(grid))
}

/// Estimate the sensor of one scan from its points.
pub fn estimate(points: &[Point]) -> Result<SensorEstimate> {
    estimate_with(points, None)
}

/// Estimate the sensor of one scan, with its tag grid when it has one.
pub fn estimate_with(points: &[Point], grid: Option<TagGrid>) -> Result<SensorEstimate> {
    if points.len() < 1000 {
        return Err(Error::usage(format!(
            "{} points are too few to estimate the sensor's rings",
            points.len()
        )));
    }
    let (ring_of, source) = if let Some(grid) = grid {
        grid.check(points.len()).map_err(Error::usage)?;
        (rings_by_grid_rows(points, &grid), RingSource::TagGrid)
    } else if let Some(r) = rings_by_point_order(points) {
        (r, RingSource::PointOrder)
    } else if let Some(r) = rings_by_firing_order(points) {
        (r, RingSource::FiringOrder)
    } else {
        let r = clusters::rings_by_elevation(points).map_err(|why| {
            Error::usage(format!(
                "the points are neither ring by ring (KITTI) nor firing by firing (nuScenes), \
                 and the scan has no tag grid (SemanticPOSS); {why}: the rings cannot be \
                 recovered"
            ))
        })?;
        (r, RingSource::ElevationClusters)
    };
    estimate_on_rings(points, ring_of, source)
}

/// The sensor of a scan whose points' rings are known (`ring_of`, found from `source`): each
/// ring's model and azimuth grid. Used again on a scan's points seen from where a moving sensor
/// was (`SweepMotion::seen_from_sensor`), with the rings found on the points as stored.
pub fn estimate_on_rings(
    points: &[Point],
    ring_of: Vec<u16>,
    source: RingSource,
) -> Result<SensorEstimate> {
    let n = ring_of.iter().map(|&r| r as usize + 1).max().unwrap_or(0);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, &r) in ring_of.iter().enumerate() {
        members[r as usize].push(i);
    }
    if source == RingSource::ElevationClusters {
        // The azimuth grid reads a ring's returns in azimuth order, which every stored order
        // but this one already is.
        for m in &mut members {
            let az: Vec<f64> = m.iter().map(|&i| azimuth_deg(&points[i])).collect();
            let mut order: Vec<usize> = (0..m.len()).collect();
            order.sort_by(|&a, &b| az[a].total_cmp(&az[b]).then(m[a].cmp(&m[b])));
            *m = order.into_iter().map(|k| m[k]).collect();
        }
    }
    let mut rings = Vec::with_capacity(n);
    for (m, fit) in members.iter().zip(fit_rings(points, &members)) {
        let Some(Fit {
            theta, h, residual, ..
        }) = fit
        else {
            return Err(Error::usage(format!(
                "a ring of {} points has too few points beyond {LAST_RESORT_RANGE_M} m to fit",
                m.len()
            )));
        };
        let (step, offset) = azimuth_grid(points, m);
        if !(MIN_STEP_DEG..=MAX_STEP_DEG).contains(&step) {
            return Err(Error::usage(format!(
                "ring {} of {} points has an azimuth step of {step}°, outside the \
                 {MIN_STEP_DEG}-{MAX_STEP_DEG}° of a spinning LiDAR's",
                rings.len(),
                m.len()
            )));
        }
        rings.push(Ring {
            elevation_deg: theta,
            vertical_offset_m: h,
            azimuth_step_deg: step,
            azimuth_offset_deg: offset,
            points: m.len(),
            median_residual_deg: residual,
        });
    }
    Ok(SensorEstimate {
        rings,
        ring_of,
        source,
    })
}

/// Rings as turns in point order: a ring starts where the azimuth, counted counter-clockwise
/// from straight ahead, falls back (a full ring from just below a turn to just above 0; a
/// sparse one, an upper ring that sees only a building in front, from wherever its last return
/// was). None when the order does not look like that (too few turns, or their elevations not
/// descending ring after ring, nine steps in ten).
fn rings_by_point_order(points: &[Point]) -> Option<Vec<u16>> {
    let mut ring_of = Vec::with_capacity(points.len());
    let mut ring = 0u16;
    let mut starts = vec![0usize];
    ring_of.push(0);
    for (i, w) in points.windows(2).enumerate() {
        let (prev, p) = (&w[0], &w[1]);
        if turn_progress(p) < turn_progress(prev) - TURN_FALLBACK {
            ring = ring.checked_add(1)?;
            starts.push(i + 1);
        }
        ring_of.push(ring);
    }
    let turns = starts.len();
    if !(16..=256).contains(&turns) {
        return None;
    }
    starts.push(points.len());
    let medians: Vec<f64> = starts
        .windows(2)
        .map(|w| {
            // Every eighth point says enough about a turn's elevation.
            let mut far: Vec<f64> = (w[0]..w[1])
                .step_by(8)
                .filter(|&i| beyond_fit_range(&points[i]))
                .map(|i| elevation_deg(&points[i]))
                .collect();
            median(&mut far).unwrap_or(f64::NAN)
        })
        .collect();
    // (A turn without a point beyond the fit range has no say.) Nine in ten steps down: two
    // lasers a tenth of a degree apart with different offsets can swap medians.
    let known: Vec<f64> = medians.into_iter().filter(|m| m.is_finite()).collect();
    let down = known.windows(2).filter(|m| m[1] < m[0]).count();
    let descending = known.len() >= turns / 2 && 10 * down >= 9 * (known.len() - 1);
    descending.then_some(ring_of)
}

/// Rings as positions within a firing: with P lasers fired one after the other at each
/// azimuth, point i is laser i mod P, and the elevation repeats with period P. Points without a
/// return (nuScenes keeps them, at the origin) are left out of the test. The rings are numbered
/// top to bottom by their median elevation.
fn rings_by_firing_order(points: &[Point]) -> Option<Vec<u16>> {
    let el: Vec<Option<f64>> = points
        .iter()
        .map(|p| beyond_fit_range(p).then(|| elevation_deg(p)))
        .collect();
    let spread = |lag: usize| -> f64 {
        let mut d: Vec<f64> = el
            .iter()
            .zip(&el[lag..])
            .filter_map(|(a, b)| Some((a.as_ref()? - b.as_ref()?).abs()))
            .collect();
        median(&mut d).unwrap_or(f64::INFINITY)
    };
    let neighbour = spread(1);
    let period = (16..=128)
        .filter(|&p| points.len().is_multiple_of(p))
        .find(|&p| spread(p) < 0.1 && neighbour > 0.5)?;
    let group_of: Vec<usize> = (0..points.len()).map(|i| i % period).collect();
    Some(rank_by_median_elevation(points, &group_of, period))
}

/// Rings as the rows of the tag grid that hold points, numbered top to bottom by their median
/// elevation (whichever way the grid's rows run).
fn rings_by_grid_rows(points: &[Point], grid: &TagGrid) -> Vec<u16> {
    let rows = grid.rows_of_points();
    rank_by_median_elevation(points, &rows, grid.rows)
}

/// Ring numbers for points grouped as `group_of` (groups 0..groups), top to bottom by each
/// group's median elevation beyond the fit range (of every fourth of its points); groups
/// without points get no number.
fn rank_by_median_elevation(points: &[Point], group_of: &[usize], groups: usize) -> Vec<u16> {
    let mut el: Vec<Vec<f64>> = vec![Vec::new(); groups];
    let mut seen = vec![0usize; groups];
    for (p, &g) in points.iter().zip(group_of) {
        seen[g] += 1;
        if (seen[g] - 1).is_multiple_of(4) && beyond_fit_range(p) {
            el[g].push(elevation_deg(p));
        }
    }
    let any: Vec<bool> = seen.iter().map(|&n| n > 0).collect();
    let mut medians: Vec<(f64, usize)> = (0..groups)
        .filter(|&g| any[g])
        .map(|g| (median(&mut el[g]).unwrap_or(f64::NEG_INFINITY), g))
        .collect();
    medians.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut rank = vec![0u16; groups];
    for (r, (_, g)) in medians.iter().enumerate() {
        rank[*g] = r as u16;
    }
    group_of.iter().map(|&g| rank[g]).collect()
}

/// Each ring's model (`members`: its points). A ring whose points all lie at about one range
/// (the lowest ones, on flat ground: there el and 1 / R are tied by the ground itself) cannot
/// tell θ from h: it takes the median h of the (up to three) nearest rings, in ring order,
/// that can, and only θ is fitted. Nearest, not all: a Velodyne's lasers sit in blocks at
/// different heights (the HDL-64E's upper block about 0.21 m up, its lower one 0.10-0.16 m),
/// and the rings that cannot tell h are the lowest of the lower block. An h off by 9 cm puts
/// such a ring's beam half a ring spacing off at 4.6 m when it is fitted on ground 8 m away.
fn fit_rings(points: &[Point], members: &[Vec<usize>]) -> Vec<Option<Fit>> {
    let fits: Vec<Option<Fit>> = members.iter().map(|m| fit_ring(points, m, None)).collect();
    let conditioned: Vec<(usize, f64)> = (fits.iter().enumerate())
        .filter_map(|(k, f)| f.as_ref().filter(|f| f.conditioned).map(|f| (k, f.h)))
        .collect();
    (members.iter().zip(fits).enumerate())
        .map(|(k, (m, fit))| match fit {
            Some(f) if f.conditioned => Some(f),
            _ => fit_ring(points, m, Some(nearest_offset(&conditioned, k))),
        })
        .collect()
}

/// The median h of the (up to three) rings of `conditioned` (ring, h) nearest ring `k` in ring
/// order, nearer index first on ties; 0 when no ring tells its h.
fn nearest_offset(conditioned: &[(usize, f64)], k: usize) -> f64 {
    let mut by_distance: Vec<(usize, usize, f64)> = conditioned
        .iter()
        .map(|&(j, h)| (j.abs_diff(k), j, h))
        .collect();
    by_distance.sort_by_key(|&(d, j, _)| (d, j));
    let mut hs: Vec<f64> = by_distance.iter().take(3).map(|&(_, _, h)| h).collect();
    median(&mut hs).unwrap_or(0.0)
}

/// A ring's fitted beam model.
struct Fit {
    theta: f64,
    h: f64,
    /// Median |residual|, degrees.
    residual: f64,
    /// Whether the ring's points tell h: its standard error under 1 cm, and h where a laser
    /// can be (-5 to 50 cm; on flat ground el ≈ -H / R, and a ring that sees only the ground
    /// fits the mounting height H instead).
    conditioned: bool,
}

/// θ and h of one ring: least squares of el = θ + asin(h x), x = 1 / R, solved as the linear
/// fit el = θ + h x' with x' = asin(h x) / h for the previous h (a fixed point: the first pass
/// takes asin(h x) = h x), trimmed at 3 robust sigmas each pass. With `fixed_h`, only θ.
fn fit_ring(points: &[Point], members: &[usize], fixed_h: Option<f64>) -> Option<Fit> {
    // A long ring is fitted on an even subsample of it: its model has two parameters.
    let stride = members.len().div_ceil(FIT_POINTS).max(1);
    let sample_beyond = |min_r: f64| -> Vec<(f64, f64)> {
        members
            .iter()
            .step_by(stride)
            .map(|&i| (&points[i], range_m(&points[i])))
            .filter(|(_, r)| *r >= min_r)
            .map(|(p, r)| (1.0 / r, elevation_deg(p).to_radians()))
            .collect()
    };
    let mut sample = sample_beyond(MIN_FIT_RANGE_M);
    if sample.len() < 10 {
        sample = sample_beyond(LAST_RESORT_RANGE_M);
    }
    let model = |(theta, h): (f64, f64), x: f64| theta + asin((h * x).clamp(-1.0, 1.0));
    let mut fit: (f64, f64) = (0.0, fixed_h.unwrap_or(0.0));
    let mut conditioned = false;
    // Per sample: x' for the current h, then the residual for the new fit (one asin each).
    let (mut xs, mut res) = (
        Vec::with_capacity(sample.len()),
        Vec::with_capacity(sample.len()),
    );
    for _ in 0..6 {
        if sample.len() < 10 {
            return None;
        }
        let h_prev = fit.1;
        xs.clear();
        xs.extend(sample.iter().map(|(x, _)| {
            if h_prev.abs() > 1e-9 {
                asin((h_prev * x).clamp(-1.0, 1.0)) / h_prev
            } else {
                *x
            }
        }));
        let n = sample.len() as f64;
        let (mx, my) =
            (xs.iter().zip(&sample)).fold((0.0, 0.0), |(a, b), (x, (_, y))| (a + x / n, b + y / n));
        let (mut sxx, mut sxy) = (0.0, 0.0);
        for (x, (_, y)) in xs.iter().zip(&sample) {
            sxx += (x - mx) * (x - mx);
            sxy += (x - mx) * (y - my);
        }
        let h = match fixed_h {
            Some(h) => h,
            None if sxx > 0.0 => sxy / sxx,
            None => 0.0,
        };
        fit = (my - h * mx, h);
        res.clear();
        res.extend(sample.iter().map(|(x, y)| y - model(fit, *x)));
        let sigma = (res.iter().map(|r| r * r).sum::<f64>() / (n - 2.0).max(1.0)).sqrt();
        conditioned = fixed_h.is_none()
            && sxx > 0.0
            && sigma / sxx.sqrt() < 0.01
            && (-0.05..=0.5).contains(&h);
        let mut abs: Vec<f64> = res.iter().map(|r| r.abs()).collect();
        let mad = median(&mut abs).unwrap_or(0.0);
        let cut = (3.0 * 1.4826 * mad).max(0.002f64.to_radians());
        let before = sample.len();
        let mut k = 0;
        sample.retain(|_| {
            k += 1;
            res[k - 1].abs() <= cut
        });
        // Converged: nothing trimmed and h where it was.
        if sample.len() == before && (h - h_prev).abs() < 1e-12 {
            break;
        }
    }
    let mut res: Vec<f64> = sample
        .iter()
        .map(|(x, y)| (y - model(fit, *x)).abs().to_degrees())
        .collect();
    Some(Fit {
        theta: fit.0.to_degrees(),
        h: fit.1,
        residual: median(&mut res)?,
        conditioned,
    })
}

/// The ring's azimuth step and the grid's offset, from `FIT_POINTS` returns spread over the ring
/// and the next return after each (every ring order stores a ring's returns by azimuth): the
/// step is the median gap to the next (a dropout makes a multiple of it), the offset the
/// circular mean of the spread returns' phase within a step.
fn azimuth_grid(points: &[Point], members: &[usize]) -> (f64, f64) {
    let stride = members.len().div_ceil(FIT_POINTS).max(1);
    let gap = |a: f64, b: f64| {
        let d = (b - a).abs();
        d.min(360.0 - d)
    };
    let (mut starts, mut gaps) = (Vec::new(), Vec::new());
    for k in (0..members.len()).step_by(stride) {
        let a = azimuth_deg(&points[members[k]]);
        starts.push(a);
        // The next return at another azimuth (a repeated point is no step), a few on at most.
        if let Some(d) = (members[k + 1..].iter().take(4))
            .map(|&i| gap(a, azimuth_deg(&points[i])))
            .find(|d| *d > 1e-6)
        {
            gaps.push(d);
        }
    }
    let step = median(&mut gaps).unwrap_or(360.0);
    let (mut s, mut c) = (0.0, 0.0);
    for a in &starts {
        let turns = a / step;
        let (ps, pc) = sin_cos((turns - turns.floor()) * std::f64::consts::TAU);
        s += ps;
        c += pc;
    }
    let offset = atan2(s, c).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * step;
    (step, offset)
}

impl SensorEstimate {
    /// |el − model| of a point to the nearest ring model, in degrees: how far off the beams
    /// of this sensor the point lies.
    pub fn residual_deg(&self, p: &Point) -> f64 {
        let (el, r) = (elevation_deg(p), range_m(p));
        self.rings
            .iter()
            .map(|ring| (el - ring.elevation_at(r)).abs())
            .fold(f64::INFINITY, f64::min)
    }
}

/// How well inserted points follow the beams of the scan they were put into: the two numbers
/// the `raycast` fidelity mode is judged by.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BeamFidelity {
    /// Median ring residual of the scan's own points 4-50 m away, degrees.
    pub real_residual_deg: f64,
    /// Median ring residual of the inserted points, degrees.
    pub object_residual_deg: f64,
    /// Median over (object, ring) pairs of ≥ 5 points: the object's points per degree of
    /// azimuth on that ring over the base scan's on the same ring and interval.
    pub density_ratio: Option<f64>,
    pub object_points: usize,
}

impl SensorEstimate {
    /// The ring whose model at the point's range is nearest its elevation.
    pub fn nearest_ring(&self, p: &Point) -> usize {
        let (el, r) = (elevation_deg(p), range_m(p));
        let mut best = (f64::INFINITY, 0);
        for (k, ring) in self.rings.iter().enumerate() {
            let d = (el - ring.elevation_at(r)).abs();
            if d < best.0 {
                best = (d, k);
            }
        }
        best.1
    }

    /// Measure inserted points (`objects`, one slice per object) against this estimate of the
    /// base scan `base` it was made from; `real` are the scan points kept around them.
    pub fn fidelity(&self, base: &[Point], real: &[Point], objects: &[&[Point]]) -> BeamFidelity {
        let mut real_res = self.real_residuals_deg(real);
        let mut obj_res: Vec<f64> = objects
            .iter()
            .flat_map(|o| o.iter())
            .map(|p| self.residual_deg(p))
            .collect();
        let object_points = obj_res.len();
        let mut ratios = self.density_ratios(base, objects);
        BeamFidelity {
            real_residual_deg: median(&mut real_res).unwrap_or(f64::NAN),
            object_residual_deg: median(&mut obj_res).unwrap_or(f64::NAN),
            density_ratio: median(&mut ratios),
            object_points,
        }
    }

    /// Ring residuals of the real points 4-50 m away (the ones objects are compared with).
    pub fn real_residuals_deg(&self, real: &[Point]) -> Vec<f64> {
        real.iter()
            .filter(|p| compared(p))
            .map(|p| self.residual_deg(p))
            .collect()
    }

    /// Per (object, ring) pair of ≥ 5 points: the object's points per degree of azimuth on
    /// that ring over the base scan's on the same ring and interval.
    pub fn density_ratios(&self, base: &[Point], objects: &[&[Point]]) -> Vec<f64> {
        let mut ratios = Vec::new();
        for o in objects {
            let mut by_ring: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
            for p in o.iter() {
                by_ring
                    .entry(self.nearest_ring(p))
                    .or_default()
                    .push(azimuth_deg(p));
            }
            for (k, mut az) in by_ring {
                if az.len() < 5 {
                    continue;
                }
                az.sort_by(f64::total_cmp);
                // The object's interval on the ring, the short way round the ±180° seam.
                let (lo, hi, wraps) = match az.windows(2).map(|w| w[1] - w[0]).enumerate().fold(
                    (0usize, 0.0f64),
                    |best, (i, gap)| if gap > best.1 { (i, gap) } else { best },
                ) {
                    (i, gap) if gap > 180.0 => (az[i + 1], az[i] + 360.0, true),
                    _ => (az[0], az[az.len() - 1], false),
                };
                if hi <= lo {
                    continue;
                }
                // Half a step beyond the outer points on both sides: the object's n points and
                // the base's at the same grid positions fall inside, whatever the rounding of
                // the end ones.
                let pad = 0.5 * self.rings[k].azimuth_step_deg;
                let (lo, hi) = (lo - pad, hi + pad);
                let inside = |a: f64| {
                    let a = if wraps && a < lo { a + 360.0 } else { a };
                    a >= lo && a < hi
                };
                let base_count = self
                    .ring_of
                    .iter()
                    .zip(base)
                    .filter(|(r, p)| **r as usize == k && inside(azimuth_deg(p)))
                    .count();
                if base_count > 0 {
                    ratios.push(az.len() as f64 / base_count as f64);
                }
            }
        }
        ratios
    }
}

#[cfg(test)]
mod offset_tests {
    use super::nearest_offset;

    #[test]
    fn a_ring_that_cannot_tell_its_offset_takes_its_neighbours_block() {
        // Upper block 0.21 m (rings 0-3), lower block 0.11-0.12 m (rings 4-6), rings 7-9 on
        // flat ground: they take the lower block's, not the median of all.
        let c = [
            (0, 0.21),
            (1, 0.21),
            (2, 0.21),
            (3, 0.21),
            (4, 0.12),
            (5, 0.11),
            (6, 0.115),
        ];
        assert_eq!(nearest_offset(&c, 8), 0.115);
        assert_eq!(nearest_offset(&c, 9), 0.115);
        // Between two blocks: the three nearest, the lower index first on ties.
        assert_eq!(nearest_offset(&[(0, 0.2), (4, 0.1), (8, 0.3)], 2), 0.2);
        assert_eq!(nearest_offset(&[], 2), 0.0);
    }
}
