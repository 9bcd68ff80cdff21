//! Semantic mIoU with the semantic-kitti-api conventions: a confusion matrix over learning
//! classes, the ignored class 0 removed from both axes, IoU = tp / (tp + fp + fn + 1e-15), so a
//! class absent from prediction and ground truth counts as 0.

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
        let at = |p: usize, g: usize| {
            if p == 0 || g == 0 {
                0
            } else {
                self.conf[p * n + g]
            }
        };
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

    #[test]
    fn ignored_class_and_absent_classes() {
        let names: Vec<String> = ["ignore", "a", "b", "c"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut c = Confusion::new(4);
        c.add(1, 1);
        c.add(1, 1);
        c.add(2, 1); // a predicted as b
        c.add(0, 2); // predicted ignore: dropped entirely (semantic-kitti-api)
        c.add(2, 0); // ground truth ignore: dropped
        let m = c.metrics(&names);
        assert!((m.per_class[0].1 - 100.0 * 2.0 / 3.0).abs() < 1e-9);
        assert!(m.per_class[1].1.abs() < 1e-9);
        assert_eq!(m.per_class[2].1, 0.0); // class c absent from both
        assert!((m.miou - 100.0 * (2.0 / 3.0) / 3.0).abs() < 1e-9);
    }
}
