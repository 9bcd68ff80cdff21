//! The range image's object rows fired as the scan's rings fire (`--sensor-effects`, §5b "half
//! steps"): the paper's image emits one point per cell, at the centre of its even W columns; a
//! real ring fires at its own native step and now and then half a step after the last (a phase
//! shift of its firings). With effects, an object's cells are walked ring by ring (each ring
//! through the cells its beam crosses) from a random phase, one firing a native step after the last, or half a step
//! with the ring's own chance (`effects::HalfSteps`, never two in a row); a firing whose
//! azimuth falls in one of the object's cells returns from it, on the cell's surface (the plane
//! through its point with its normal), so a cell may return twice or not at all, as the
//! sensor's firings fall.

use std::collections::HashMap;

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
/// (horizontally, as written) are not emitted. `hidden` gives, for a cell that hides real
/// returns, their rings.
pub fn fire_rows(
    proj: &Projection,
    cells: &[(usize, f64, [f64; 3])],
    hidden: &HashMap<usize, Vec<usize>>,
    sensor: &SensorEstimate,
    half_steps: &HalfSteps,
    radius_m: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<RowFiring> {
    let w = proj.w as i64;
    // The rings that fire into a cell: those whose returns it hides, else those whose beam
    // model crosses its row at its range (the image's rows are not the rings: a row the
    // HDL-64's denser upper block crosses twice is fired twice, a row no ring crosses not at
    // all, and a moving sensor's returns lie up to a ring spacing off the still models). Where
    // a ring falls in two of an object's cells at one column (their ranges differ), it fires
    // once an azimuth, into the one whose centre its beam lies nearest. With one ring a cell
    // (the one whose beam lay nearest the cell's point), the rings no row fell to emitted
    // nothing where the object hid their returns: on 49 scans with objects of the README's 240
    // real KITTI scans, 17 % of the returns the objects removed had no object point of their
    // own ring within two steps.
    let mut by_ring: Vec<(usize, i64, f64, usize, f64, [f64; 3])> = Vec::new();
    for &(c, r, n) in cells {
        let (v, el) = (c / proj.w, proj.cell_angles(c).0);
        let off = |ring: usize| (sensor.rings[ring].elevation_at(r).to_radians() - el).abs();
        let column = (c % proj.w) as i64;
        match hidden.get(&c) {
            Some(rings) => by_ring.extend(rings.iter().map(|&k| (k, column, off(k), c, r, n))),
            None => by_ring.extend(
                (0..sensor.rings.len())
                    .filter(|&k| {
                        let beam = sensor.rings[k].elevation_at(r).to_radians();
                        proj.row_of_elevation(beam) == Some(v)
                    })
                    .map(|k| (k, column, off(k), c, r, n)),
            ),
        }
    }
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

    /// The rows fired from a stream seeded `seed`, within 50 m.
    fn fire_on(
        proj: &Projection,
        cells: &[(usize, f64, [f64; 3])],
        hidden: &HashMap<usize, Vec<usize>>,
        sensor: &SensorEstimate,
        half: &HalfSteps,
        seed: u64,
    ) -> Vec<RowFiring> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        fire_rows(proj, cells, hidden, sensor, half, 50.0, &mut rng)
    }

    /// A ring of the sensor: elevation (deg), vertical offset (m), native step (deg).
    fn ring(elevation_deg: f64, vertical_offset_m: f64, step_deg: f64) -> crate::rings::Ring {
        crate::rings::Ring {
            elevation_deg,
            vertical_offset_m,
            azimuth_step_deg: step_deg,
            azimuth_offset_deg: 0.0,
            points: 2000,
            median_residual_deg: 0.0,
        }
    }

    /// A sensor of `rings` stored ring by ring.
    fn sensor_of(rings: Vec<crate::rings::Ring>) -> SensorEstimate {
        SensorEstimate {
            rings,
            ring_of: Vec::new(),
            source: crate::rings::RingSource::PointOrder,
        }
    }

    /// Each ring's half-step share.
    fn half_steps(share: Vec<f64>) -> HalfSteps {
        let gaps = vec![1000; share.len()];
        HalfSteps { share, gaps }
    }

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
        let sensor = sensor_of(vec![ring(
            proj.cell_angles(v * proj.w).0.to_degrees(),
            0.0,
            step,
        )]);
        let half = half_steps(vec![0.15]);
        let fired = fire_on(&proj, &cells, &HashMap::new(), &sensor, &half, 3);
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
        // Ring 0 lies 0.01° above the row; ring 1, 0.0101° below it at 10 m, rises with range
        // (a laser 5 cm below the origin) and is the nearer one from about 10.01 m out.
        let (h, step): (f64, f64) = (-0.05, 360.0 / 2048.0);
        let sensor = sensor_of(vec![
            ring(e + 0.01, 0.0, step),
            ring(e - 0.0101 - (h / 10.0).asin().to_degrees(), h, step),
        ]);
        // Cells 10 m out on surfaces turned 80° from their beams: ±0.9 % range across a cell.
        let cells: Vec<(usize, f64, [f64; 3])> = (1000..1050)
            .map(|u| {
                let cell = v * proj.w + u;
                let az = proj.cell_angles(cell).1 + 80f64.to_radians();
                (cell, 10.0, [az.cos(), az.sin(), 0.0])
            })
            .collect();
        let half = half_steps(vec![0.0; 2]);
        // Every cell hides a return of ring 0: ring 0 fires there.
        let hidden: HashMap<usize, Vec<usize>> = cells.iter().map(|c| (c.0, vec![0])).collect();
        let fired = fire_on(&proj, &cells, &hidden, &sensor, &half, 5);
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

    /// The rings that fire into a cell are those whose returns it hides; a cell that hides none
    /// (sky behind it) is fired by every ring whose beam crosses its row, so a row two rings
    /// cross returns twice an azimuth and a ring outside the row not at all.
    #[test]
    fn every_ring_an_object_hides_fires_on_it() {
        let proj = super::super::project::kitti();
        let v = 20;
        let e = proj.cell_angles(v * proj.w).0.to_degrees();
        let row_deg = proj.cell_size().1.to_degrees();
        // Rings 0 and 1 in row v, ring 2 a row below it.
        let step = 360.0 / 2048.0;
        let sensor = sensor_of(vec![
            ring(e + 0.1 * row_deg, 0.0, step),
            ring(e - 0.1 * row_deg, 0.0, step),
            ring(e - row_deg, 0.0, step),
        ]);
        let cells: Vec<(usize, f64, [f64; 3])> = (1000..1040)
            .map(|u| {
                let cell = v * proj.w + u;
                let d = proj.reproject(cell, 1.0);
                (cell, 10.0 / d[0], [1.0, 0.0, 0.0])
            })
            .collect();
        let half = half_steps(vec![0.0; 3]);
        let count = |fired: &[RowFiring], k: usize| fired.iter().filter(|f| f.ring == k).count();
        let sky = fire_on(&proj, &cells, &HashMap::new(), &sensor, &half, 7);
        assert!(
            count(&sky, 0) >= 38 && count(&sky, 1) >= 38,
            "both rings of the row"
        );
        assert_eq!(count(&sky, 2), 0, "a ring outside the row");
        // Behind the first half of the cells, ring 2's returns (the sensor moved: its returns lie
        // a row off its model there); behind the rest nothing.
        let hidden: HashMap<usize, Vec<usize>> =
            cells[..20].iter().map(|c| (c.0, vec![2])).collect();
        let fired = fire_on(&proj, &cells, &hidden, &sensor, &half, 8);
        assert!(
            (19..=21).contains(&count(&fired, 2)),
            "ring 2 where it is hidden"
        );
        assert!(
            (19..=21).contains(&count(&fired, 0)),
            "ring 0 where nothing is"
        );
        assert!(
            (19..=21).contains(&count(&fired, 1)),
            "ring 1 where nothing is"
        );
    }
}
