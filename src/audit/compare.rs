//! Inserted objects against real ones, cue by cue and all cues at once.
//!
//! The two sets are matched in range first: objects are binned by their median range
//! (`RANGE_BIN_M`), and in each bin the real objects weigh as many as the inserted ones there
//! (inserted objects in a bin without a real object are left out, and counted). A cue far
//! from the sensor is not then judged against objects near it. Each cue's AUROC is the
//! weighted Mann–Whitney statistic (ties half), reported in its better direction (0.5: the cue
//! tells nothing; 1: it separates them). The combined classifier is an L2-regularised logistic
//! regression on the standardised cues (the log-scale ones as log10), cross-validated by scan:
//! the scans in key order are dealt into `FOLDS` folds, each fold scored by the model fitted on
//! the others, and the out-of-fold scores give its AUROC (not oriented: below 0.5 it learned
//! nothing). Everything is in a fixed order, so the numbers are the same on every run.

use serde::Serialize;

use super::interval::{self, AurocInterval};
use super::objects::{cues, Cue, ObjectCues};

pub const RANGE_BIN_M: f64 = 10.0;
pub const FOLDS: usize = 5;
/// The logistic regression's L2 penalty on the standardised weights (not the intercept).
const L2: f64 = 1.0;
const NEWTON_STEPS: usize = 50;

/// One cue compared.
#[derive(Debug, Clone, Serialize)]
pub struct CueComparison {
    pub cue: String,
    pub what: String,
    /// Weighted medians.
    pub inserted_median: Option<f64>,
    pub real_median: Option<f64>,
    /// In [0.5, 1]: how well the cue alone tells an inserted object from a real one.
    pub auroc: Option<f64>,
    /// Its 95 % interval over resamples of the scans (the same direction; `interval`), absent
    /// for fewer than `interval::MIN_BLOCKS` scans.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auroc_interval: Option<AurocInterval>,
    /// "higher" or "lower": which way inserted objects lie.
    pub inserted_are: String,
    /// In [0.5, 1]: how well the distance of the cue from the real objects' median alone tells
    /// them apart (inserted objects all alike, or more varied than real ones, with the same
    /// median: a spread the one-sided AUROC and the linear classifier do not see).
    pub spread_auroc: Option<f64>,
    /// Objects with the cue defined: inserted, real.
    pub objects: [usize; 2],
}

/// The cues combined.
#[derive(Debug, Clone, Serialize)]
pub struct Combined {
    pub model: String,
    pub folds: usize,
    pub auroc: Option<f64>,
    /// The out-of-fold scores' AUROC over resamples of the scans (the models as fitted once).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auroc_interval: Option<AurocInterval>,
}

/// Each object's weight: 1 for an inserted object in a bin with a real one, the bin's
/// inserted-over-real count for a real one, 0 otherwise.
pub fn range_weights(objects: &[ObjectCues]) -> Vec<f64> {
    drawn_weights(objects, &vec![1.0; objects.len()])
}

/// [`range_weights`] of a resample in which object i was drawn `times[i]` times (its scan's
/// draws): the bins' counts are of the draws, and each object weighs its draws times its
/// weight.
fn drawn_weights(objects: &[ObjectCues], times: &[f64]) -> Vec<f64> {
    let bin = |o: &ObjectCues| (o.range_m / RANGE_BIN_M).floor().max(0.0) as usize;
    let bins = objects.iter().map(|o| bin(o) + 1).max().unwrap_or(0);
    let (mut ins, mut real) = (vec![0.0; bins], vec![0.0; bins]);
    for (o, &t) in objects.iter().zip(times) {
        if o.inserted {
            ins[bin(o)] += t;
        } else {
            real[bin(o)] += t;
        }
    }
    (objects.iter().zip(times))
        .map(|(o, &t)| {
            let b = bin(o);
            match (o.inserted, real[b]) {
                (_, 0.0) => 0.0,
                (true, _) => t,
                (false, r) => t * ins[b] / r,
            }
        })
        .collect()
}

/// The number of blocks the objects' scans (in key order) form, and each object's block
/// (`interval::block_of`): an object is drawn as many times as its scan's block is.
fn scan_blocks(objects: &[ObjectCues]) -> (usize, Vec<usize>) {
    let mut scans: Vec<&str> = objects.iter().map(|o| o.scan.as_str()).collect();
    scans.sort_unstable();
    scans.dedup();
    let (n, blocks) = (scans.len(), scans.len().min(interval::MAX_BLOCKS));
    let block = (objects.iter())
        .map(|o| interval::block_of(scans.binary_search(&o.scan.as_str()).unwrap(), n, blocks))
        .collect();
    (blocks, block)
}

/// The interval of `statistic(weights)`, the objects' range weights of each resample of the
/// scans.
fn over_resamples(
    objects: &[ObjectCues],
    mut statistic: impl FnMut(&[f64]) -> Option<f64>,
) -> Option<AurocInterval> {
    let (blocks, block) = scan_blocks(objects);
    interval::interval_over_resamples(blocks, |drawn| {
        let times: Vec<f64> = block.iter().map(|&b| drawn[b]).collect();
        statistic(&drawn_weights(objects, &times))
    })
}

/// Weighted AUROC of `positive` against the rest, ties counting half; None without weight on
/// either side.
pub fn weighted_auroc(samples: &mut [(f64, bool, f64)]) -> Option<f64> {
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut below, mut area, mut pos, mut neg) = (0.0, 0.0, 0.0, 0.0);
    let mut k = 0;
    while k < samples.len() {
        let v = samples[k].0;
        let (mut p, mut n) = (0.0, 0.0);
        while k < samples.len() && samples[k].0 == v {
            if samples[k].1 {
                p += samples[k].2;
            } else {
                n += samples[k].2;
            }
            k += 1;
        }
        area += p * (below + 0.5 * n);
        below += n;
        pos += p;
        neg += n;
    }
    (pos > 0.0 && neg > 0.0).then(|| area / (pos * neg))
}

/// The weighted median (the first value at which half the weight is reached).
pub fn weighted_median(values: &mut [(f64, f64)]) -> Option<f64> {
    values.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = values.iter().map(|v| v.1).sum();
    let mut acc = 0.0;
    if total <= 0.0 {
        return None;
    }
    for (v, w) in values.iter() {
        acc += w;
        if *w > 0.0 && acc >= 0.5 * total {
            return Some(*v);
        }
    }
    None
}

/// The cue's value as compared: log10 for a log-scale cue.
fn feature(cue: &Cue, o: &ObjectCues) -> Option<f64> {
    let v = (cue.get)(o)?;
    Some(match cue.log_floor {
        Some(floor) => libm::log10(v.max(floor)),
        None => v,
    })
}

/// Each cue's comparison.
pub fn compare_cues(objects: &[ObjectCues], weights: &[f64]) -> Vec<CueComparison> {
    cues()
        .iter()
        .map(|cue| {
            let mut samples: Vec<(f64, bool, f64)> = (objects.iter().zip(weights))
                .filter(|(_, w)| **w > 0.0)
                .filter_map(|(o, &w)| Some((feature(cue, o)?, o.inserted, w)))
                .collect();
            let median_of = |inserted: bool| {
                let mut v: Vec<(f64, f64)> = (objects.iter().zip(weights))
                    .filter(|(o, _)| o.inserted == inserted)
                    .filter_map(|(o, &w)| Some(((cue.get)(o)?, w)))
                    .collect();
                weighted_median(&mut v)
            };
            let count = |inserted: bool| samples.iter().filter(|s| s.1 == inserted).count();
            let defined = [count(true), count(false)];
            let mut real: Vec<(f64, f64)> = (samples.iter())
                .filter(|s| !s.1)
                .map(|s| (s.0, s.2))
                .collect();
            let spread_auroc = weighted_median(&mut real).and_then(|m| {
                let mut off: Vec<(f64, bool, f64)> = samples
                    .iter()
                    .map(|s| ((s.0 - m).abs(), s.1, s.2))
                    .collect();
                weighted_auroc(&mut off).map(|a| a.max(1.0 - a))
            });
            let auroc = weighted_auroc(&mut samples);
            let higher = auroc.unwrap_or(0.5) >= 0.5;
            let auroc_interval = over_resamples(objects, |w| {
                let mut drawn: Vec<(f64, bool, f64)> = (objects.iter().zip(w))
                    .filter(|(_, w)| **w > 0.0)
                    .filter_map(|(o, &w)| Some((feature(cue, o)?, o.inserted, w)))
                    .collect();
                weighted_auroc(&mut drawn).map(|a| if higher { a } else { 1.0 - a })
            });
            CueComparison {
                cue: cue.name.into(),
                what: cue.what.into(),
                inserted_median: median_of(true),
                real_median: median_of(false),
                auroc: auroc.map(|a| a.max(1.0 - a)),
                auroc_interval,
                inserted_are: if higher { "higher" } else { "lower" }.into(),
                spread_auroc,
                objects: defined,
            }
        })
        .collect()
}

/// A logistic regression on standardised features.
struct Logistic {
    mean: Vec<f64>,
    sd: Vec<f64>,
    /// Per feature, then the intercept.
    beta: Vec<f64>,
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + libm::exp(-z))
}

impl Logistic {
    /// Fit on rows `x` (None: missing, imputed by the weighted mean), labels `y`, weights `w`.
    fn fit(x: &[Vec<Option<f64>>], y: &[bool], w: &[f64]) -> Self {
        let d = x.first().map_or(0, Vec::len);
        let (mut mean, mut sd) = (vec![0.0; d], vec![1.0; d]);
        for j in 0..d {
            let (mut s, mut sw) = (0.0, 0.0);
            for (row, &wi) in x.iter().zip(w) {
                if let Some(v) = row[j] {
                    s += wi * v;
                    sw += wi;
                }
            }
            mean[j] = if sw > 0.0 { s / sw } else { 0.0 };
            let mut ss = 0.0;
            for (row, &wi) in x.iter().zip(w) {
                if let Some(v) = row[j] {
                    ss += wi * (v - mean[j]).powi(2);
                }
            }
            let v = if sw > 0.0 { (ss / sw).sqrt() } else { 0.0 };
            sd[j] = if v > 1e-12 { v } else { 1.0 };
        }
        let mut model = Logistic {
            mean,
            sd,
            beta: vec![0.0; d + 1],
        };
        let rows: Vec<Vec<f64>> = x.iter().map(|r| model.standardise(r)).collect();
        for _ in 0..NEWTON_STEPS {
            let mut h = nalgebra::DMatrix::<f64>::zeros(d + 1, d + 1);
            let mut g = nalgebra::DVector::<f64>::zeros(d + 1);
            for j in 0..d {
                h[(j, j)] = L2;
                g[j] = -L2 * model.beta[j];
            }
            h[(d, d)] = 1e-9;
            for ((r, &yi), &wi) in rows.iter().zip(y).zip(w) {
                let p = sigmoid(model.score_standardised(r));
                let t = if yi { 1.0 } else { 0.0 };
                for a in 0..=d {
                    g[a] += wi * (t - p) * r[a];
                    for b in 0..=d {
                        h[(a, b)] += wi * p * (1.0 - p) * r[a] * r[b];
                    }
                }
            }
            let Some(step) = h.lu().solve(&g) else { break };
            for (b, s) in model.beta.iter_mut().zip(step.iter()) {
                *b += s;
            }
            if step.amax() < 1e-10 {
                break;
            }
        }
        model
    }

    /// Standardised features, then 1 for the intercept.
    fn standardise(&self, row: &[Option<f64>]) -> Vec<f64> {
        let mut r: Vec<f64> = (row.iter().enumerate())
            .map(|(j, v)| v.map_or(0.0, |v| (v - self.mean[j]) / self.sd[j]))
            .collect();
        r.push(1.0);
        r
    }

    fn score_standardised(&self, r: &[f64]) -> f64 {
        r.iter().zip(&self.beta).map(|(a, b)| a * b).sum()
    }

    fn score(&self, row: &[Option<f64>]) -> f64 {
        self.score_standardised(&self.standardise(row))
    }
}

/// Every cue at once, cross-validated by scan.
pub fn combined(objects: &[ObjectCues], weights: &[f64]) -> Combined {
    let cues = cues();
    let kept: Vec<usize> = (0..objects.len()).filter(|&i| weights[i] > 0.0).collect();
    let mut scans: Vec<&str> = kept.iter().map(|&i| objects[i].scan.as_str()).collect();
    scans.sort_unstable();
    scans.dedup();
    let folds = FOLDS.min(scans.len());
    let fold_of = |i: usize| scans.binary_search(&objects[i].scan.as_str()).unwrap() % folds.max(1);
    let row =
        |i: usize| -> Vec<Option<f64>> { cues.iter().map(|c| feature(c, &objects[i])).collect() };
    // (score, inserted, object index)
    let mut scored: Vec<(f64, bool, usize)> = Vec::new();
    for f in 0..folds {
        let (train, test): (Vec<usize>, Vec<usize>) = kept.iter().partition(|&&i| fold_of(i) != f);
        let both = [true, false]
            .iter()
            .all(|&c| train.iter().any(|&i| objects[i].inserted == c));
        if !both {
            continue;
        }
        let x: Vec<Vec<Option<f64>>> = train.iter().map(|&i| row(i)).collect();
        let y: Vec<bool> = train.iter().map(|&i| objects[i].inserted).collect();
        let w: Vec<f64> = train.iter().map(|&i| weights[i]).collect();
        let model = Logistic::fit(&x, &y, &w);
        scored.extend(
            test.iter()
                .map(|&i| (model.score(&row(i)), objects[i].inserted, i)),
        );
    }
    let auroc_with = |w: &[f64]| {
        let mut s: Vec<(f64, bool, f64)> = (scored.iter())
            .map(|&(v, inserted, i)| (v, inserted, w[i]))
            .filter(|s| s.2 > 0.0)
            .collect();
        weighted_auroc(&mut s)
    };
    Combined {
        model: format!(
            "logistic regression on the {} standardised cues (L2 {L2}), {folds}-fold by scan",
            cues.len()
        ),
        folds,
        auroc: auroc_with(weights),
        auroc_interval: over_resamples(objects, auroc_with),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(scan: &str, inserted: bool, range: f64, noise: f64, zeros: f64) -> ObjectCues {
        ObjectCues {
            scan: scan.into(),
            inserted,
            class: String::new(),
            instance: 1,
            points: 50,
            range_m: range,
            return_rate: Some(0.99),
            points_per_step: Some(1.0),
            surface_noise_mm: Some(noise),
            ring_residual_deg: Some(0.005),
            intensity_cv: Some(0.5),
            zero_share: Some(zeros),
        }
    }

    #[test]
    fn auroc_counts_ties_half_and_takes_weights() {
        let mut s = vec![(1.0, true, 1.0), (0.0, false, 1.0), (1.0, false, 1.0)];
        assert_eq!(weighted_auroc(&mut s), Some(0.75));
        // A negative weighing 3 at the tie: (3 * 0.5 + 1) / 4.
        let mut s = vec![(1.0, true, 1.0), (0.0, false, 1.0), (1.0, false, 3.0)];
        assert_eq!(weighted_auroc(&mut s), Some(2.5 / 4.0));
        assert_eq!(weighted_auroc(&mut [(1.0, true, 1.0)]), None);
        assert_eq!(
            weighted_median(&mut [(3.0, 1.0), (1.0, 1.0), (2.0, 1.0)]),
            Some(2.0)
        );
    }

    #[test]
    fn a_scan_drawn_twice_weighs_as_its_objects_written_twice() {
        let objs: Vec<ObjectCues> = (0..24)
            .map(|k| {
                let scan = format!("{:02}", k % 12);
                object(
                    &scan,
                    k % 3 == 0,
                    4.0 + k as f64,
                    1.0 + (k * 5 % 7) as f64,
                    0.0,
                )
            })
            .collect();
        // Scans 00-05 drawn twice, 06-11 not at all, against scans 00-05 with their objects
        // written twice.
        let times: Vec<f64> = (0..24)
            .map(|k| if k % 12 < 6 { 2.0 } else { 0.0 })
            .collect();
        let twice: Vec<ObjectCues> = (objs.iter().zip(&times))
            .flat_map(|(o, &t)| std::iter::repeat_n(o.clone(), t as usize))
            .collect();
        let noise = |o: &[ObjectCues], w: &[f64]| {
            let mut s: Vec<(f64, bool, f64)> = (o.iter().zip(w))
                .map(|(o, &w)| (o.surface_noise_mm.unwrap(), o.inserted, w))
                .collect();
            weighted_auroc(&mut s)
        };
        let drawn = noise(&objs, &drawn_weights(&objs, &times)).unwrap();
        let written = noise(&twice, &range_weights(&twice)).unwrap();
        assert!((drawn - written).abs() < 1e-12, "{drawn} {written}");
        assert_eq!(drawn_weights(&objs, &[1.0; 24]), range_weights(&objs));
        // Twelve scans in twelve blocks; each object drawn with its scan.
        let (blocks, block) = scan_blocks(&objs);
        assert_eq!(blocks, 12);
        assert_eq!(block[0], block[12]);
        assert_ne!(block[0], block[1]);
    }

    #[test]
    fn real_objects_weigh_as_many_as_the_inserted_ones_in_their_range_bin() {
        let objs = vec![
            object("a", true, 5.0, 1.0, 0.0),
            object("a", true, 6.0, 1.0, 0.0),
            object("b", false, 7.0, 1.0, 0.0),
            object("b", false, 8.0, 1.0, 0.0),
            object("b", false, 9.0, 1.0, 0.0),
            object("b", false, 15.0, 1.0, 0.0),
            object("c", true, 45.0, 1.0, 0.0),
        ];
        let w = range_weights(&objs);
        assert_eq!(w[..2], [1.0, 1.0]);
        assert_eq!(w[2..5], [2.0 / 3.0; 3]);
        assert_eq!(w[5], 0.0, "no inserted object 10-20 m");
        assert_eq!(w[6], 0.0, "no real object 40-50 m");
    }

    /// Inserted objects all at the real objects' median zero share, the real ones spread
    /// about it: the one-sided AUROC is at chance, the spread finds them.
    #[test]
    fn a_cue_of_the_same_median_and_a_narrower_spread_is_found_by_its_spread() {
        let mut objs = Vec::new();
        for k in 0..40 {
            let (scan, range) = (format!("{:02}", k % 10), 5.0 + (k % 30) as f64);
            objs.push(object(&scan, true, range, 1.0, 0.5));
            objs.push(object(
                &scan,
                false,
                range,
                1.0,
                [0.1, 0.5, 0.5, 0.9][k % 4],
            ));
        }
        let cmp = compare_cues(&objs, &range_weights(&objs));
        let zeros = cmp.iter().find(|c| c.cue == "zero-share").unwrap();
        assert_eq!(zeros.auroc, Some(0.5));
        // Distance 0 for every inserted object; for the real ones 0 half the time (ties count
        // half), 0.4 otherwise.
        assert_eq!(zeros.spread_auroc, Some(0.75));
        let noise = cmp.iter().find(|c| c.cue == "surface-noise").unwrap();
        assert_eq!(noise.spread_auroc, Some(0.5));
    }

    #[test]
    fn a_cue_that_separates_is_found_alone_and_combined_and_one_that_does_not_is_not() {
        // Inserted objects have no zeros; real ones 20-50 %. Noise is the same for both.
        let mut objs = Vec::new();
        for k in 0..40 {
            let scan = format!("{:02}", k % 10);
            let noise = 1.0 + (k * 7 % 13) as f64;
            objs.push(object(&scan, true, 5.0 + (k % 30) as f64, noise, 0.0));
            objs.push(object(
                &scan,
                false,
                5.0 + (k % 30) as f64,
                noise,
                0.2 + 0.3 * (k % 4) as f64 / 3.0,
            ));
        }
        let w = range_weights(&objs);
        let cmp = compare_cues(&objs, &w);
        let get = |n: &str| cmp.iter().find(|c| c.cue == n).unwrap();
        assert_eq!(get("zero-share").auroc, Some(1.0));
        // Separated in every resample of the ten scans; at chance in every one.
        let i = get("zero-share").auroc_interval.unwrap();
        assert_eq!((i.low, i.high), (1.0, 1.0));
        let i = get("surface-noise").auroc_interval.unwrap();
        assert_eq!((i.low, i.high), (0.5, 0.5));
        assert_eq!(get("zero-share").inserted_are, "lower");
        assert_eq!(get("surface-noise").auroc, Some(0.5));
        assert_eq!(get("zero-share").objects, [40, 40]);
        let c = combined(&objs, &w);
        assert_eq!(c.folds, 5);
        assert!(c.auroc.unwrap() > 0.95, "{c:?}");
        let i = c.auroc_interval.unwrap();
        assert!(i.low > 0.9 && i.low <= c.auroc.unwrap() && c.auroc.unwrap() <= i.high);
        // Without the telling cue, nothing to learn.
        for o in &mut objs {
            o.zero_share = Some(0.1);
        }
        let c = combined(&objs, &w);
        assert!(c.auroc.unwrap() <= 0.6, "{c:?}");
    }
}
