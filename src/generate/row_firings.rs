//! The range image's object rows fired as the scan's rings fire (`--sensor-effects`, §5b "half
//! steps"): the paper's image emits one point per cell, at the centre of its even W columns; a
//! real ring fires at its own native step and now and then half a step after the last (a phase
//! shift of its firings). With effects, an object's cells are walked ring by ring (each cell's
//! ring is the one whose beam lies nearest it) from a random phase, one firing a native step after the last, or half a step
//! with the ring's own chance (`effects::HalfSteps`, never two in a row); a firing whose
//! azimuth falls in one of the object's cells returns from it, on the cell's surface (the plane
//! through its point with its normal), so a cell may return twice or not at all, as the
//! sensor's firings fall.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::effects::HalfSteps;
use crate::math::{hypot, sin_cos};
use crate::rings::SensorEstimate;

use super::project::Projection;
use super::shade::BeamHit;

/// One return of an object fired along its ring: the point as written and what shading needs.
pub struct RowFiring {
    pub xyz: [f32; 3],
    pub hit: BeamHit,
    /// The ring that fired it.
    pub ring: usize,
}

/// A firing at most this far (relative) from its cell's range along the cell's plane keeps
/// the plane's range; farther (a plane seen edge-on) it takes the cell's.
const PLANE_RANGE_TOLERANCE: f64 = 0.05;

/// Every return of one object's final `cells` (cell, range, normal), ring by ring, columns in
/// image order, each ring from one phase draw and one draw a firing; returns past `radius_m`
/// (horizontally, as written) are not emitted.
pub fn fire_rows(
    proj: &Projection,
    cells: &[(usize, f64, [f64; 3])],
    sensor: &SensorEstimate,
    half_steps: &HalfSteps,
    radius_m: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<RowFiring> {
    let w = proj.w as i64;
    // Each cell with its ring (the one whose beam lies nearest the cell's point) and how far
    // that beam is from the cell's row: the image's rows are not the rings, and where two rows
    // fall to one ring, the ring fires once an azimuth, into the row its beam crosses.
    let mut by_ring: Vec<(usize, i64, f64, usize, f64, [f64; 3])> = (cells.iter())
        .map(|&(c, r, n)| {
            let p = proj.reproject(c, r);
            let ring = sensor.nearest_ring(&[p[0] as f32, p[1] as f32, p[2] as f32, 0.0]);
            let el = proj.cell_angles(c).0.to_degrees();
            let off = (el - sensor.rings[ring].elevation_at(r)).abs();
            (ring, (c % proj.w) as i64, off, c, r, n)
        })
        .collect();
    by_ring.sort_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
    by_ring.dedup_by(|b, a| (a.0, a.1) == (b.0, b.1));
    let column_deg = 360.0 / proj.w as f64;
    let mut out = Vec::new();
    for turn in by_ring.chunk_by_mut(|a, b| a.0 == b.0) {
        // An object across the image's seam (straight behind) is walked as one run.
        if turn[turn.len() - 1].1 - turn[0].1 > w / 2 {
            for c in turn.iter_mut().filter(|c| c.1 < w / 2) {
                c.1 += w;
            }
            turn.sort_by_key(|c| c.1);
        }
        let ring = turn[0].0;
        let (u0, u1) = (turn[0].1, turn[turn.len() - 1].1);
        let step = match sensor.rings[ring].azimuth_step_deg / column_deg {
            s if s.is_finite() && s > 0.05 => s,
            _ => 1.0,
        };
        let p_half = half_steps.after_whole_step(ring);
        // Columns are [u, u + 1) in the image's coordinate; the first firing at a uniform
        // phase before the turn's first cell.
        let mut x = u0 as f64 - rng.random::<f64>() * step;
        let (mut after_half, mut next) = (false, 0);
        while x < (u1 + 1) as f64 {
            let u = x.floor() as i64;
            while next < turn.len() && turn[next].1 < u {
                next += 1;
            }
            if let Some(&(_, _, _, cell, range, normal)) = turn.get(next).filter(|c| c.1 == u) {
                if let Some(f) = fire(proj, cell, x, range, normal, radius_m, ring) {
                    out.push(f);
                }
            }
            let half = !after_half && rng.random::<f64>() < p_half;
            after_half = half;
            x += if half { 0.5 * step } else { step };
        }
    }
    out
}

/// The return of `ring`'s firing at image coordinate `x` (columns) in `cell`: along its beam,
/// on the plane through the cell's point with its normal.
fn fire(
    proj: &Projection,
    cell: usize,
    x: f64,
    range: f64,
    normal: [f64; 3],
    radius_m: f64,
    ring: usize,
) -> Option<RowFiring> {
    let (el, _) = proj.cell_angles(cell);
    let az = std::f64::consts::PI * (1.0 - 2.0 * x / proj.w as f64);
    let ((se, ce), (sa, ca)) = (sin_cos(el), sin_cos(az));
    let d = [ce * ca, ce * sa, se];
    let p = proj.reproject(cell, range);
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let on_plane = dot(&normal, &p) / dot(&normal, &d);
    let r = match on_plane {
        r if r.is_finite() && (r / range - 1.0).abs() <= PLANE_RANGE_TOLERANCE => r,
        _ => range,
    };
    let xyz = d.map(|k| (r * k) as f32);
    (hypot(xyz[0] as f64, xyz[1] as f64) <= radius_m).then_some(RowFiring {
        xyz,
        hit: BeamHit {
            direction: d,
            range: r,
            normal,
        },
        ring,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A flat wall 10 m ahead, seen by one row over 200 columns, fired by a ring of native step
    /// 1.02 columns with a 15 % half-step share: the returns come at whole and half steps in that
    /// proportion, none two half steps in a row, and every one lies on the wall.
    #[test]
    fn a_row_fires_at_the_rings_steps_on_its_cells_surface() {
        let proj = super::super::project::kitti();
        let v = 20;
        let cells: Vec<(usize, f64, [f64; 3])> = (924..1124)
            .map(|u| {
                let cell = v * proj.w + u;
                let d = proj.reproject(cell, 1.0);
                (cell, 10.0 / d[0], [1.0, 0.0, 0.0])
            })
            .collect();
        let step = 1.02 * 360.0 / 2048.0;
        let sensor = SensorEstimate {
            rings: vec![crate::rings::Ring {
                elevation_deg: proj.cell_angles(v * proj.w).0.to_degrees(),
                vertical_offset_m: 0.0,
                azimuth_step_deg: step,
                azimuth_offset_deg: 0.0,
                points: 2000,
                median_residual_deg: 0.0,
            }],
            ring_of: Vec::new(),
            source: crate::rings::RingSource::PointOrder,
        };
        let half = HalfSteps {
            share: vec![0.15],
            gaps: vec![1000],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let fired = fire_rows(&proj, &cells, &sensor, &half, 50.0, &mut rng);
        let az: Vec<f64> = (fired.iter())
            .map(|f| (f.xyz[1] as f64).atan2(f.xyz[0] as f64).to_degrees())
            .collect();
        let gaps: Vec<f64> = az.windows(2).map(|w| (w[0] - w[1]) / step).collect();
        let halves = gaps.iter().filter(|g| (0.45..0.55).contains(*g)).count();
        let wholes = gaps.iter().filter(|g| (0.95..1.05).contains(*g)).count();
        assert_eq!(halves + wholes, gaps.len(), "{gaps:?}");
        let share = halves as f64 / gaps.len() as f64;
        assert!((0.09..0.21).contains(&share), "half-step share {share}");
        assert!(
            (gaps.windows(2)).all(|g| g[0] > 0.7 || g[1] > 0.7),
            "two half steps in a row"
        );
        for f in &fired {
            assert!((f.xyz[0] - 10.0).abs() < 1e-4, "{:?} off the wall", f.xyz);
        }
        // About one return per native step over the 200 columns, more with the half steps.
        let expected = 200.0 / 1.02 / (1.0 - 0.15 / 2.0);
        assert!(
            (fired.len() as f64 / expected - 1.0).abs() < 0.08,
            "{} returns",
            fired.len()
        );
    }

    /// Each return carries the ring whose turn fired it (the one whose beam is nearest its
    /// cell's centre), not the one nearest where it lands: on a steep surface a firing's range
    /// moves off its cell's, and a ring with a vertical offset can then lie nearer it. Written in
    /// that other ring's turn it would crowd that ring's own firings.
    #[test]
    fn a_return_is_written_in_the_turn_of_the_ring_that_fired_it() {
        let proj = super::super::project::kitti();
        let v = 20;
        let e = proj.cell_angles(v * proj.w).0.to_degrees();
        let ring = |elevation_deg: f64, vertical_offset_m: f64| crate::rings::Ring {
            elevation_deg,
            vertical_offset_m,
            azimuth_step_deg: 360.0 / 2048.0,
            azimuth_offset_deg: 0.0,
            points: 2000,
            median_residual_deg: 0.0,
        };
        // Ring 0 lies 0.01° above the row; ring 1, 0.0101° below it at 10 m, rises with range
        // (a laser 5 cm below the origin) and is the nearer one from about 10.01 m out.
        let h: f64 = -0.05;
        let sensor = SensorEstimate {
            rings: vec![
                ring(e + 0.01, 0.0),
                ring(e - 0.0101 - (h / 10.0).asin().to_degrees(), h),
            ],
            ring_of: Vec::new(),
            source: crate::rings::RingSource::PointOrder,
        };
        // Cells 10 m out on surfaces turned 80° from their beams: ±0.9 % range across a cell.
        let cells: Vec<(usize, f64, [f64; 3])> = (1000..1050)
            .map(|u| {
                let cell = v * proj.w + u;
                let az = proj.cell_angles(cell).1 + 80f64.to_radians();
                (cell, 10.0, [az.cos(), az.sin(), 0.0])
            })
            .collect();
        let half = HalfSteps {
            share: vec![0.0; 2],
            gaps: vec![0; 2],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let fired = fire_rows(&proj, &cells, &sensor, &half, 50.0, &mut rng);
        assert!(fired.len() > 40, "{} returns", fired.len());
        assert!(fired.iter().all(|f| f.ring == 0), "fired by ring 0");
        let nearer_the_other = (fired.iter())
            .filter(|f| sensor.nearest_ring(&[f.xyz[0], f.xyz[1], f.xyz[2], 0.0]) == 1)
            .count();
        assert!(
            nearer_the_other > 5,
            "{nearer_the_other} land nearer ring 1"
        );
    }
}
