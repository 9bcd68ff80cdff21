//! Stage "label": assemble the output scan and its labels (PROTOCOL.md section 6).

use crate::error::{Error, Result};
use crate::io::{Label, Point};

/// The points of one inserted object, in row-major cell order.
pub struct ObjectPoints {
    pub xyz: Vec<[f32; 3]>,
    pub intensity: Vec<f32>,
}

/// Surviving scan points in their original order (bytes untouched), then each object's points,
/// labelled `anomaly_label` with a fresh instance id above every instance already in the scan.
pub fn assemble(
    points: &[Point],
    labels: &[Label],
    removed: &[bool],
    objects: &[ObjectPoints],
    anomaly_label: u16,
) -> Result<(Vec<Point>, Vec<Label>, Vec<u16>)> {
    let first_instance = labels.iter().map(|l| l.instance()).max().unwrap_or(0) as usize + 1;
    if first_instance + objects.len() > u16::MAX as usize + 1 {
        return Err(Error::usage(
            "no free instance id left in this scan for the inserted objects",
        ));
    }
    let kept = removed.iter().filter(|r| !**r).count();
    let total = kept + objects.iter().map(|o| o.xyz.len()).sum::<usize>();
    let mut out_p = Vec::with_capacity(total);
    let mut out_l = Vec::with_capacity(total);
    for ((p, l), r) in points.iter().zip(labels).zip(removed) {
        if !r {
            out_p.push(*p);
            out_l.push(*l);
        }
    }
    let mut instances = Vec::with_capacity(objects.len());
    for (k, o) in objects.iter().enumerate() {
        let inst = (first_instance + k) as u16;
        instances.push(inst);
        for (xyz, i) in o.xyz.iter().zip(&o.intensity) {
            out_p.push([xyz[0], xyz[1], xyz[2], *i]);
            out_l.push(Label::new(anomaly_label, inst));
        }
    }
    Ok((out_p, out_l, instances))
}
