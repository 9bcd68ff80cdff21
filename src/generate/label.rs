//! Stage "label": the output scan and its labels (§6).
//!
//! The output is described, not copied: the surviving base points are runs of the input
//! between the removed ones, written straight from the input buffer, with each object point in
//! the slot the stage "order" gave it.

use std::io::Write;
use std::ops::Range;

use crate::error::{Error, Result};
use crate::io::{label_bytes, scan_bytes, Label, Point};

use super::order::Slot;

/// The points of one inserted object, in row-major cell order, with their label word.
pub struct ObjectPoints {
    pub points: Vec<Point>,
    pub label: Label,
}

/// One label word per object: `anomaly_label` with a fresh instance id above `max_instance`,
/// the highest already in the scan.
pub fn object_labels(max_instance: u16, objects: usize, anomaly_label: u16) -> Result<Vec<Label>> {
    let first_instance = max_instance as usize + 1;
    if first_instance + objects > u16::MAX as usize + 1 {
        return Err(Error::usage(
            "no free instance id left in this scan for the inserted objects",
        ));
    }
    Ok((0..objects)
        .map(|k| Label::new(anomaly_label, (first_instance + k) as u16))
        .collect())
}

/// Surviving base points in their original order (bytes untouched), with the object points
/// in their slots.
pub struct OutputScan<'a> {
    base_points: &'a [Point],
    base_labels: &'a [Label],
    /// Indices of removed base points, strictly ascending.
    removed: &'a [u32],
    objects: &'a [ObjectPoints],
    /// One per object point, in the order they are written.
    slots: &'a [Slot],
}

impl<'a> OutputScan<'a> {
    pub fn new(
        base_points: &'a [Point],
        base_labels: &'a [Label],
        removed: &'a [u32],
        objects: &'a [ObjectPoints],
        slots: &'a [Slot],
    ) -> Self {
        debug_assert!(removed.windows(2).all(|w| w[0] < w[1]));
        debug_assert!(slots.windows(2).all(|w| w[0].before <= w[1].before));
        debug_assert_eq!(base_points.len(), base_labels.len());
        debug_assert_eq!(
            slots.len(),
            objects.iter().map(|o| o.points.len()).sum::<usize>()
        );
        OutputScan {
            base_points,
            base_labels,
            removed,
            objects,
            slots,
        }
    }

    pub fn len(&self) -> usize {
        self.base_points.len() - self.removed.len()
            + self.objects.iter().map(|o| o.points.len()).sum::<usize>()
    }

    /// The runs of base points between removed ones.
    fn kept(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let n = self.base_points.len();
        let ends = self
            .removed
            .iter()
            .map(|&i| i as usize)
            .chain(std::iter::once(n));
        let mut start = 0;
        ends.filter_map(move |end| {
            let run = start..end;
            start = end + 1;
            (!run.is_empty()).then_some(run)
        })
    }

    /// Kept runs and object points in file order: `base` for each piece of a kept run, `object`
    /// for each object point.
    fn walk(
        &self,
        w: &mut dyn Write,
        base: impl Fn(&mut dyn Write, Range<usize>) -> std::io::Result<()>,
        object: impl Fn(&mut dyn Write, &Slot) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        let mut slots = self.slots.iter().peekable();
        for run in self.kept() {
            let mut start = run.start;
            while let Some(s) = slots.next_if(|s| (s.before as usize) < run.end) {
                let at = (s.before as usize).max(start);
                if at > start {
                    base(w, start..at)?;
                    start = at;
                }
                object(w, s)?;
            }
            if run.end > start {
                base(w, start..run.end)?;
            }
        }
        for s in slots {
            object(w, s)?;
        }
        Ok(())
    }

    pub fn write_points(&self, w: &mut dyn Write) -> std::io::Result<()> {
        self.walk(
            w,
            |w, run| w.write_all(scan_bytes(&self.base_points[run])),
            |w, s| {
                let p = &self.objects[s.object as usize].points[s.index as usize];
                w.write_all(scan_bytes(std::slice::from_ref(p)))
            },
        )
    }

    pub fn write_labels(&self, w: &mut dyn Write) -> std::io::Result<()> {
        self.walk(
            w,
            |w, run| w.write_all(label_bytes(&self.base_labels[run])),
            |w, s| {
                let l = &self.objects[s.object as usize].label;
                w.write_all(label_bytes(std::slice::from_ref(l)))
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_is_kept_runs_then_objects() {
        let pts: Vec<Point> = (0..6).map(|i| [i as f32, 0.0, 0.0, 0.5]).collect();
        let labels: Vec<Label> = (0..6).map(|i| Label::new(40, i % 3)).collect();
        let objects = vec![ObjectPoints {
            points: vec![[9.0, 9.0, 9.0, 0.1]; 2],
            label: Label::new(2, 3),
        }];
        let at_end: Vec<Slot> = (0..2)
            .map(|index| Slot {
                before: 6,
                object: 0,
                index,
            })
            .collect();
        for (removed, kept) in [
            (vec![], vec![0, 1, 2, 3, 4, 5]),
            (vec![0, 1, 5], vec![2, 3, 4]),
            (vec![2, 3], vec![0, 1, 4, 5]),
            (vec![0, 1, 2, 3, 4, 5], vec![]),
        ] {
            let out = OutputScan::new(&pts, &labels, &removed, &objects, &at_end);
            assert_eq!(out.len(), kept.len() + 2);
            let (mut pb, mut lb) = (Vec::new(), Vec::new());
            out.write_points(&mut pb).unwrap();
            out.write_labels(&mut lb).unwrap();
            let mut want_p: Vec<Point> = kept.iter().map(|&i| pts[i]).collect();
            want_p.extend(&objects[0].points);
            let mut want_l: Vec<Label> = kept.iter().map(|&i| labels[i]).collect();
            want_l.extend([Label::new(2, 3); 2]);
            assert_eq!(pb, scan_bytes(&want_p), "removed {removed:?}");
            assert_eq!(lb, label_bytes(&want_l), "removed {removed:?}");
        }
    }

    #[test]
    fn instance_ids_start_above_the_scan_and_run_out_loudly() {
        let l = object_labels(7, 2, 2).unwrap();
        assert_eq!(l, vec![Label::new(2, 8), Label::new(2, 9)]);
        assert_eq!(
            object_labels(u16::MAX - 1, 1, 2).unwrap(),
            vec![Label::new(2, u16::MAX)]
        );
        assert!(object_labels(u16::MAX, 1, 2).is_err());
    }

    #[test]
    fn object_points_are_written_in_their_slots_among_the_kept_points() {
        let pts: Vec<Point> = (0..6).map(|i| [i as f32, 0.0, 0.0, 0.5]).collect();
        let labels: Vec<Label> = (0..6).map(|i| Label::new(40, i)).collect();
        let slot = |before, object, index| Slot {
            before,
            object,
            index,
        };
        // Before point 0, before the removed 2 and 3 (so before 4), before 4 and at the end.
        let slots = [slot(0, 1, 0), slot(2, 0, 1), slot(4, 0, 0), slot(6, 0, 2)];
        let objects3 = vec![
            ObjectPoints {
                points: vec![
                    [10.0, 0.0, 0.0, 0.1],
                    [11.0, 0.0, 0.0, 0.1],
                    [12.0, 0.0, 0.0, 0.1],
                ],
                label: Label::new(2, 7),
            },
            ObjectPoints {
                points: vec![[20.0, 0.0, 0.0, 0.1]],
                label: Label::new(2, 8),
            },
        ];
        let out = OutputScan::new(&pts, &labels, &[2, 3], &objects3, &slots);
        assert_eq!(out.len(), 8);
        let (mut pb, mut lb) = (Vec::new(), Vec::new());
        out.write_points(&mut pb).unwrap();
        out.write_labels(&mut lb).unwrap();
        let xs: Vec<f32> = bytemuck::cast_slice::<u8, f32>(&pb)
            .chunks(4)
            .map(|p| p[0])
            .collect();
        assert_eq!(xs, vec![20.0, 0.0, 1.0, 11.0, 10.0, 4.0, 5.0, 12.0]);
        let ls: Vec<u32> = bytemuck::cast_slice::<u8, u32>(&lb).to_vec();
        let want: Vec<u32> = [
            Label::new(2, 8),
            labels[0],
            labels[1],
            Label::new(2, 7),
            Label::new(2, 7),
            labels[4],
            labels[5],
            Label::new(2, 7),
        ]
        .iter()
        .map(|l| l.0)
        .collect();
        assert_eq!(ls, want);
    }
}
