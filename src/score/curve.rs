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

/// Sort keys ascending, i.e. scores descending. One counting pass on the top 16 bits scatters
/// the keys into 65 536 buckets, each then sorted on its own while it is in cache: on pools of
/// float scores this takes about two thirds of the time of radsort's four-pass LSD radix sort
/// over the whole slice (BENCHMARKS.md), with the same scratch buffer. A pool whose scores fall
/// into few buckets (quantised scores) just sorts those with radsort.
pub fn sort_keys(v: &mut [u32]) {
    const BUCKETS: usize = 1 << 16;
    if v.len() < 4 * BUCKETS {
        radsort::sort(v);
        return;
    }
    let mut start = vec![0usize; BUCKETS + 1];
    for &k in v.iter() {
        start[(k >> 16) as usize + 1] += 1;
    }
    for b in 0..BUCKETS {
        start[b + 1] += start[b];
    }
    let mut next = start.clone();
    let mut scattered = vec![0u32; v.len()];
    for &k in v.iter() {
        let b = (k >> 16) as usize;
        scattered[next[b]] = k;
        next[b] += 1;
    }
    for b in 0..BUCKETS {
        let (lo, hi) = (start[b], start[b + 1]);
        let bucket = &mut scattered[lo..hi];
        if bucket.len() > 256 {
            radsort::sort(bucket);
        } else {
            bucket.sort_unstable();
        }
        v[lo..hi].copy_from_slice(bucket);
    }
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

/// Most runs [`clf_curve`] merges (the range bins' positive and negative runs, 10, fit).
pub const MAX_RUNS: usize = 16;

/// (fps, tps, threshold) at every distinct threshold, descending: sklearn's `_binary_clf_curve`.
/// `pos` and `neg` are lists of runs, each sorted descending (the range bins), merged on the fly
/// so the pooled scores never need a second copy (at most [`MAX_RUNS`] runs in all).
/// `emit` also gets how many keys of each run (the positive runs, then the negative ones) are
/// at or above the threshold, and which runs the threshold advanced (bit k: run k), so per-run
/// curves come out of the same pass.
pub fn clf_curve(
    pos: &[&[u32]],
    neg: &[&[u32]],
    mut emit: impl FnMut(u64, u64, u32, &[usize], u32),
) {
    let runs: Vec<&[u32]> = pos.iter().chain(neg).copied().collect();
    assert!(runs.len() <= MAX_RUNS, "at most {MAX_RUNS} runs");
    let positives = pos.len();
    let mut at = vec![0usize; runs.len()];
    // Every run's head in a fixed array: the minimum and the runs holding it come from a few
    // vector instructions and no unpredictable branch. u32::MAX marks an exhausted (or absent)
    // run (it is the key of a NaN, and scores are finite).
    let mut head = [u32::MAX; MAX_RUNS];
    for (h, r) in head.iter_mut().zip(&runs) {
        *h = r.first().copied().unwrap_or(u32::MAX);
    }
    let (mut tp, mut fp) = (0u64, 0u64);
    loop {
        // The largest score (smallest key) at the head of any run is the next threshold.
        let t = head.iter().copied().fold(u32::MAX, u32::min);
        if t == u32::MAX {
            break;
        }
        let mut changed = 0u32;
        for (k, &h) in head.iter().enumerate() {
            changed |= u32::from(h == t) << k;
        }
        let mut bits = changed;
        while bits != 0 {
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let run = runs[k];
            let start = at[k];
            let mut i = start + 1;
            while i < run.len() && run[i] == t {
                i += 1;
            }
            at[k] = i;
            head[k] = run.get(i).copied().unwrap_or(u32::MAX);
            if k < positives {
                tp += (i - start) as u64;
            } else {
                fp += (i - start) as u64;
            }
        }
        emit(fp, tp, t, &at, changed);
    }
}

/// AUROC, FPR@95 (first ROC point with TPR > 0.95), its threshold, and AP.
pub fn point_metrics(pos: &[&[u32]], neg: &[&[u32]]) -> PointMetrics {
    point_metrics_by_run(pos, neg, false).0
}

/// [`point_metrics`] of the pooled runs and, with `per_run` (paired runs: `pos[k]` and `neg[k]`
/// are one range bin), the AP of each pair, from the same pass over the thresholds. A pair's
/// AP adds the same terms in the same order as [`point_metrics`] of the pair alone, so it is
/// the same number to the bit.
pub fn point_metrics_by_run(
    pos: &[&[u32]],
    neg: &[&[u32]],
    per_run: bool,
) -> (PointMetrics, Vec<Option<f64>>) {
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
    let runs = if per_run {
        assert_eq!(pos.len(), neg.len(), "per-run metrics need paired runs");
        pos.len()
    } else {
        0
    };
    if np == 0 {
        return (m, vec![None; runs]);
    }
    // One pass over the distinct thresholds, in constant memory:
    // AP = Σ (R_k − R_{k−1}) P_k over all of them, and the ROC with sklearn's
    // drop_intermediate (a point goes when both fps and tps have zero second difference around
    // it), decided on a sliding window of three raw points.
    let mut ap = Sum::default();
    let mut prev_tp = 0u64;
    let mut run_ap: Vec<Sum> = (0..runs).map(|_| Sum::default()).collect();
    let mut run_prev_tp = vec![0usize; runs];
    let mut roc = Roc {
        np,
        nn,
        auc: Sum::default(),
        last: (0.0, 0.0),
        fpr95: None,
    };
    let mut window: [Option<(u64, u64, u32)>; 2] = [None, None];
    clf_curve(pos, neg, |fp, tp, t, at, changed| {
        if tp > prev_tp {
            ap.add((tp - prev_tp) as f64 / np as f64 * (tp as f64 / (tp + fp) as f64));
            prev_tp = tp;
            // Only the positive runs this threshold advanced add a term (in run order).
            let mut bits = changed & ((1u32 << runs) - 1);
            while bits != 0 {
                let k = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let (rtp, rfp) = (at[k], at[runs + k]);
                if rtp > run_prev_tp[k] {
                    let rnp = pos[k].len() as f64;
                    run_ap[k].add(
                        (rtp - run_prev_tp[k]) as f64 / rnp * (rtp as f64 / (rtp + rfp) as f64),
                    );
                    run_prev_tp[k] = rtp;
                }
            }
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
    let run_ap: Vec<Option<f64>> = (0..runs)
        .map(|k| (!pos[k].is_empty()).then(|| 100.0 * run_ap[k].value()))
        .collect();
    if nn == 0 {
        return (m, run_ap); // sklearn: FPR undefined without negatives
    }
    if let [Some(_), Some(last)] = window {
        roc.keep(last); // the last point is always kept (a lone point was kept as the first)
    }
    m.auroc = Some(100.0 * roc.auc.value());
    if let Some((f, t)) = roc.fpr95 {
        m.fpr95 = Some(100.0 * f);
        m.threshold = Some(score_of(t) as f64);
    }
    (m, run_ap)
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

    #[test]
    fn bucket_sort_sorts_like_the_standard_sort() {
        // Spread, clustered and all-equal keys, above and below the bucketing threshold.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let cases: Vec<Vec<u32>> = vec![
            (0..300_000)
                .map(|_| key((next() >> 40) as f32 / 16_777_216.0))
                .collect(),
            (0..300_000)
                .map(|_| key(((next() >> 60) as f32) / 4.0))
                .collect(),
            vec![key(0.5); 270_000],
            (0..1000).map(|_| next() as u32).collect(),
            (0..400_000).map(|_| next() as u32).collect(),
        ];
        for mut v in cases {
            let mut want = v.clone();
            want.sort_unstable();
            sort_keys(&mut v);
            assert_eq!(v, want);
        }
    }

    #[test]
    fn per_run_ap_is_the_pair_alone_to_the_bit() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        // Three bins with ties (scores on a 1/64 grid), one without positives.
        let mut pos: Vec<Vec<u32>> = Vec::new();
        let mut neg: Vec<Vec<u32>> = Vec::new();
        for (np, nn) in [(40, 900), (0, 300), (25, 0), (70, 2000)] {
            let mut draw = |n: usize, bias: u64| -> Vec<u32> {
                let mut v: Vec<u32> = (0..n)
                    .map(|_| key(((next() % 64 + bias) as f32 / 64.0).min(1.0)))
                    .collect();
                sort_keys(&mut v);
                v
            };
            pos.push(draw(np, 16));
            neg.push(draw(nn, 0));
        }
        let p: Vec<&[u32]> = pos.iter().map(Vec::as_slice).collect();
        let n: Vec<&[u32]> = neg.iter().map(Vec::as_slice).collect();
        let (pooled, per_run) = point_metrics_by_run(&p, &n, true);
        assert_eq!(pooled, point_metrics(&p, &n));
        for k in 0..p.len() {
            let alone = point_metrics(&p[k..k + 1], &n[k..k + 1]).ap;
            assert_eq!(
                per_run[k].map(f64::to_bits),
                alone.map(f64::to_bits),
                "run {k}"
            );
        }
        assert_eq!(per_run[1], None);
        assert!(per_run[2].is_some());
    }
}
