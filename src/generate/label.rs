//! Stage "label": the output scan and its labels (§6).
//!
//! The output is described, not copied: the surviving base points are runs of the input
//! between the removed ones, written straight from the input buffer, then each object's points.

use std::io::Write;
use std::ops::Range;

use crate::error::{Error, Result};
use crate::io::{label_bytes, scan_bytes, Label, Point};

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

/// Surviving base points in their original order (bytes untouched), then each object's points.
pub struct OutputScan<'a> {
    base_points: &'a [Point],
    base_labels: &'a [Label],
    /// Indices of removed base points, strictly ascending.
    removed: &'a [u32],
    objects: &'a [ObjectPoints],
}

impl<'a> OutputScan<'a> {
    pub fn new(
        base_points: &'a [Point],
        base_labels: &'a [Label],
        removed: &'a [u32],
        objects: &'a [ObjectPoints],
    ) -> Self {
        debug_assert!(removed.windows(2).all(|w| w[0] < w[1]));
        debug_assert_eq!(base_points.len(), base_labels.len());
        OutputScan {
            base_points,
            base_labels,
            removed,
            objects,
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

    pub fn write_points(&self, w: &mut dyn Write) -> std::io::Result<()> {
        for run in self.kept() {
            w.write_all(scan_bytes(&self.base_points[run]))?;
        }
        for o in self.objects {
            w.write_all(scan_bytes(&o.points))?;
        }
        Ok(())
    }

    pub fn write_labels(&self, w: &mut dyn Write) -> std::io::Result<()> {
        for run in self.kept() {
            w.write_all(label_bytes(&self.base_labels[run]))?;
        }
        for o in self.objects {
            w.write_all(label_bytes(&vec![o.label; o.points.len()]))?;
        }
        Ok(())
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
        for (removed, kept) in [
            (vec![], vec![0, 1, 2, 3, 4, 5]),
            (vec![0, 1, 5], vec![2, 3, 4]),
            (vec![2, 3], vec![0, 1, 4, 5]),
            (vec![0, 1, 2, 3, 4, 5], vec![]),
        ] {
            let out = OutputScan::new(&pts, &labels, &removed, &objects);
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
}
