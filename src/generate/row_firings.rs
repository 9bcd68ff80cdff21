//! The range image's object rows fired as the scan's rings fire (`--sensor-effects`, §5b "half
//! steps"): the paper's image emits one point per cell, at the centre of its even W columns; a
//! real ring fires at its own native step and now and then half a step after the last (a phase
//! shift of its firings). With effects, an object's cells are walked ring by ring (each ring
//! through the cells whose returns it hides, or that its beam crosses): at each real return the
//! ring hides (the sensor's own firing there) and outwards from them one firing a native step
//! after the last, or half a step with the ring's own chance (`effects::HalfSteps`, never two
//! in a row); a ring that hides none from a random phase. A firing whose azimuth falls in one
//! of the object's cells returns from it, on the cell's surface (the plane through its point
//! with its normal), so a cell may return twice or not at all, as the sensor's firings fall.

use std::collections::HashMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::effects::HalfSteps;
use crate::math::{hypot, sin_cos};
use crate::rings::{SensorEstimate, SensorPath};

use super::project::Projection;
use super::shade::BeamHit;

/// One return of an object fired along its ring: the point as written and what shading needs.
pub struct RowFiring {
    pub xyz: [f32; 3],
    pub hit: BeamHit,
    /// The ring that fired it.
    pub ring: usize,
    /// Whether it was fired at a real return it hides (the sensor's own firing).
    pub at_hidden_return: bool,
}

/// The real returns an object's cells hide, as its rows are fired (`fire_rows`).
#[derive(Default)]
pub struct HiddenReturns {
    /// Per cell that hides any, the rings of its hidden returns.
    pub rings_of_cell: HashMap<usize, Vec<usize>>,
    /// Per ring, the image columns (continuous, as `fire` reads them) of its hidden returns:
    /// the sensor's own firings there.
    pub columns_of_ring: HashMap<usize, Vec<f64>>,
}

/// A firing at most this far (relative) from its cell's range along the cell's plane keeps
/// the plane's range; farther (a plane seen edge-on) it takes the cell's.
const PLANE_RANGE_TOLERANCE: f64 = 0.05;

/// Every return of one object's final `cells` (cell, range, normal), ring by ring, columns in
/// image order, each ring fired by `RingSteps::firings`; returns past `radius_m`
/// (horizontally, as written) are not emitted. `hidden` gives, for a cell that hides real
/// returns, their rings, and each ring's hidden returns' columns. With `path` the image is the sensor's view along it, and each return
/// is written back in the scan's frame.
pub fn fire_rows(
    (proj, path): (&Projection, Option<SensorPath>),
    cells: &[(usize, f64, [f64; 3])],
    hidden: &HiddenReturns,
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
        match hidden.rings_of_cell.get(&c) {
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
        let across_seam = turn[turn.len() - 1].1 - turn[0].1 > w / 2;
        if across_seam {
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
        let mut known: Vec<f64> = (hidden.columns_of_ring.get(&ring).into_iter().flatten())
            .map(|&x| match across_seam && x < (w / 2) as f64 {
                true => x + w as f64,
                false => x,
            })
            .collect();
        known.sort_by(f64::total_cmp);
        let ring_steps = RingSteps {
            step,
            p_half: half_steps.after_whole_step(ring),
        };
        let span = (u0 as f64, (u1 + 1) as f64);
        let mut next = 0;
        for (x, at_hidden_return) in ring_steps.firings(&known, span, rng) {
            let u = x.floor() as i64;
            while next < turn.len() && turn[next].1 < u {
                next += 1;
            }
            if let Some(&(_, _, _, cell, range, normal)) = turn.get(next).filter(|c| c.1 == u) {
                if let Some(f) = fire((proj, path), cell, x, range, normal, radius_m, ring) {
                    out.push(RowFiring {
                        at_hidden_return,
                        ..f
                    });
                }
            }
        }
    }
    out
}

/// How a ring steps from one firing to the next, in image columns: its native step, and the
/// chance of half a step after a whole one.
struct RingSteps {
    step: f64,
    p_half: f64,
}

impl RingSteps {
    /// The columns the ring fires at over `[lo, hi)`, ascending, each with whether it is a
    /// hidden return's. Where it hides real returns (`known`, their columns, ascending) it
    /// fires at each of them, as the sensor did, and from them on outwards at its own steps;
    /// between two of them more than 1.75 steps apart (firings that returned nothing), a whole
    /// step at a time, without draws. Where it hides none, from a uniform phase (one draw)
    /// before `lo`.
    fn firings(
        &self,
        known: &[f64],
        (lo, hi): (f64, f64),
        rng: &mut ChaCha8Rng,
    ) -> Vec<(f64, bool)> {
        let step = self.step;
        let model = |xs: Vec<f64>| xs.into_iter().map(|x| (x, false));
        let (Some(&first), Some(&last)) = (known.first(), known.last()) else {
            let start = lo - rng.random::<f64>() * step;
            return model(self.walk(start, |x| x < hi, 1.0, rng)).collect();
        };
        let mut out: Vec<(f64, bool)> = model(self.walk(first - step, |x| x >= lo, -1.0, rng))
            .rev()
            .collect();
        for pair in known.windows(2) {
            let mut x = pair[0];
            out.push((x, true));
            while x + step < pair[1] - 0.75 * step {
                x += step;
                out.push((x, false));
            }
        }
        out.push((last, true));
        let after = last + self.next_step(&mut false, rng);
        out.extend(model(self.walk(after, |x| x < hi, 1.0, rng)));
        out
    }

    /// Firings from `x` on in direction `dir` (±1) while `within`, a native step apart or,
    /// with the ring's chance and never twice in a row, half a step.
    fn walk(
        &self,
        mut x: f64,
        within: impl Fn(f64) -> bool,
        dir: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<f64> {
        let (mut out, mut after_half) = (Vec::new(), false);
        while within(x) {
            out.push(x);
            x += dir * self.next_step(&mut after_half, rng);
        }
        out
    }

    /// The next step: half with the ring's chance unless the last one was half.
    fn next_step(&self, after_half: &mut bool, rng: &mut ChaCha8Rng) -> f64 {
        let half = !*after_half && rng.random::<f64>() < self.p_half;
        *after_half = half;
        if half {
            0.5 * self.step
        } else {
            self.step
        }
    }
}

/// The return of `ring`'s firing at image coordinate `x` (columns) in `cell`: along its beam,
/// on the plane through the cell's point with its normal; with `path`, written in the scan's
/// frame.
fn fire(
    (proj, path): (&Projection, Option<SensorPath>),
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
    let seen = d.map(|k| r * k);
    let xyz = path
        .map_or(seen, |p| p.in_scan_frame(seen))
        .map(|k| k as f32);
    (hypot(xyz[0] as f64, xyz[1] as f64) <= radius_m).then_some(RowFiring {
        xyz,
        hit: BeamHit {
            direction: d,
            range: r,
            normal,
        },
        ring,
        at_hidden_return: false,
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
        let hidden = HiddenReturns {
            rings_of_cell: hidden.clone(),
            columns_of_ring: HashMap::new(),
        };
        fire_rows((proj, None), cells, &hidden, sensor, half, 50.0, &mut rng)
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

    /// Where a ring hides real returns it fires at each of them, as the sensor did: at their
    /// own columns, a half step among them included; over a gap of two steps between them (a
    /// firing that returned nothing) once in the middle; past them at its whole steps (no
    /// half steps drawn here) up to the object's ends, not before its first cell.
    #[test]
    fn a_ring_fires_at_the_returns_it_hides() {
        let steps = RingSteps {
            step: 1.0,
            p_half: 0.0,
        };
        let known = [10.3, 11.3, 11.8, 12.8, 14.8, 15.8];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let fired = steps.firings(&known, (8.0, 18.0), &mut rng);
        let want = [
            8.3, 9.3, 10.3, 11.3, 11.8, 12.8, 13.8, 14.8, 15.8, 16.8, 17.8,
        ];
        assert_eq!(fired.len(), want.len(), "{fired:?}");
        for (&(f, at_return), w) in fired.iter().zip(want) {
            assert!((f - w).abs() < 1e-9, "{fired:?}");
            assert_eq!(at_return, known.contains(&w), "{fired:?}");
        }
        // Hiding none, from a phase within a step before the object.
        let fired = steps.firings(&[], (8.0, 18.0), &mut rng);
        assert!(
            (7.0..8.0).contains(&fired[0].0) && fired.len() == 11,
            "{fired:?}"
        );
        assert!(fired.iter().all(|f| !f.1));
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
