//! Point-level metrics exactly as scikit-learn computes them (`roc_curve` with its default
//! `drop_intermediate=True`, `auc`, `average_precision_score`), on float32 scores as the STU
//! script casts them. Positives and negatives are kept apart, so a point costs 4 bytes.

use serde::Serialize;

/// Scores of anomaly (positive) and inlier (negative) points, as [`key`]s.
#[derive(Debug, Default, Clone)]
pub struct Pool {
    pub pos: Vec<u32>,
    pub neg: Vec<u32>,
}

/// A score as a u32 whose ascending order is the score's descending order (−0 and +0 are one
/// score, as for numpy), so pools sort with a radix sort and compare as integers.
#[inline]
pub fn key(score: f32) -> u32 {
    let bits = if score == 0.0 { 0 } else { score.to_bits() };
    let ascending = if bits & 0x8000_0000 != 0 {
        !bits
    } else {
        bits | 0x8000_0000
    };
    !ascending
}

/// The score a key stands for.
pub fn score_of(key: u32) -> f32 {
    let ascending = !key;
    f32::from_bits(if ascending & 0x8000_0000 != 0 {
        ascending & 0x7FFF_FFFF
    } else {
        !ascending
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PointMetrics {
    /// All in percent, as the STU script reports them.
    pub auroc: Option<f64>,
    pub fpr95: Option<f64>,
    pub ap: Option<f64>,
    /// Score at the FPR@95 operating point.
    pub threshold: Option<f64>,
    pub positives: u64,
    pub negatives: u64,
}

/// Sort keys ascending, i.e. scores descending.
pub fn sort_keys(v: &mut [u32]) {
    radsort::sort(v);
}

/// Neumaier-compensated sum, so the result does not depend on how many terms there are.
#[derive(Default)]
struct Sum {
    s: f64,
    c: f64,
}

impl Sum {
    fn add(&mut self, x: f64) {
        let t = self.s + x;
        if self.s.abs() >= x.abs() {
            self.c += (self.s - t) + x;
        } else {
            self.c += (x - t) + self.s;
        }
        self.s = t;
    }
    fn value(&self) -> f64 {
        self.s + self.c
    }
}

/// (fps, tps, threshold) at every distinct threshold, descending: sklearn's `_binary_clf_curve`.
/// `pos` and `neg` are lists of runs, each sorted descending (the range bins), merged on the fly
/// so the pooled scores never need a second copy.
pub fn clf_curve(pos: &[&[u32]], neg: &[&[u32]], mut emit: impl FnMut(u64, u64, u32)) {
    let mut pi = vec![0usize; pos.len()];
    let mut ni = vec![0usize; neg.len()];
    let (mut tp, mut fp) = (0u64, 0u64);
    loop {
        // The largest score (smallest key) at the head of any run is the next threshold.
        let mut t = u32::MAX;
        let mut any = false;
        for (run, &i) in pos.iter().zip(&pi).chain(neg.iter().zip(&ni)) {
            if let Some(&v) = run.get(i) {
                t = t.min(v);
                any = true;
            }
        }
        if !any {
            break;
        }
        for (run, i) in pos.iter().zip(pi.iter_mut()) {
            let start = *i;
            while *i < run.len() && run[*i] == t {
                *i += 1;
            }
            tp += (*i - start) as u64;
        }
        for (run, i) in neg.iter().zip(ni.iter_mut()) {
            let start = *i;
            while *i < run.len() && run[*i] == t {
                *i += 1;
            }
            fp += (*i - start) as u64;
        }
        emit(fp, tp, t);
    }
}

/// AUROC, FPR@95 (first ROC point with TPR > 0.95), its threshold, and AP.
pub fn point_metrics(pos: &[&[u32]], neg: &[&[u32]]) -> PointMetrics {
    let np = pos.iter().map(|r| r.len() as u64).sum::<u64>();
    let nn = neg.iter().map(|r| r.len() as u64).sum::<u64>();
    let mut m = PointMetrics {
        auroc: None,
        fpr95: None,
        ap: None,
        threshold: None,
        positives: np,
        negatives: nn,
    };
    if np == 0 {
        return m;
    }
    // One pass over the distinct thresholds, in constant memory:
    // AP = Σ (R_k − R_{k−1}) P_k over all of them, and the ROC with sklearn's
    // drop_intermediate (a point goes when both fps and tps have zero second difference around
    // it), decided on a sliding window of three raw points.
    let mut ap = Sum::default();
    let mut prev_tp = 0u64;
    let mut roc = Roc {
        np,
        nn,
        auc: Sum::default(),
        last: (0.0, 0.0),
        fpr95: None,
    };
    let mut window: [Option<(u64, u64, u32)>; 2] = [None, None];
    clf_curve(pos, neg, |fp, tp, t| {
        if tp > prev_tp {
            ap.add((tp - prev_tp) as f64 / np as f64 * (tp as f64 / (tp + fp) as f64));
            prev_tp = tp;
        }
        let q = (fp, tp, t);
        match window {
            [None, None] => roc.keep(q), // the first point is always kept
            [Some(a), Some(b)] if second_difference(a, b, q) => roc.keep(b),
            _ => {}
        }
        window = [window[1], Some(q)];
    });
    m.ap = Some(100.0 * ap.value());
    if nn == 0 {
        return m; // sklearn: FPR undefined without negatives
    }
    if let [Some(_), Some(last)] = window {
        roc.keep(last); // the last point is always kept (a lone point was kept as the first)
    }
    m.auroc = Some(100.0 * roc.auc.value());
    if let Some((f, t)) = roc.fpr95 {
        m.fpr95 = Some(100.0 * f);
        m.threshold = Some(score_of(t) as f64);
    }
    m
}

fn second_difference(a: (u64, u64, u32), b: (u64, u64, u32), c: (u64, u64, u32)) -> bool {
    let d2 = |a: u64, b: u64, c: u64| (c as i128) - 2 * (b as i128) + (a as i128);
    d2(a.0, b.0, c.0) != 0 || d2(a.1, b.1, c.1) != 0
}

/// The kept ROC points, folded into the trapezoidal AUC (from roc_curve's prepended (0, 0))
/// and the first point with TPR > 0.95.
struct Roc {
    np: u64,
    nn: u64,
    auc: Sum,
    last: (f64, f64),
    fpr95: Option<(f64, u32)>,
}

impl Roc {
    fn keep(&mut self, (fp, tp, t): (u64, u64, u32)) {
        if self.nn == 0 {
            return;
        }
        let (f, r) = (fp as f64 / self.nn as f64, tp as f64 / self.np as f64);
        let (pf, pt) = self.last;
        self.auc.add((f - pf) * (r + pt) / 2.0);
        if self.fpr95.is_none() && r > 0.95 {
            self.fpr95 = Some((f, t));
        }
        self.last = (f, r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(scores: &[f32], labels: &[u8]) -> PointMetrics {
        let mut pos: Vec<u32> = scores
            .iter()
            .zip(labels)
            .filter(|(_, l)| **l == 1)
            .map(|(s, _)| key(*s))
            .collect();
        let mut neg: Vec<u32> = scores
            .iter()
            .zip(labels)
            .filter(|(_, l)| **l == 0)
            .map(|(s, _)| key(*s))
            .collect();
        sort_keys(&mut pos);
        sort_keys(&mut neg);
        point_metrics(&[&pos], &[&neg])
    }

    #[test]
    fn hand_computed_small_case() {
        // sklearn: roc_auc 0.75, AP 0.8333..., for the classic example.
        let m = metrics(&[0.1, 0.4, 0.35, 0.8], &[0, 0, 1, 1]);
        assert!((m.auroc.unwrap() - 75.0).abs() < 1e-12);
        assert!((m.ap.unwrap() - 100.0 * (0.5 * 1.0 + 0.5 * (2.0 / 3.0))).abs() < 1e-12);
        // TPR > 0.95 first at the point (fpr 0.5, tpr 1.0), threshold 0.35.
        assert_eq!(m.fpr95, Some(50.0));
        assert_eq!(m.threshold, Some(0.35f32 as f64));
    }

    #[test]
    fn all_equal_scores_are_chance() {
        let m = metrics(&[0.5; 6], &[1, 0, 1, 0, 0, 0]);
        assert!((m.auroc.unwrap() - 50.0).abs() < 1e-12);
        assert!((m.ap.unwrap() - 100.0 / 3.0).abs() < 1e-12);
        assert_eq!(m.fpr95, Some(100.0));
    }

    #[test]
    fn keys_order_scores_descending_and_round_trip() {
        let v = [
            f32::NEG_INFINITY,
            -3.5,
            -1e-30,
            -0.0,
            0.0,
            1e-30,
            0.25,
            7.0,
            f32::MAX,
        ];
        for w in v.windows(2) {
            assert!(key(w[0]) >= key(w[1]), "{} vs {}", w[0], w[1]);
        }
        assert_eq!(key(-0.0), key(0.0));
        for x in v {
            assert_eq!(score_of(key(x)), if x == 0.0 { 0.0 } else { x });
        }
    }

    #[test]
    fn negative_zero_ties_with_zero() {
        let a = metrics(&[0.0, -0.0, 1.0], &[1, 0, 1]);
        let b = metrics(&[0.0, 0.0, 1.0], &[1, 0, 1]);
        assert_eq!(a, b);
    }
}
