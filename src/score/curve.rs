//! Point-level metrics exactly as scikit-learn computes them (`roc_curve` with its default
//! `drop_intermediate=True`, `auc`, `average_precision_score`), on float32 scores as the STU
//! script casts them. A pooled point costs 4 bytes: the low 18 bits of its key above its tag (its
//! side and range bin), in the bucket its top 14 bits pick (`buckets`).

use serde::Serialize;

use super::buckets::{for_each_sorted_bucket, Buckets};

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

/// At most this many runs on each side (the five range bins fit): a key's run and side travel
/// with it through the sort in 4 bits.
pub const MAX_RUNS: usize = 8;

/// Bit of a tag marking a positive; the low 3 bits are the run.
const POSITIVE: u64 = 8;

/// The tag of a key on side `positive` in run `run` (below [`MAX_RUNS`]).
#[inline]
pub fn tag(positive: bool, run: u8) -> u8 {
    (u8::from(positive) * POSITIVE as u8) | run
}

/// Whether a point of this tag is a positive.
pub fn is_positive(tag: u8) -> bool {
    u64::from(tag) & POSITIVE != 0
}

/// AUROC, FPR@95 (first ROC point with TPR > 0.95), its threshold, and AP.
pub fn point_metrics(pos: &[&[u32]], neg: &[&[u32]]) -> PointMetrics {
    point_metrics_by_run(pos, neg, false).0
}

/// [`point_metrics`] of the pooled runs (in any order) and, with `per_run` (paired runs:
/// `pos[k]` and `neg[k]` are one range bin), the AP of each pair, from the same pass over the
/// thresholds. A pair's AP adds the same terms in the same order as [`point_metrics`] of the
/// pair alone, so it is the same number to the bit.
pub fn point_metrics_by_run(
    pos: &[&[u32]],
    neg: &[&[u32]],
    per_run: bool,
) -> (PointMetrics, Vec<Option<f64>>) {
    let (m, run_ap, _) = runs_pass(pos, neg, per_run);
    (m, run_ap)
}

/// [`point_metrics_by_run`] of tagged keys kept by bucket, in parts (a pool's, in any order),
/// `per_tag[t]` of them tagged `t`: the pooled metrics and the AP of each of the first `runs`
/// runs.
pub fn bucketed_metrics(
    parts: &[&Buckets],
    per_tag: &[u64; 16],
    runs: usize,
) -> (PointMetrics, Vec<Option<f64>>) {
    assert!(runs <= MAX_RUNS, "at most {MAX_RUNS} runs a side");
    let (m, run_ap, _) = curve_pass(parts, per_tag, runs);
    (m, run_ap)
}

/// [`point_metrics_by_run`], with the number of ROC points drop_intermediate kept, for the
/// tests' oracle.
fn runs_pass(
    pos: &[&[u32]],
    neg: &[&[u32]],
    per_run: bool,
) -> (PointMetrics, Vec<Option<f64>>, u64) {
    assert!(
        pos.len() <= MAX_RUNS && neg.len() <= MAX_RUNS,
        "at most {MAX_RUNS} runs a side"
    );
    let runs = if per_run {
        assert_eq!(pos.len(), neg.len(), "per-run metrics need paired runs");
        pos.len()
    } else {
        0
    };
    let tagged = (pos.iter().enumerate())
        .map(|(k, r)| (*r, tag(true, k as u8)))
        .chain(
            neg.iter()
                .enumerate()
                .map(|(k, r)| (*r, tag(false, k as u8))),
        );
    let (mut keys, mut per_tag) = (Buckets::default(), [0u64; 16]);
    for (r, t) in tagged {
        per_tag[t as usize] += r.len() as u64;
        keys.extend(r, &vec![t; r.len()]);
    }
    curve_pass(&[&keys], &per_tag, runs)
}

/// The pass over every key of `parts`, `per_tag[t]` of them tagged `t`; the AP of each of
/// the first `runs` runs; and the number of ROC points drop_intermediate kept (0 without
/// negatives).
fn curve_pass(
    parts: &[&Buckets],
    per_tag: &[u64; 16],
    runs: usize,
) -> (PointMetrics, Vec<Option<f64>>, u64) {
    let np = per_tag[POSITIVE as usize..].iter().sum::<u64>();
    let nn = per_tag[..POSITIVE as usize].iter().sum::<u64>();
    let mut m = PointMetrics {
        auroc: None,
        fpr95: None,
        ap: None,
        threshold: None,
        positives: np,
        negatives: nn,
    };
    if np == 0 {
        return (m, vec![None; runs], 0);
    }
    let mut walk = Walk::new(np, nn, per_tag[POSITIVE as usize..][..runs].to_vec());
    for_each_sorted_bucket(parts, |high, keys| walk.walk(keys, |p| high | u64::from(p)));
    let Walk {
        ap,
        run_ap,
        run_len,
        mut roc,
        window,
        ..
    } = walk;
    m.ap = Some(100.0 * ap.value());
    let run_ap: Vec<Option<f64>> = (0..runs)
        .map(|k| (run_len[k] > 0).then(|| 100.0 * run_ap[k].value()))
        .collect();
    if nn == 0 {
        return (m, run_ap, 0); // sklearn: FPR undefined without negatives
    }
    window.finish(&mut roc);
    m.auroc = Some(100.0 * roc.auc.value());
    if let Some((f, t)) = roc.fpr95 {
        m.fpr95 = Some(100.0 * f);
        m.threshold = Some(score_of(t) as f64);
    }
    (m, run_ap, roc.kept)
}

/// The pass over the distinct thresholds (sklearn's `_binary_clf_curve`), in constant memory:
/// AP = Σ (R_k − R_{k−1}) P_k over all of them, and the ROC with sklearn's drop_intermediate,
/// decided on a sliding window of three raw points; each run's AP from its own counts.
struct Walk {
    tp: u64,
    fp: u64,
    /// Keys seen so far by tag (side and run); `tp` and `fp` are their sums by side, kept
    /// apart for the pass's hot loop.
    seen: [u64; 16],
    ap: Sum,
    prev_tp: u64,
    run_ap: Vec<Sum>,
    run_prev_tp: Vec<u64>,
    run_len: Vec<u64>,
    roc: Roc,
    window: RocWindow,
}

impl Walk {
    fn new(np: u64, nn: u64, run_len: Vec<u64>) -> Self {
        let runs = run_len.len();
        Walk {
            tp: 0,
            fp: 0,
            seen: [0; 16],
            ap: Sum::default(),
            prev_tp: 0,
            run_ap: (0..runs).map(|_| Sum::default()).collect(),
            run_prev_tp: vec![0; runs],
            run_len,
            roc: Roc {
                np,
                nn,
                auc: Sum::default(),
                last: (0.0, 0.0),
                fpr95: None,
                kept: 0,
            },
            window: RocWindow::default(),
        }
    }

    /// Keys that `tagged` turns into `key << 4 | tag`, in ascending order, all of each key
    /// among them.
    #[inline(always)]
    fn walk<T: Copy>(&mut self, keys: &[T], tagged: impl Fn(T) -> u64) {
        let at = |i: usize| tagged(keys[i]);
        let mut i = 0;
        while i < keys.len() {
            // On a straight stretch of single negatives, every point between the stretch's
            // ends is one drop_intermediate drops: only the counts and the window's last two
            // points move (nearly every threshold of a real method's curve is one).
            if self.window.on_unit_negative_step() {
                let start = i;
                while i < keys.len()
                    && at(i) & POSITIVE == 0
                    && (i + 1 == keys.len() || at(i + 1) >> 4 != at(i) >> 4)
                {
                    self.seen[(at(i) & 15) as usize] += 1;
                    i += 1;
                }
                if i > start {
                    self.fp += (i - start) as u64;
                    let before = (i - start >= 2).then(|| (at(i - 2) >> 4) as u32);
                    self.window
                        .slide_negatives(self.fp, self.tp, before, (at(i - 1) >> 4) as u32);
                    continue;
                }
            }
            let key = at(i) >> 4;
            let tp_before = self.tp;
            loop {
                let tag = at(i) & 15;
                self.seen[tag as usize] += 1;
                let positive = tag >> 3;
                self.tp += positive;
                self.fp += 1 - positive;
                i += 1;
                if i == keys.len() || at(i) >> 4 != key {
                    break;
                }
            }
            if self.tp > tp_before {
                self.positives_at_threshold();
            }
            self.window
                .point((self.fp, self.tp, key as u32), &mut self.roc);
        }
    }

    /// The AP terms of a threshold that added positives: the pooled one, and each run's whose
    /// positives it advanced (in run order).
    fn positives_at_threshold(&mut self) {
        let (tp, fp) = (self.tp, self.fp);
        self.ap
            .add((tp - self.prev_tp) as f64 / self.roc.np as f64 * (tp as f64 / (tp + fp) as f64));
        self.prev_tp = tp;
        for k in 0..self.run_ap.len() {
            let (rtp, rfp) = (self.seen[POSITIVE as usize + k], self.seen[k]);
            let before = self.run_prev_tp[k];
            if rtp > before {
                self.run_ap[k].add(
                    (rtp - before) as f64 / self.run_len[k] as f64
                        * (rtp as f64 / (rtp + rfp) as f64),
                );
                self.run_prev_tp[k] = rtp;
            }
        }
    }
}

/// sklearn's drop_intermediate on the raw curve, a point at a time: the first and last points
/// stay, and a point between goes when both fps and tps have zero second difference around
/// it (both only grow, so the differences are compared unsigned).
#[derive(Default)]
struct RocWindow {
    seen: u8,
    a: (u64, u64, u32),
    b: (u64, u64, u32),
}

impl RocWindow {
    #[inline]
    fn point(&mut self, q: (u64, u64, u32), roc: &mut Roc) {
        match self.seen {
            2 => {
                let (a, b) = (self.a, self.b);
                if q.0 - b.0 != b.0 - a.0 || q.1 - b.1 != b.1 - a.1 {
                    roc.keep(b);
                }
                self.a = b;
            }
            0 => {
                roc.keep(q);
                self.seen = 1;
            }
            _ => {
                self.a = self.b;
                self.seen = 2;
            }
        }
        self.b = q;
    }

    /// Whether the last step was one negative (fps +1, tps +0) between two points past the
    /// first: a next point one more negative on is then dropped.
    #[inline]
    fn on_unit_negative_step(&self) -> bool {
        self.seen == 2 && self.b.0 - self.a.0 == 1 && self.b.1 == self.a.1
    }

    /// After [`RocWindow::on_unit_negative_step`], as `point` of single negatives one after
    /// another ending at `(fp, tp, last)` (`before`: the key of the one before the last, None
    /// for a stretch of one): each drops the point before it, none is kept.
    #[inline]
    fn slide_negatives(&mut self, fp: u64, tp: u64, before: Option<u32>, last: u32) {
        self.a = match before {
            Some(k) => (fp - 1, tp, k),
            None => self.b,
        };
        self.b = (fp, tp, last);
    }

    /// The last point (a lone point was kept as the first).
    fn finish(&self, roc: &mut Roc) {
        if self.seen == 2 {
            roc.keep(self.b);
        }
    }
}

/// The kept ROC points, folded into the trapezoidal AUC (from roc_curve's prepended (0, 0))
/// and the first point with TPR > 0.95.
struct Roc {
    np: u64,
    nn: u64,
    auc: Sum,
    last: (f64, f64),
    fpr95: Option<(f64, u32)>,
    /// Points kept.
    kept: u64,
}

impl Roc {
    fn keep(&mut self, (fp, tp, t): (u64, u64, u32)) {
        if self.nn == 0 {
            return;
        }
        self.kept += 1;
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
pub(super) mod tests {
    use super::*;

    /// A reproducible stream of test draws.
    pub(in crate::score) fn xorshift(mut state: u64) -> impl FnMut() -> u64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        }
    }

    fn metrics(scores: &[f32], labels: &[u8]) -> PointMetrics {
        let pos: Vec<u32> = scores
            .iter()
            .zip(labels)
            .filter(|(_, l)| **l == 1)
            .map(|(s, _)| key(*s))
            .collect();
        let neg: Vec<u32> = scores
            .iter()
            .zip(labels)
            .filter(|(_, l)| **l == 0)
            .map(|(s, _)| key(*s))
            .collect();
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
    fn per_run_ap_is_the_pair_alone_to_the_bit() {
        let mut next = xorshift(0x2545_f491_4f6c_dd1du64);
        // Three bins with ties (scores on a 1/64 grid), one without positives.
        let mut pos: Vec<Vec<u32>> = Vec::new();
        let mut neg: Vec<Vec<u32>> = Vec::new();
        for (np, nn) in [(40, 900), (0, 300), (25, 0), (70, 2000)] {
            let mut draw = |n: usize, bias: u64| -> Vec<u32> {
                (0..n)
                    .map(|_| key(((next() % 64 + bias) as f32 / 64.0).min(1.0)))
                    .collect()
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

    /// sklearn's `_binary_clf_curve`, `roc_curve(drop_intermediate=True)`, `auc` and
    /// `average_precision_score` written out on the pooled points, fully sorted, as arrays: the
    /// oracle for the chunked pass (only the sum's compensation and the terms are shared).
    fn sklearn_on_arrays(pos: &[Vec<u32>], neg: &[Vec<u32>]) -> (PointMetrics, u64) {
        let mut all: Vec<(u32, bool)> = pos.iter().flatten().map(|&k| (k, true)).collect();
        all.extend(neg.iter().flatten().map(|&k| (k, false)));
        all.sort_unstable();
        let (np, nn) = (
            all.iter().filter(|p| p.1).count() as u64,
            all.iter().filter(|p| !p.1).count() as u64,
        );
        // Distinct thresholds: the last index of each group of equal keys.
        let (mut fps, mut tps, mut thr) = (Vec::new(), Vec::new(), Vec::new());
        let (mut tp, mut fp) = (0u64, 0u64);
        for (i, &(k, p)) in all.iter().enumerate() {
            if p {
                tp += 1
            } else {
                fp += 1
            }
            if i + 1 == all.len() || all[i + 1].0 != k {
                fps.push(fp);
                tps.push(tp);
                thr.push(k);
            }
        }
        let mut ap = Sum::default();
        let mut prev = 0u64;
        for i in 0..tps.len() {
            if tps[i] > prev {
                ap.add(
                    (tps[i] - prev) as f64 / np as f64 * (tps[i] as f64 / (tps[i] + fps[i]) as f64),
                );
                prev = tps[i];
            }
        }
        let n = fps.len();
        let keep: Vec<usize> = (0..n)
            .filter(|&i| {
                i == 0
                    || i == n - 1
                    || fps[i + 1] + fps[i - 1] != 2 * fps[i]
                    || tps[i + 1] + tps[i - 1] != 2 * tps[i]
            })
            .collect();
        let mut auc = Sum::default();
        let (mut pf, mut pt) = (0.0, 0.0);
        let mut fpr95 = None;
        for &i in &keep {
            let (f, r) = (fps[i] as f64 / nn as f64, tps[i] as f64 / np as f64);
            auc.add((f - pf) * (r + pt) / 2.0);
            if fpr95.is_none() && r > 0.95 {
                fpr95 = Some((f, thr[i]));
            }
            (pf, pt) = (f, r);
        }
        let m = PointMetrics {
            auroc: Some(100.0 * auc.value()),
            fpr95: fpr95.map(|(f, _)| 100.0 * f),
            ap: Some(100.0 * ap.value()),
            threshold: fpr95.map(|(_, t)| score_of(t) as f64),
            positives: np,
            negatives: nn,
        };
        (m, keep.len() as u64)
    }

    #[test]
    fn the_pass_is_sklearn_on_the_pooled_arrays_to_the_bit() {
        let mut next = xorshift(0x853c_49e6_748f_ea9bu64);
        let bits = |m: PointMetrics| {
            (
                m.auroc.map(f64::to_bits),
                m.fpr95.map(f64::to_bits),
                m.ap.map(f64::to_bits),
                m.threshold.map(f64::to_bits),
                m.positives,
                m.negatives,
            )
        };
        // Coarse grids give ties within and across runs; fine ones give long negative stretches
        // (walked as stretches); a 1/4096 grid, stretches broken by ties and positives. The
        // last cases fill their buckets' chunks many times over.
        for (case, grid) in [4u64, 64, 4096, 1 << 20]
            .into_iter()
            .cycle()
            .take(20)
            .enumerate()
        {
            let runs = 1 + case % 5;
            let big = usize::from(case >= 16);
            let mut draw = |n: usize, bias: u64| -> Vec<u32> {
                (0..n)
                    .map(|_| key(((next() % grid + bias) as f32 / grid as f32).min(1.5)))
                    .collect()
            };
            let sizes: Vec<(usize, usize)> = (0..runs)
                .map(|r| {
                    (
                        (r * 37 + case * 11) % 90 + big * 900,
                        50 + (r * 997 + case * 131) % 3000 + big * 90_000,
                    )
                })
                .collect();
            let pos: Vec<Vec<u32>> = sizes.iter().map(|&(p, _)| draw(p, grid / 8)).collect();
            let neg: Vec<Vec<u32>> = sizes.iter().map(|&(_, n)| draw(n, 0)).collect();
            if pos.iter().all(Vec::is_empty) {
                continue;
            }
            let (want, want_kept) = sklearn_on_arrays(&pos, &neg);
            let p: Vec<&[u32]> = pos.iter().map(Vec::as_slice).collect();
            let n: Vec<&[u32]> = neg.iter().map(Vec::as_slice).collect();
            let (got, run_ap, kept) = runs_pass(&p, &n, true);
            assert_eq!(bits(got), bits(want), "case {case}, grid {grid}");
            // Each run's AP is the oracle's on the pair alone.
            for (k, ap) in run_ap.iter().enumerate() {
                let pair = (!pos[k].is_empty())
                    .then(|| sklearn_on_arrays(&pos[k..=k], &neg[k..=k]).0.ap.unwrap());
                assert_eq!(
                    ap.map(f64::to_bits),
                    pair.map(f64::to_bits),
                    "case {case}, run {k}"
                );
            }
            // The same ROC points kept: on a level stretch a point kept or dropped wrongly
            // changes the sums by rounding at most, which the bits above may not show.
            assert_eq!(kept, want_kept, "case {case}, grid {grid}");
        }
    }
}
