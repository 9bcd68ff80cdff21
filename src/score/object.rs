//! Object-level metrics of the STU benchmark (`UQEvaluator` of compute_object_level_ood.py):
//! anomaly instances matched at IoU > 0.5; instances under `min_points` are not FN/FP.

use std::collections::BTreeMap;

use serde::Serialize;

#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct ObjectCounts {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    pub iou_sum: f64,
}

impl ObjectCounts {
    pub fn merge(&mut self, o: &ObjectCounts) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
        self.iou_sum += o.iou_sum;
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObjectMetrics {
    pub recall_q: f64,
    pub sq: f64,
    pub rq: f64,
    pub uq: f64,
    pub pq: f64,
    pub tp: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
}

/// One scan. Inputs are the evaluated points only (ignored points already removed):
/// ground truth anomaly flag and instance, predicted anomaly flag and instance.
pub fn match_scan(
    gt_anomaly: &[bool],
    gt_inst: &[u32],
    pred_anomaly: &[bool],
    pred_inst: &[u32],
    min_points: u64,
) -> ObjectCounts {
    // Instance ids shifted by one so that instance 0 of an anomaly point is still an instance.
    let mut gt_area: BTreeMap<u64, u64> = BTreeMap::new();
    let mut pred_area: BTreeMap<u64, u64> = BTreeMap::new();
    let mut inter: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    for k in 0..gt_anomaly.len() {
        let g = gt_anomaly[k].then(|| gt_inst[k] as u64 + 1);
        let p = pred_anomaly[k].then(|| pred_inst[k] as u64 + 1);
        if let Some(g) = g {
            *gt_area.entry(g).or_default() += 1;
        }
        if let Some(p) = p {
            *pred_area.entry(p).or_default() += 1;
        }
        if let (Some(g), Some(p)) = (g, p) {
            *inter.entry((g, p)).or_default() += 1;
        }
    }
    let mut c = ObjectCounts::default();
    let mut gt_matched: BTreeMap<u64, bool> = gt_area.keys().map(|&k| (k, false)).collect();
    let mut pred_matched: BTreeMap<u64, bool> = pred_area.keys().map(|&k| (k, false)).collect();
    for (&(g, p), &i) in &inter {
        let union = gt_area[&g] + pred_area[&p] - i;
        let iou = i as f64 / union as f64;
        if iou > 0.5 {
            c.tp += 1;
            c.iou_sum += iou;
            gt_matched.insert(g, true);
            pred_matched.insert(p, true);
        }
    }
    c.fn_ = gt_area
        .iter()
        .filter(|(k, a)| **a >= min_points && !gt_matched[k])
        .count() as u64;
    c.fp = pred_area
        .iter()
        .filter(|(k, a)| **a >= min_points && !pred_matched[k])
        .count() as u64;
    c
}

pub fn object_metrics(c: &ObjectCounts) -> ObjectMetrics {
    let (tp, fp, fn_) = (c.tp as f64, c.fp as f64, c.fn_ as f64);
    let sq = c.iou_sum / tp.max(1e-15);
    let recall_q = tp / (tp + fn_).max(1e-15);
    let rq = tp / (tp + 0.5 * fp + 0.5 * fn_).max(1e-15);
    ObjectMetrics {
        recall_q: 100.0 * recall_q,
        sq: 100.0 * sq,
        rq: 100.0 * rq,
        uq: 100.0 * sq * recall_q,
        pq: 100.0 * sq * rq,
        tp: c.tp,
        fp: c.fp,
        fn_: c.fn_,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_matching() {
        // GT: instance 1 (6 points), instance 2 (3 points, too small to count as FN).
        // Prediction: one instance covering GT 1 plus 2 inliers (IoU 6/8), one stray of 5 points.
        let mut gt_a = vec![true; 9];
        let mut gt_i = vec![1u32; 6];
        gt_i.extend([2, 2, 2]);
        let mut pr_a = vec![true; 6];
        pr_a.extend([false; 3]);
        let mut pr_i = vec![7u32; 6];
        pr_i.extend([0; 3]);
        gt_a.extend([false; 7]);
        gt_i.extend([0; 7]);
        pr_a.extend([true, true, true, true, true, true, true]);
        pr_i.extend([7, 7, 9, 9, 9, 9, 9]);
        let c = match_scan(&gt_a, &gt_i, &pr_a, &pr_i, 5);
        assert_eq!((c.tp, c.fp, c.fn_), (1, 1, 0));
        assert!((c.iou_sum - 0.75).abs() < 1e-15);
        let m = object_metrics(&c);
        assert!((m.sq - 75.0).abs() < 1e-12);
        assert!((m.rq - 100.0 / 1.5).abs() < 1e-12);
        assert!((m.recall_q - 100.0).abs() < 1e-12);
    }
}
