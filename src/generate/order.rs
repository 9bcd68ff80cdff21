//! Stage "order": where in the file the sensor would have written each object point (§6).
//!
//! A scan stores its points in the sensor's order: SemanticKITTI one counter-clockwise turn per
//! ring from straight ahead, SemanticPOSS its tag grid row by row. Object points appended after
//! the scan's are found by their position in the file alone, and a scan read by ring unfolding
//! no longer looks like a scan. Each object point is therefore written inside its ring's run of
//! points, at its place along the turn; the kept scan points keep their order and bytes.
//! A scan stored firing by firing (nuScenes) has one slot per laser and firing: an object point
//! takes the slot of the firing it hides (the return behind it, or the no-return placeholder;
//! in the raycast modes its cell's one point, through the range image `firing`), so the file
//! keeps its period. Scans in no known order have no place to give: there object points keep
//! the paper's layout, after the scan's.

use crate::io::Point;
use crate::rings::{turn_progress, RingSource, SweepMotion};

/// Where one object point is written: before base point `before` (the base's length: at the
/// end), as point `index` of object `object`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    pub before: u32,
    pub object: u32,
    pub index: u32,
}

/// The rings of a base scan as its file stores them.
#[derive(Debug, Clone, Copy)]
pub struct StoredRings<'a> {
    pub ring_of: &'a [u16],
    pub source: RingSource,
}

/// What the order stage knows of one object's points.
pub struct ObjectOrder<'a> {
    pub points: &'a [Point],
    /// Each point's ring, in the numbering of `StoredRings`.
    pub rings: &'a [u16],
    /// In a firing-order scan, the base point whose slot each point takes.
    pub replaces: Option<&'a [u32]>,
}

/// Every object point's slot, sorted by where it is written. Without rings, or in an order
/// this stage does not write into, every object point goes at the end, object by object.
///
/// With the sweep's `motion`, points are placed along their ring as the sensor fired them
/// (`SweepMotion::seen_from_sensor`): a motion-compensated scan keeps its firing order, and
/// seen from the frame's origin a near return can lie a step or two behind the far one fired
/// after it (on the real KITTI scan 00/000000, 332 of its ring neighbours step back in azimuth
/// from the origin, at depth steps, 16 as the sensor saw them). Ordered from the origin, an
/// object's edge along a ring could be written after the scan's next firing there, which the
/// audit's `firing-order` rule reads.
pub fn object_slots(
    rings: Option<StoredRings>,
    motion: Option<&SweepMotion>,
    base: &[Point],
    objects: &[ObjectOrder],
) -> Vec<Slot> {
    let runs = rings.and_then(|r| ring_runs(r, base.len()));
    let seen = |p: &Point| motion.map_or(*p, |m| m.seen_from_sensor(p));
    // (where, the run it belongs to, how far along it): at the boundary of two runs both may
    // write before the same base point, the earlier run's first.
    let mut keyed: Vec<(u32, usize, f64, Slot)> = Vec::new();
    for (k, object) in objects.iter().enumerate() {
        for (j, (p, &ring)) in object.points.iter().zip(object.rings).enumerate() {
            let slot = |before: usize| Slot {
                before: before as u32,
                object: k as u32,
                index: j as u32,
            };
            let placed = runs
                .as_ref()
                .and_then(|(source, runs)| Some((source, runs.get(ring as usize)?.clone()?)));
            let (before, run_start, key) = match (object.replaces, placed) {
                // Written in the place of the point it replaces (which is removed).
                (Some(replaced), _) => (replaced[j] as usize, 0, 0.0),
                (None, Some((source, run))) => {
                    let along = Along::of(*source, base, &run);
                    let key = along.key(&seen(p));
                    let at = run.start
                        + base[run.clone()].partition_point(|q| along.key(&seen(q)) <= key);
                    (at, run.start, key)
                }
                (None, None) => (base.len(), base.len(), 0.0),
            };
            keyed.push((before as u32, run_start, key, slot(before)));
        }
    }
    // Several object points before one base point: along the turn, then as the layer made them.
    keyed.sort_by(|a, b| {
        (a.0, a.1)
            .cmp(&(b.0, b.1))
            .then(a.2.total_cmp(&b.2))
            .then((a.3.object, a.3.index).cmp(&(b.3.object, b.3.index)))
    });
    keyed.into_iter().map(|(_, _, _, s)| s).collect()
}

/// Each ring's run of base points, when the file stores every ring as one contiguous run (ring
/// by ring, or row by row of a tag grid); None otherwise (firing by firing, no known order).
#[allow(clippy::type_complexity)]
fn ring_runs(
    rings: StoredRings,
    n: usize,
) -> Option<(RingSource, Vec<Option<std::ops::Range<usize>>>)> {
    if !matches!(rings.source, RingSource::PointOrder | RingSource::TagGrid)
        || rings.ring_of.len() != n
    {
        return None;
    }
    let count = rings.ring_of.iter().map(|&r| r as usize + 1).max()?;
    let mut runs: Vec<Option<std::ops::Range<usize>>> = vec![None; count];
    let mut i = 0;
    while i < n {
        let r = rings.ring_of[i] as usize;
        let start = i;
        while i < n && rings.ring_of[i] as usize == r {
            i += 1;
        }
        if runs[r].is_some() {
            return None; // a ring in two pieces: not ring by ring
        }
        runs[r] = Some(start..i);
    }
    Some((rings.source, runs))
}

/// About 0.1° of turn progress ("diamond" units: 0.009-0.017 per degree), half a
/// SemanticPOSS step: a point this little before a row's first return is in that return's
/// cell, a point farther before it ends the row.
const ROW_START_SLACK: f64 = 0.0015;

/// How far along its ring's run a point lies, increasing through the run.
enum Along {
    /// KITTI: counter-clockwise from straight ahead (a turn starts there).
    FromAhead,
    /// A tag grid's row: from the run's first point, in the direction the row runs.
    FromFirst { first: f64, sign: f64 },
}

impl Along {
    fn of(source: RingSource, base: &[Point], run: &std::ops::Range<usize>) -> Along {
        if source == RingSource::PointOrder {
            return Along::FromAhead;
        }
        let first = turn_progress(&base[run.start]);
        // A row a quarter of the way along lies a quarter turn on, one way or the other.
        let probe = turn_progress(&base[run.start + run.len() / 4]);
        let sign = if (probe - first).rem_euclid(4.0) < 2.0 {
            1.0
        } else {
            -1.0
        };
        Along::FromFirst { first, sign }
    }

    fn key(&self, p: &Point) -> f64 {
        match *self {
            Along::FromAhead => turn_progress(p),
            // A point a little before the first (in the first's cell, whose return it may
            // replace) goes first, not after the last.
            Along::FromFirst { first, sign } => {
                (sign * (turn_progress(p) - first) + ROW_START_SLACK).rem_euclid(4.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn order<'a>(points: &'a [Point], rings: &'a [u16]) -> ObjectOrder<'a> {
        ObjectOrder {
            points,
            rings,
            replaces: None,
        }
    }

    fn at(az_deg: f64, r: f32) -> Point {
        let a = az_deg.to_radians();
        [r * a.cos() as f32, r * a.sin() as f32, 0.0, 0.1]
    }

    #[test]
    fn object_points_go_inside_their_rings_turn_at_their_azimuth() {
        // Two KITTI turns (ring 0: 10..350°, ring 1: 5..355°), 5° apart.
        let mut base: Vec<Point> = (0..69).map(|k| at(10.0 + 5.0 * k as f64, 10.0)).collect();
        base.extend((0..71).map(|k| at(5.0 + 5.0 * k as f64, 10.0)));
        let ring_of: Vec<u16> = (0..base.len()).map(|i| (i >= 69) as u16).collect();
        let rings = StoredRings {
            ring_of: &ring_of,
            source: RingSource::PointOrder,
        };
        // Object 0 on ring 1 at 17°, 12° and 2° (before its first); object 1 on ring 0 at 352°
        // (after its last) and at 3° (before its first).
        let o0 = [at(17.0, 5.0), at(12.0, 5.0), at(2.0, 5.0)];
        let o1 = [at(352.0, 5.0), at(3.0, 5.0)];
        let slots = object_slots(
            Some(rings),
            None,
            &base,
            &[order(&o0, &[1, 1, 1]), order(&o1, &[0, 0])],
        );
        let got: Vec<(u32, u32, u32)> = slots
            .iter()
            .map(|s| (s.before, s.object, s.index))
            .collect();
        // Ring 1 starts at 69 (5°): 12° goes before 71 (10° is 70, 15° is 71) and 17° before
        // 72. Before 69 both ring 0's 352° and ring 1's 2° are written: ring 0's first.
        assert_eq!(
            got,
            vec![(0, 1, 1), (69, 1, 0), (69, 0, 2), (71, 0, 1), (72, 0, 0)]
        );
        // No rings, or firings: at the end, object by object.
        let end = object_slots(
            None,
            None,
            &base,
            &[order(&o0[..2], &[1, 1]), order(&o1, &[0, 0])],
        );
        assert!(end.iter().all(|s| s.before == 140));
        assert_eq!((end[0].object, end[0].index, end[3].object), (0, 0, 1));
        let firing = StoredRings {
            ring_of: &ring_of,
            source: RingSource::FiringOrder,
        };
        assert!(
            object_slots(Some(firing), None, &base, &[order(&o0[..2], &[1, 1])])
                .iter()
                .all(|s| s.before == 140)
        );
        // In a firing-order raycast scan each point takes the slot of the point it replaces.
        let replaced = [17u32, 3];
        let o = ObjectOrder {
            points: &o0[..2],
            rings: &[1, 1],
            replaces: Some(&replaced),
        };
        let got: Vec<(u32, u32)> = object_slots(Some(firing), None, &base, &[o])
            .iter()
            .map(|s| (s.before, s.index))
            .collect();
        assert_eq!(got, vec![(3, 1), (17, 0)]);
    }

    /// A sensor 1 m to the right of the frame's origin fires a ring at 20°, 21°, ... 340°,
    /// returns 20 m out; an object point 5 m out at its firing 30.5° is written between the
    /// firings of 30° and 31°, though from the origin it lies between the returns of 22° and
    /// 23°.
    #[test]
    fn with_the_sweeps_motion_object_points_go_where_the_sensor_fired_them() {
        let motion = SweepMotion {
            cut_deg: 180.0,
            start_m: [0.0, -1.0],
            per_turn_m: [0.0, 0.0],
            residual_deg: 0.0,
            static_residual_deg: 0.0,
            rings: Vec::new(),
        };
        let fired = |az_deg: f64, r: f32| {
            let p = at(az_deg, r);
            [p[0], p[1] - 1.0, p[2], p[3]]
        };
        let base: Vec<Point> = (0..=320).map(|k| fired(20.0 + k as f64, 20.0)).collect();
        let ring_of = vec![0u16; base.len()];
        let rings = StoredRings {
            ring_of: &ring_of,
            source: RingSource::PointOrder,
        };
        let o = [fired(30.5, 5.0)];
        let before =
            |motion| object_slots(Some(rings), motion, &base, &[order(&o, &[0])])[0].before;
        assert_eq!(before(Some(&motion)), 11);
        assert_eq!(before(None), 3);
    }

    #[test]
    fn a_tag_grid_row_is_followed_in_the_direction_it_runs() {
        // One row running clockwise from 100°: 100, 95, ..., -245 (= 115°).
        let base: Vec<Point> = (0..70).map(|k| at(100.0 - 5.0 * k as f64, 10.0)).collect();
        let ring_of = vec![0u16; base.len()];
        let rings = StoredRings {
            ring_of: &ring_of,
            source: RingSource::TagGrid,
        };
        let o = [at(92.0, 4.0), at(-10.0, 4.0)];
        let slots = object_slots(Some(rings), None, &base, &[order(&o, &[0, 0])]);
        // 92° comes after 95° (index 1), before 90° (index 2); -10° after -10° (index 22).
        assert_eq!(slots[0].before, 2);
        assert_eq!(slots[1].before, 23);
    }
}
