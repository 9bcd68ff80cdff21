//! Semantic mIoU with the semantic-kitti-api conventions (`auxiliary/np_ioueval.py`,
//! `iouEval.getStats`): a confusion matrix `conf[pred, gt]` over learning classes in which only
//! the ground-truth column of the ignored class 0 is zeroed (`conf[:, ignore] = 0`). A point
//! whose ground truth is ignored counts nowhere; a labelled point predicted as the ignored class
//! (class 0, or the anomaly label, which maps to 0) is a false negative of its true class.
//! IoU = tp / (tp + fp + fn + 1e-15), averaged over every class but 0, so a class absent from
//! prediction and ground truth counts as 0.

use serde::Serialize;

#[derive(Debug, Clone)]
pub struct Confusion {
    pub n: usize,
    /// conf[pred * n + gt]
    pub conf: Vec<u64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SemanticMetrics {
    pub miou: f64,
    /// (class name, IoU in percent), class 0 excluded.
    pub per_class: Vec<(String, f64)>,
}

impl Confusion {
    pub fn new(n: usize) -> Self {
        Confusion {
            n,
            conf: vec![0; n * n],
        }
    }
    pub fn add(&mut self, pred: usize, gt: usize) {
        self.conf[pred * self.n + gt] += 1;
    }
    pub fn merge(&mut self, o: &Confusion) {
        for (a, b) in self.conf.iter_mut().zip(&o.conf) {
            *a += b;
        }
    }
    pub fn metrics(&self, names: &[String]) -> SemanticMetrics {
        let n = self.n;
        // conf[:, ignore] = 0: only the ground-truth-ignored column goes.
        let at = |p: usize, g: usize| if g == 0 { 0 } else { self.conf[p * n + g] };
        let mut per_class = Vec::new();
        for (c, name) in names.iter().enumerate().take(n).skip(1) {
            let tp = at(c, c) as f64;
            let fp = (0..n).map(|g| at(c, g)).sum::<u64>() as f64 - tp;
            let fn_ = (0..n).map(|p| at(p, c)).sum::<u64>() as f64 - tp;
            per_class.push((name.clone(), 100.0 * tp / (tp + fp + fn_ + 1e-15)));
        }
        let miou = per_class.iter().map(|(_, v)| v).sum::<f64>() / per_class.len().max(1) as f64;
        SemanticMetrics { miou, per_class }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|k| format!("c{k}")).collect()
    }

    /// The worked example of the semantic-kitti-api convention: ground truth [1,1,1,1,2,2],
    /// prediction [1,1,0,0,2,2]. The two points predicted as the ignored class are false
    /// negatives of class 1: IoU(1) = 2 / (2 + 0 + 2) = 0.50, IoU(2) = 1.
    #[test]
    fn prediction_of_the_ignored_class_is_a_false_negative() {
        let (gt, pred) = ([1, 1, 1, 1, 2, 2], [1, 1, 0, 0, 2, 2]);
        let mut c = Confusion::new(3);
        for (p, g) in pred.iter().zip(&gt) {
            c.add(*p, *g);
        }
        let m = c.metrics(&names(3));
        assert!((m.per_class[0].1 - 50.0).abs() < 1e-9, "{:?}", m.per_class);
        assert!((m.per_class[1].1 - 100.0).abs() < 1e-9);
        assert!((m.miou - 75.0).abs() < 1e-9);
    }

    #[test]
    fn ignored_ground_truth_and_absent_classes() {
        let mut c = Confusion::new(4);
        c.add(1, 1);
        c.add(1, 1);
        c.add(2, 1); // a predicted as b: fn of a, fp of b
        c.add(2, 0); // ground truth ignored: counts nowhere
        c.add(1, 0);
        let m = c.metrics(&names(4));
        assert!((m.per_class[0].1 - 100.0 * 2.0 / 3.0).abs() < 1e-9);
        assert!(m.per_class[1].1.abs() < 1e-9);
        assert_eq!(m.per_class[2].1, 0.0); // class c absent from both
        assert!((m.miou - 100.0 * (2.0 / 3.0) / 3.0).abs() < 1e-9);
    }
}
