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
    sort_keys_with(v, &mut Vec::new());
}

/// [`sort_keys`] with a scratch buffer kept from call to call (its pages are touched once).
pub fn sort_keys_with(v: &mut [u32], scratch: &mut Vec<u32>) {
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
    scratch.clear();
    scratch.resize(v.len(), 0);
    let scattered = &mut scratch[..];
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

/// At most this many runs (the range bins' positive and negative runs, 10, fit).
pub const MAX_RUNS: usize = 16;

/// Keys per run in one chunk of [`MergedRuns`] (a chunk of the ten range-bin runs stays in
/// the second-level cache).
const CHUNK: usize = 4096;

/// AUROC, FPR@95 (first ROC point with TPR > 0.95), its threshold, and AP.
pub fn point_metrics(pos: &[&[u32]], neg: &[&[u32]]) -> PointMetrics {
    point_metrics_by_run(pos, neg, false).0
}

/// [`point_metrics`] of the pooled runs (each sorted ascending, i.e. scores descending) and,
/// with `per_run` (paired runs: `pos[k]` and `neg[k]` are one range bin), the AP of each pair,
/// from the same pass over the thresholds. A pair's AP adds the same terms in the same order as
/// [`point_metrics`] of the pair alone, so it is the same number to the bit.
pub fn point_metrics_by_run(
    pos: &[&[u32]],
    neg: &[&[u32]],
    per_run: bool,
) -> (PointMetrics, Vec<Option<f64>>) {
    point_metrics_in_chunks(pos, neg, per_run, CHUNK)
}

fn point_metrics_in_chunks(
    pos: &[&[u32]],
    neg: &[&[u32]],
    per_run: bool,
    chunk: usize,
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
    // One pass over the distinct thresholds (sklearn's `_binary_clf_curve`), in constant
    // memory: AP = Σ (R_k − R_{k−1}) P_k over all of them, and the ROC with sklearn's
    // drop_intermediate, decided on a sliding window of three raw points. Between two
    // positive scores only fps grow: those stretches of negatives, nearly every threshold of
    // a real method, run in a loop of their own.
    let mut ap = Sum::default();
    let mut run_ap: Vec<Sum> = (0..runs).map(|_| Sum::default()).collect();
    // Keys of run k at or above the threshold; a negative run's count is caught up only at
    // the thresholds where its positive run adds a term.
    let mut run_tp = vec![0usize; runs];
    let mut run_fp = vec![0usize; runs];
    let mut roc = Roc {
        np,
        nn,
        auc: Sum::default(),
        last: (0.0, 0.0),
        fpr95: None,
    };
    let mut window = RocWindow::default();
    let mut positives = MergedRuns::new(pos, chunk);
    let mut negatives = MergedRuns::new(neg, chunk);
    let (mut tp, mut fp) = (0u64, 0u64);
    loop {
        let next_positive = positives.rest().first().copied();
        let bound = next_positive.map_or(u64::MAX, u64::from);
        loop {
            let rest = negatives.rest();
            if rest.is_empty() {
                break;
            }
            let mut i = 0;
            while i < rest.len() && u64::from(rest[i]) < bound {
                let (t, first) = (rest[i], i);
                i += 1;
                while i < rest.len() && rest[i] == t {
                    i += 1;
                }
                fp += (i - first) as u64;
                window.point((fp, tp, t), &mut roc);
            }
            let reached = i < rest.len();
            negatives.next += i;
            if reached {
                break;
            }
        }
        let Some(t) = next_positive else { break };
        let advanced = positives.take_equal(t);
        tp += advanced;
        fp += negatives.take_equal(t);
        ap.add(advanced as f64 / np as f64 * (tp as f64 / (tp + fp) as f64));
        for k in 0..runs {
            let (p, n) = (pos[k], neg[k]);
            let before = run_tp[k];
            let rtp = before + p[before..].iter().take_while(|&&x| x == t).count();
            if rtp > before {
                let rfp = run_fp[k] + n[run_fp[k]..].iter().take_while(|&&x| x <= t).count();
                run_tp[k] = rtp;
                run_fp[k] = rfp;
                run_ap[k].add(
                    (rtp - before) as f64 / p.len() as f64 * (rtp as f64 / (rtp + rfp) as f64),
                );
            }
        }
        window.point((fp, tp, t), &mut roc);
    }
    m.ap = Some(100.0 * ap.value());
    let run_ap: Vec<Option<f64>> = (0..runs)
        .map(|k| (!pos[k].is_empty()).then(|| 100.0 * run_ap[k].value()))
        .collect();
    if nn == 0 {
        return (m, run_ap); // sklearn: FPR undefined without negatives
    }
    window.finish(&mut roc);
    m.auroc = Some(100.0 * roc.auc.value());
    if let Some((f, t)) = roc.fpr95 {
        m.fpr95 = Some(100.0 * f);
        m.threshold = Some(score_of(t) as f64);
    }
    (m, run_ap)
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

/// Sorted runs read as one sorted stream, a cache-sized chunk at a time: every chunk holds all
/// the keys up to a bound from every run (so equal keys never straddle two chunks), merged
/// pairwise without branches. The pooled scores are never copied whole: a point costs 4 bytes.
struct MergedRuns<'a> {
    runs: Vec<&'a [u32]>,
    at: Vec<usize>,
    chunk: usize,
    buf: Vec<u32>,
    scratch: Vec<u32>,
    /// The next key of `buf` to hand out.
    next: usize,
}

impl<'a> MergedRuns<'a> {
    fn new(runs: &[&'a [u32]], chunk: usize) -> Self {
        let runs: Vec<&[u32]> = runs.iter().copied().filter(|r| !r.is_empty()).collect();
        assert!(runs.len() <= MAX_RUNS, "at most {MAX_RUNS} runs");
        MergedRuns {
            at: vec![0; runs.len()],
            runs,
            chunk: chunk.max(1),
            buf: Vec::new(),
            scratch: Vec::new(),
            next: 0,
        }
    }

    /// The current chunk from `next` on, refilled when it is used up; empty at the end.
    fn rest(&mut self) -> &[u32] {
        if self.next == self.buf.len() {
            self.refill();
        }
        &self.buf[self.next..]
    }

    /// Hand out the keys equal to `t` at the front (0 if the next key is another); equal keys
    /// are all in one chunk.
    fn take_equal(&mut self, t: u32) -> u64 {
        let n = self.rest().iter().take_while(|&&k| k == t).count();
        self.next += n;
        n as u64
    }

    fn refill(&mut self) {
        self.buf.clear();
        self.next = 0;
        // The bound: the smallest of each unfinished run's key `chunk` ahead (or its last).
        let Some(bound) = self
            .runs
            .iter()
            .zip(&self.at)
            .filter(|(r, &a)| a < r.len())
            .map(|(r, &a)| r[(a + self.chunk - 1).min(r.len() - 1)])
            .min()
        else {
            return;
        };
        let mut parts: [&[u32]; MAX_RUNS] = [&[]; MAX_RUNS];
        for (k, (r, a)) in self.runs.iter().zip(self.at.iter_mut()).enumerate() {
            let part = &r[*a..];
            parts[k] = &part[..gallop_past(part, bound)];
            *a += parts[k].len();
        }
        // Shortest first: each merge moves what was merged before again.
        let parts = &mut parts[..self.runs.len()];
        parts.sort_unstable_by_key(|p| p.len());
        for part in parts.iter().filter(|p| !p.is_empty()) {
            if self.buf.is_empty() {
                self.buf.extend_from_slice(part);
            } else {
                merge_two(&self.buf, part, &mut self.scratch);
                std::mem::swap(&mut self.buf, &mut self.scratch);
            }
        }
    }
}

/// How many keys at the front of `run` (ascending) are at most `bound`: an exponential search
/// from the front, so only the keys near it are touched (a binary search over the whole run
/// misses the cache on every step).
fn gallop_past(run: &[u32], bound: u32) -> usize {
    let mut end = 1;
    while end < run.len() && run[end - 1] <= bound {
        end *= 2;
    }
    let start = end / 2;
    let end = end.min(run.len());
    start + run[start..end].partition_point(|&k| k <= bound)
}

/// `a` and `b` (each ascending) merged into `out` without a branch on the keys, from both
/// ends at once: the smallest half from the front, the largest from the back, two independent
/// chains of loads and compares instead of one. Each end reads past an exhausted input as a
/// key no finite score has (0 and `u32::MAX` are NaNs).
fn merge_two(a: &[u32], b: &[u32], out: &mut Vec<u32>) {
    let n = a.len() + b.len();
    out.clear();
    out.resize(n, 0);
    let (mut i, mut j) = (0usize, 0usize);
    let (mut ia, mut jb) = (a.len(), b.len());
    let (front, back) = out.split_at_mut(n / 2);
    let m = back.len();
    for k in 0..m {
        // Back: the largest of what is left (b's on a tie, so each end takes its own).
        let x = if ia > 0 { a[ia - 1] } else { 0 };
        let y = if jb > 0 { b[jb - 1] } else { 0 };
        let take_a = usize::from(x > y);
        back[m - 1 - k] = x.max(y);
        ia -= take_a;
        jb -= 1 - take_a;
        if k < front.len() {
            let x = a.get(i).copied().unwrap_or(u32::MAX);
            let y = b.get(j).copied().unwrap_or(u32::MAX);
            let take_a = usize::from(x <= y);
            front[k] = x.min(y);
            i += take_a;
            j += 1 - take_a;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproducible stream of test draws.
    fn xorshift(mut state: u64) -> impl FnMut() -> u64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        }
    }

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
        let mut next = xorshift(0x9e37_79b9_7f4a_7c15u64);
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
        let mut next = xorshift(0x2545_f491_4f6c_dd1du64);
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

    /// sklearn's `_binary_clf_curve`, `roc_curve(drop_intermediate=True)`, `auc` and
    /// `average_precision_score` written out on the pooled points, fully sorted, as arrays: the
    /// oracle for the chunked pass (only the sum's compensation and the terms are shared).
    fn sklearn_on_arrays(pos: &[Vec<u32>], neg: &[Vec<u32>]) -> PointMetrics {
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
        PointMetrics {
            auroc: Some(100.0 * auc.value()),
            fpr95: fpr95.map(|(f, _)| 100.0 * f),
            ap: Some(100.0 * ap.value()),
            threshold: fpr95.map(|(_, t)| score_of(t) as f64),
            positives: np,
            negatives: nn,
        }
    }

    #[test]
    fn chunked_pass_is_sklearn_on_the_pooled_arrays_to_the_bit() {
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
        // Coarse grids give ties within and across runs; fine ones give long negative stretches.
        for (case, grid) in [4u64, 64, 1 << 20].into_iter().cycle().take(12).enumerate() {
            let runs = 1 + case % 5;
            let mut draw = |n: usize, bias: u64| -> Vec<u32> {
                let mut v: Vec<u32> = (0..n)
                    .map(|_| key(((next() % grid + bias) as f32 / grid as f32).min(1.5)))
                    .collect();
                sort_keys(&mut v);
                v
            };
            let sizes: Vec<(usize, usize)> = (0..runs)
                .map(|r| {
                    (
                        (r * 37 + case * 11) % 90,
                        50 + (r * 997 + case * 131) % 3000,
                    )
                })
                .collect();
            let pos: Vec<Vec<u32>> = sizes.iter().map(|&(p, _)| draw(p, grid / 8)).collect();
            let neg: Vec<Vec<u32>> = sizes.iter().map(|&(_, n)| draw(n, 0)).collect();
            if pos.iter().all(Vec::is_empty) {
                continue;
            }
            let want = sklearn_on_arrays(&pos, &neg);
            let p: Vec<&[u32]> = pos.iter().map(Vec::as_slice).collect();
            let n: Vec<&[u32]> = neg.iter().map(Vec::as_slice).collect();
            for chunk in [1, 2, 3, 17, CHUNK] {
                let (got, _) = point_metrics_in_chunks(&p, &n, true, chunk);
                assert_eq!(
                    bits(got),
                    bits(want),
                    "case {case}, grid {grid}, chunk {chunk}"
                );
            }
        }
    }
}
