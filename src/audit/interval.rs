//! How far a rule's AUROC moves over other draws of scans like these: a bootstrap over the
//! dataset's scans. On 30 scans the objects are a few dozen, and a rule's AUROC moves by
//! points from one draw of them to the next (three seeds of one run on the 30 real KITTI scans
//! put intensity-rarity at 62.7, 60.2 and 62.2), so a bar such as "AUROC ≤ 60" is read
//! against its interval.
//!
//! The AUROC of pooled points is a sum over pairs (a positive, a negative) of
//! 1 / ½ / 0 as the positive ranks above / level with / below the negative, divided by the
//! number of pairs. Grouping the scans into blocks, the pairs between blocks g and h are
//! counted once ([`PairCounts`]); a resample draws blocks with replacement, block g taken
//! w_g times, and its AUROC is Σ w_g w_h pairs(g, h) / ((Σ w_g P_g)(Σ w_h N_h)), exact, with no
//! pass over the points. Blocks are runs of consecutive scans (at most [`MAX_BLOCKS`]): each
//! scan its own block on a small dataset, and on a large one a block of neighbouring scans of
//! a sequence, which share their street and so are not independent draws.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// At most this many blocks of scans (the pair counts are blocks² entries).
pub const MAX_BLOCKS: usize = 64;
/// Fewer scans than this give no interval (a bootstrap over two scans says nothing).
pub const MIN_BLOCKS: usize = 8;
/// Resamples drawn.
pub const RESAMPLES: usize = 2000;
/// The stream's seed: the same dataset gives the same interval.
const SEED: u64 = 0x5ca7_b007;
/// The interval's coverage (a 95 % interval: the 2.5th and 97.5th percentiles).
pub const COVERAGE: f64 = 0.95;

/// Pairs between blocks of scans: for blocks g and h, twice the number of (positive of g,
/// negative of h) pairs with the positive ranked above plus the number tied (so integers).
/// The positives also fall in groups (an inserted object's class): each group's pairs with
/// every negative are counted the same way.
#[derive(Debug, Clone)]
pub struct PairCounts {
    pub blocks: usize,
    /// Row g, column h: `twice_wins[g * blocks + h]`.
    pub twice_wins: Vec<u64>,
    pub positives: Vec<u64>,
    pub negatives: Vec<u64>,
    /// Per group: twice its positives' wins against every negative, plus the ties.
    pub group_twice_wins: Vec<u64>,
    pub group_positives: Vec<u64>,
}

/// The block of scan `s` of `n` in `blocks` runs of consecutive scans.
pub fn block_of(s: usize, n: usize, blocks: usize) -> usize {
    s * blocks / n
}

/// The pair counts of `n` scans (in dataset order), scan s's points given by `points(s)` as
/// (order key, `Some(group)` for a positive of that group of `groups`, `None` for a
/// negative), the scans in `min(n, MAX_BLOCKS)` blocks. One block's negatives are held at a
/// time (a worker's), not the dataset's.
pub fn pair_counts<I>(n: usize, groups: usize, points: impl Fn(usize) -> I + Sync) -> PairCounts
where
    I: Iterator<Item = (u32, Option<usize>)>,
{
    let blocks = n.min(MAX_BLOCKS);
    // Every positive with its block and group, by key.
    let mut positives: Vec<(u32, usize, usize)> = (0..n)
        .flat_map(|s| {
            (points(s)).filter_map(move |(k, g)| g.map(|g| (k, block_of(s, n, blocks), g)))
        })
        .collect();
    positives.sort_unstable();
    let (mut pos, mut group_pos) = (vec![0u64; blocks], vec![0u64; groups]);
    for &(_, b, g) in &positives {
        pos[b] += 1;
        group_pos[g] += 1;
    }
    // One column a block: its negatives sorted, walked beside the positives.
    let columns: Vec<(Vec<u64>, Vec<u64>, u64)> = (0..blocks)
        .into_par_iter()
        .map(|h| {
            let mut negatives: Vec<u32> = (0..n)
                .filter(|&s| block_of(s, n, blocks) == h)
                .flat_map(|s| points(s).filter(|&(_, g)| g.is_none()).map(|(k, _)| k))
                .collect();
            negatives.sort_unstable();
            let (mut column, mut by_group) = (vec![0u64; blocks], vec![0u64; groups]);
            // Negatives with a key below the positive's (scored higher: the positive loses)
            // and up to it (level with it). Both only move forward: positives of one key
            // share a run of level negatives, which is walked once (a rule of two values
            // ties millions).
            let (mut below, mut upto) = (0usize, 0usize);
            for &(key, b, g) in &positives {
                while below < negatives.len() && negatives[below] < key {
                    below += 1;
                }
                upto = upto.max(below);
                while upto < negatives.len() && negatives[upto] == key {
                    upto += 1;
                }
                let (wins, ties) = (negatives.len() - upto, upto - below);
                let twice = 2 * wins as u64 + ties as u64;
                column[b] += twice;
                by_group[g] += twice;
            }
            (column, by_group, negatives.len() as u64)
        })
        .collect();
    let mut twice_wins = vec![0u64; blocks * blocks];
    let mut group_twice_wins = vec![0u64; groups];
    for (h, (column, by_group, _)) in columns.iter().enumerate() {
        for (g, &c) in column.iter().enumerate() {
            twice_wins[g * blocks + h] = c;
        }
        for (total, &c) in group_twice_wins.iter_mut().zip(by_group) {
            *total += c;
        }
    }
    PairCounts {
        blocks,
        twice_wins,
        positives: pos,
        negatives: columns.iter().map(|&(_, _, n)| n).collect(),
        group_twice_wins,
        group_positives: group_pos,
    }
}

impl PairCounts {
    /// The AUROC (0–1) of group g's positives against every negative; `None` without either.
    pub fn group_auroc(&self, g: usize) -> Option<f64> {
        let (p, n) = (self.group_positives[g], self.negatives.iter().sum::<u64>());
        (p > 0 && n > 0).then(|| self.group_twice_wins[g] as f64 / (2.0 * p as f64 * n as f64))
    }

    /// The AUROC (0–1) of the points of block g taken `weights[g]` times; `None` without a
    /// positive or a negative.
    pub fn auroc(&self, weights: &[f64]) -> Option<f64> {
        let b = self.blocks;
        let dot = |v: &[u64]| -> f64 { v.iter().zip(weights).map(|(&c, w)| c as f64 * w).sum() };
        let (p, n) = (dot(&self.positives), dot(&self.negatives));
        if p == 0.0 || n == 0.0 {
            return None;
        }
        let mut pairs = 0.0;
        for g in 0..b {
            if weights[g] == 0.0 {
                continue;
            }
            let row = &self.twice_wins[g * b..(g + 1) * b];
            let r: f64 = row.iter().zip(weights).map(|(&c, w)| c as f64 * w).sum();
            pairs += weights[g] * r;
        }
        Some(pairs / (2.0 * p * n))
    }
}

/// An AUROC's interval over resamples of its scans, in the AUROC's own unit (percent for a
/// rule, as `score` reports it; 0–1 for an object cue).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AurocInterval {
    pub low: f64,
    pub high: f64,
}

/// `low-high`, to the hundredth (as the tables print it).
impl std::fmt::Display for AurocInterval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.2}-{:.2}", self.low, self.high)
    }
}

impl AurocInterval {
    /// The interval (in percent) of the rule read the other way round (scores negated: each
    /// pair's win is the other's loss, ties stay).
    pub fn reversed(self) -> Self {
        AurocInterval {
            low: 100.0 - self.high,
            high: 100.0 - self.low,
        }
    }
}

/// The `COVERAGE` interval of the AUROC over `RESAMPLES` draws of the blocks with replacement
/// (percentiles interpolated between neighbouring resamples, as NumPy's default); `None` for
/// fewer than `MIN_BLOCKS` blocks.
pub fn auroc_interval(counts: &PairCounts) -> Option<AurocInterval> {
    // Every block of a scored scan holds positives and negatives, so every draw has both.
    let i = interval_over_resamples(counts.blocks, |w| counts.auroc(w))?;
    Some(AurocInterval {
        low: 100.0 * i.low,
        high: 100.0 * i.high,
    })
}

/// The `COVERAGE` interval of `statistic(weights)` over `RESAMPLES` draws of `blocks` blocks
/// with replacement (`weights[g]`: how many times block g was drawn; a draw whose statistic is
/// `None` is left out); `None` for fewer than `MIN_BLOCKS` blocks or no defined draw. The draws
/// are the same for every caller with as many blocks.
pub fn interval_over_resamples(
    blocks: usize,
    mut statistic: impl FnMut(&[f64]) -> Option<f64>,
) -> Option<AurocInterval> {
    if blocks < MIN_BLOCKS {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut weights = vec![0.0; blocks];
    let mut values = Vec::with_capacity(RESAMPLES);
    for _ in 0..RESAMPLES {
        weights.iter_mut().for_each(|w| *w = 0.0);
        for _ in 0..blocks {
            weights[rng.random_range(0..blocks)] += 1.0;
        }
        values.extend(statistic(&weights));
    }
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let tail = (1.0 - COVERAGE) / 2.0;
    Some(AurocInterval {
        low: percentile(&values, tail),
        high: percentile(&values, 1.0 - tail),
    })
}

/// The `q` quantile of sorted `v`, linear between the values at ranks ⌊q (n − 1)⌋ and the next.
fn percentile(v: &[f64], q: f64) -> f64 {
    let x = q * (v.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    match v.get(i + 1) {
        Some(&next) => v[i] + f * (next - v[i]),
        None => v[i],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One scan's evaluated points as order keys (`score::curve::key`: a smaller key is a
    /// higher score), positives and negatives apart.
    #[derive(Debug, Clone, Default)]
    struct ScanKeys {
        positives: Vec<u32>,
        negatives: Vec<u32>,
    }

    impl ScanKeys {
        /// Positives in groups by their key's remainder by 3.
        fn points(&self) -> impl Iterator<Item = (u32, Option<usize>)> + '_ {
            (self.positives.iter().map(|&k| (k, Some(k as usize % 3))))
                .chain(self.negatives.iter().map(|&k| (k, None)))
        }
    }

    /// The AUROC of pooled keys counted pair by pair (smaller key ranks higher).
    fn brute_auroc(scans: &[(&ScanKeys, f64)]) -> f64 {
        let (mut pairs, mut total) = (0.0, 0.0);
        for (a, wa) in scans {
            for (b, wb) in scans {
                for &p in &a.positives {
                    for &n in &b.negatives {
                        let s = match p.cmp(&n) {
                            std::cmp::Ordering::Less => 1.0,
                            std::cmp::Ordering::Equal => 0.5,
                            std::cmp::Ordering::Greater => 0.0,
                        };
                        pairs += wa * wb * s;
                        total += wa * wb;
                    }
                }
            }
        }
        pairs / total
    }

    fn counts(s: &[ScanKeys]) -> PairCounts {
        pair_counts(s.len(), 3, |i| s[i].points())
    }

    fn scans(n: usize, seed: u64) -> Vec<ScanKeys> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|s| ScanKeys {
                // Keys from a small range, so ties between scans and sides are common; the
                // positives of later scans rank higher.
                positives: (0..rng.random_range(1..6))
                    .map(|_| rng.random_range(0..40u32).saturating_sub(s as u32))
                    .collect(),
                negatives: (0..rng.random_range(1..30))
                    .map(|_| rng.random_range(0..50))
                    .collect(),
            })
            .collect()
    }

    #[test]
    fn pair_counts_give_the_auroc_of_every_resample_exactly() {
        for (n, seed) in [(5, 1), (12, 2), (70, 3), (130, 4)] {
            let s = scans(n, seed);
            let c = counts(&s);
            assert_eq!(c.blocks, n.min(MAX_BLOCKS));
            // Unit weights: the pooled AUROC.
            let all: Vec<_> = s.iter().map(|k| (k, 1.0)).collect();
            let ones = vec![1.0; c.blocks];
            assert!((c.auroc(&ones).unwrap() - brute_auroc(&all)).abs() < 1e-12);
            // A resample: block g taken w_g times is each of its scans taken w_g times.
            let w: Vec<f64> = (0..c.blocks).map(|g| (g % 3) as f64).collect();
            let weighted: Vec<_> = (s.iter().enumerate())
                .map(|(i, k)| (k, w[block_of(i, n, c.blocks)]))
                .collect();
            assert!(
                (c.auroc(&w).unwrap() - brute_auroc(&weighted)).abs() < 1e-12,
                "{n} scans"
            );
        }
    }

    #[test]
    fn each_group_is_counted_against_every_negative_and_the_groups_make_the_whole() {
        for (n, seed) in [(5, 11), (70, 12)] {
            let s = scans(n, seed);
            let c = counts(&s);
            let all: Vec<_> = s.iter().map(|k| (k, 1.0)).collect();
            let (mut weighted, mut positives) = (0.0, 0u64);
            for g in 0..3 {
                // The group's positives alone, every negative kept.
                let only: Vec<ScanKeys> = (s.iter())
                    .map(|k| ScanKeys {
                        positives: (k.positives.iter().copied())
                            .filter(|&p| p as usize % 3 == g)
                            .collect(),
                        negatives: k.negatives.clone(),
                    })
                    .collect();
                let p: u64 = only.iter().map(|k| k.positives.len() as u64).sum();
                assert_eq!(c.group_positives[g], p, "{n} scans, group {g}");
                let Some(a) = c.group_auroc(g) else {
                    assert_eq!(p, 0);
                    continue;
                };
                let own: Vec<_> = only.iter().map(|k| (k, 1.0)).collect();
                assert!(
                    (a - brute_auroc(&own)).abs() < 1e-12,
                    "{n} scans, group {g}"
                );
                weighted += a * p as f64;
                positives += p;
            }
            // The pooled AUROC is the groups' weighted by their positives (the negatives are
            // shared).
            assert!((weighted / positives as f64 - brute_auroc(&all)).abs() < 1e-12);
        }
    }

    #[test]
    fn the_interval_holds_the_auroc_widens_with_fewer_scans_and_reverses() {
        let narrow = counts(&scans(64, 7));
        let wide = counts(&scans(MIN_BLOCKS, 7));
        let (a, i) = (
            100.0 * narrow.auroc(&[1.0; 64]).unwrap(),
            auroc_interval(&narrow).unwrap(),
        );
        assert!(i.low < a && a < i.high, "{a} in {i:?}");
        let j = auroc_interval(&wide).unwrap();
        assert!(j.high - j.low > i.high - i.low, "{j:?} against {i:?}");
        assert_eq!(
            auroc_interval(&narrow),
            Some(i),
            "the same counts, the same interval"
        );
        assert_eq!(i.reversed().reversed(), i);
        assert_eq!(i.reversed().low, 100.0 - i.high);
        assert_eq!(auroc_interval(&counts(&scans(MIN_BLOCKS - 1, 7))), None);
        // Every scan alike: every resample is the pooled AUROC.
        let same = vec![scans(1, 9)[0].clone(); 20];
        let k = auroc_interval(&counts(&same)).unwrap();
        let pooled = 100.0 * counts(&same).auroc(&[1.0; 20]).unwrap();
        assert!((k.low - pooled).abs() < 1e-9 && (k.high - pooled).abs() < 1e-9);
    }

    #[test]
    fn percentiles_interpolate_as_numpy() {
        let v = [1.0, 2.0, 4.0, 8.0];
        // numpy.percentile([1, 2, 4, 8], [2.5, 50, 97.5]) = 1.075, 3.0, 7.7
        assert!((percentile(&v, 0.025) - 1.075).abs() < 1e-12);
        assert!((percentile(&v, 0.5) - 3.0).abs() < 1e-12);
        assert!((percentile(&v, 0.975) - 7.7).abs() < 1e-12);
        assert_eq!(percentile(&[5.0], 0.975), 5.0);
        let i = AurocInterval {
            low: 57.0018,
            high: 65.2735,
        };
        assert_eq!(i.to_string(), "57.00-65.27");
    }
}
