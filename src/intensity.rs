//! The resolution a sensor writes intensities at, read off a scan: every SemanticKITTI value is
//! a float32 hundredth (`0.29` is stored as 0.28999999), nuScenes and SemanticPOSS write whole
//! numbers 0-255, nuscenes2kitti's `--normalize_remission` writes k / 255. An inserted point
//! whose intensity is off that grid (`0.32889247` among hundredths) is found by its value
//! alone, so object intensities are written on the scan's own grid, with the very bytes the
//! scan uses for each step (§5).
//!
//! A grid can also be a coarser rounding of the sensor's own codes: KITTI's hundredths are its
//! 8-bit codes c rounded as c / 256 to two decimals, so a hundredth holds 2 or 3 codes, and a
//! real scan holds about 1.5x as many values on a step of 3 codes as on its neighbours of 2
//! (a comb in its histogram). Values rounded straight to hundredths fall on every step alike,
//! which the comb gives away (an object's values are rarer in its scan than the scan's own);
//! where a scan shows the comb, object values are written through the codes.

/// A grid of intensities k / per_unit, k integer, with the float32 the scan stores for each
/// step it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct IntensityGrid {
    /// Steps per unit of intensity: 100 for hundredths, 1 for whole numbers, 255 for k / 255.
    pub per_unit: u32,
    /// The sensor's codes per unit of intensity when the steps round them (256 on KITTI: step
    /// k holds the codes c whose c × per_unit / 256 is nearest k, ties to even), read off the
    /// scan's comb; None when the scan shows none (each step is then taken as a code).
    pub codes_per_unit: Option<u32>,
    /// The lowest step held; `bits[k - first]` is the stored float32 of step k, if the scan has
    /// it.
    first: i64,
    bits: Vec<Option<u32>>,
}

/// A scan with more distinct steps than this is taken as continuous (a 16-bit grid is not a
/// resolution a value alone gives away).
const MAX_STEPS: i64 = 4096;
/// How many values (spread over the scan) the step is read from.
const SAMPLE: usize = 8192;
/// How far off its step a value may lie, in steps: float32 rounding of k / per_unit is ~1e-5.
const TOLERANCE: f64 = 1e-3;
/// Code depths a grid may round (8, 10 and 12 bits over the unit).
const CODE_DEPTHS: [u32; 3] = [256, 1024, 4096];
/// A comb is read on the steps that hold, with both neighbours, at least this many values ...
const MIN_TOOTH_VALUES: usize = 100;
/// ... when there are at least this many ...
const MIN_TEETH: usize = 20;
/// ... and the codes explain it: the counts per code are at most this rough, relative to the
/// counts per step (squared second differences of their logs; the real KITTI scans here
/// 0.10-0.33, hundredths rounded straight from a smooth spread 90).
const MAX_ROUGHNESS_RATIO: f64 = 0.5;

impl IntensityGrid {
    /// The scan's grid, if every one of its intensities lies on one; None for continuous
    /// intensities (they are left continuous) or fewer than two distinct values.
    pub fn detect(intensities: impl Iterator<Item = f32> + Clone) -> Option<IntensityGrid> {
        let n = intensities.clone().count();
        // The smallest gap between distinct values of a spread sample is one step, or a few
        // when the sample holds only every other one.
        let stride = n.div_ceil(SAMPLE).max(1);
        let mut sample: Vec<f64> = intensities.clone().step_by(stride).map(f64::from).collect();
        if sample.iter().any(|v| !v.is_finite()) {
            return None;
        }
        sample.sort_by(f64::total_cmp);
        sample.dedup();
        let gap = sample
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min);
        if !gap.is_finite() || gap <= 0.0 {
            return None;
        }
        let candidates: Vec<f64> = if gap >= 1.0 - TOLERANCE {
            vec![1.0]
        } else {
            (1..=4).map(|m| (m as f64 / gap).round()).collect()
        };
        candidates
            .into_iter()
            .filter(|per_unit| (1.0..=1e6).contains(per_unit))
            .find_map(|per_unit| Self::on(intensities.clone(), per_unit))
    }

    /// The grid of `per_unit` steps per unit, if every value lies on it.
    fn on(intensities: impl Iterator<Item = f32> + Clone, per_unit: f64) -> Option<IntensityGrid> {
        let step_of = |v: f32| -> Option<i64> {
            let s = v as f64 * per_unit;
            let k = s.round();
            ((s - k).abs() <= TOLERANCE).then_some(k as i64)
        };
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        for v in intensities.clone() {
            let k = step_of(v)?;
            lo = lo.min(k);
            hi = hi.max(k);
        }
        if hi <= lo || hi - lo >= MAX_STEPS {
            return None;
        }
        let mut bits = vec![None; (hi - lo + 1) as usize];
        let mut counts = vec![0usize; bits.len()];
        for v in intensities {
            let k = (step_of(v).expect("checked") - lo) as usize;
            bits[k].get_or_insert(v.to_bits());
            counts[k] += 1;
        }
        let per_unit = per_unit as u32;
        Some(IntensityGrid {
            per_unit,
            codes_per_unit: comb_codes(per_unit, lo, &counts),
            first: lo,
            bits,
        })
    }

    /// The grid's step as a dataset records it: `1/100`, `1`, `1/255`, and the codes it rounds
    /// when the scan shows them (`1/100 of 1/256`).
    pub fn resolution(&self) -> String {
        let step = match self.per_unit {
            1 => "1".into(),
            n => format!("1/{n}"),
        };
        match self.codes_per_unit {
            Some(n) => format!("{step} of 1/{n}"),
            None => step,
        }
    }

    /// [`IntensityGrid::resolution`] of a scan's grid, `continuous` without one.
    pub fn resolution_of(grid: Option<&IntensityGrid>) -> String {
        grid.map_or_else(|| "continuous".into(), IntensityGrid::resolution)
    }

    /// The value the sensor writes for an intensity `v`, within the scan's own steps, as the
    /// scan stores it (a step the scan does not hold: the float32 nearest k / per_unit): the
    /// nearest step, or with codes the step of the nearest code.
    pub fn snap(&self, v: f64) -> f32 {
        let last = self.first + self.bits.len() as i64 - 1;
        let k = match self.codes_per_unit {
            Some(n) => step_of_code((v * n as f64).round().max(0.0) as i64, self.per_unit, n),
            None => (v * self.per_unit as f64).round() as i64,
        }
        .clamp(self.first, last);
        match self.bits[(k - self.first) as usize] {
            Some(b) => f32::from_bits(b),
            None => (k as f64 / self.per_unit as f64) as f32,
        }
    }
}

/// The step a code rounds to: the nearest integer to c × per_unit / codes, ties to even.
fn step_of_code(c: i64, per_unit: u32, codes: u32) -> i64 {
    let (num, den) = (c * per_unit as i64, codes as i64);
    let (q, r) = (num.div_euclid(den), num.rem_euclid(den));
    match (2 * r).cmp(&den) {
        std::cmp::Ordering::Greater => q + 1,
        std::cmp::Ordering::Equal => q + (q & 1),
        std::cmp::Ordering::Less => q,
    }
}

/// The code depth whose rounding onto the steps explains the scan's comb (`counts`: values per
/// step from step `first` on), if one does. A scan's values are a smooth density times the
/// codes each step holds, so where the steps round codes the counts per code run smoother
/// than the counts per step: the depth whose counts per code are smoothest, if they are at
/// most `MAX_ROUGHNESS_RATIO` as rough, on at least `MIN_TEETH` well-held steps.
fn comb_codes(per_unit: u32, first: i64, counts: &[usize]) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for codes in CODE_DEPTHS {
        // A comb shows where a step holds between one and four codes.
        if codes <= per_unit || codes > 4 * per_unit {
            continue;
        }
        let mut held = vec![0usize; counts.len()];
        for c in 0..codes as i64 {
            let k = step_of_code(c, per_unit, codes) - first;
            if let Some(h) = usize::try_from(k).ok().and_then(|k| held.get_mut(k)) {
                *h += 1;
            }
        }
        let (mut teeth, mut per_step, mut per_code) = (0usize, 0.0, 0.0);
        for k in 1..counts.len().saturating_sub(1) {
            let (c, h) = (&counts[k - 1..=k + 1], &held[k - 1..=k + 1]);
            if c.iter().any(|&n| n < MIN_TOOTH_VALUES) || h.contains(&0) {
                continue;
            }
            // Squared second difference of the log counts, each divided by `per`.
            let rough = |per: [f64; 3]| {
                let ln = |i: usize| (c[i] as f64 / per[i]).ln();
                (ln(0) - 2.0 * ln(1) + ln(2)).powi(2)
            };
            teeth += 1;
            per_step += rough([1.0; 3]);
            per_code += rough([h[0] as f64, h[1] as f64, h[2] as f64]);
        }
        let ratio = per_code / per_step;
        if teeth >= MIN_TEETH
            && per_step > 0.0
            && ratio <= MAX_ROUGHNESS_RATIO
            && best.is_none_or(|(r, _)| ratio < r)
        {
            best = Some((ratio, codes));
        }
    }
    best.map(|(_, codes)| codes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hundredths_whole_numbers_and_255ths_are_found_and_kept_to_the_bit() {
        // KITTI: float32 hundredths, as the sensor's files hold them.
        let kitti: Vec<f32> = (0..5000).map(|i| (i % 99) as f32 / 100.0).collect();
        let g = IntensityGrid::detect(kitti.iter().copied()).unwrap();
        assert_eq!((g.per_unit, g.resolution().as_str()), (100, "1/100"));
        assert_eq!(g.snap(0.32889247).to_bits(), 0.33f32.to_bits());
        assert_eq!(g.snap(0.28999).to_bits(), (29f32 / 100.0).to_bits());
        // Clamped to the scan's own steps (0 .. 0.98).
        assert_eq!(g.snap(1.7), 0.98f32);
        assert_eq!(g.snap(-0.2), 0.0);
        // nuScenes and POSS: whole numbers.
        let nus: Vec<f32> = (0..3000).map(|i| (i % 200) as f32).collect();
        let g = IntensityGrid::detect(nus.iter().copied()).unwrap();
        assert_eq!((g.per_unit, g.snap(11.103537)), (1, 11.0));
        // nuscenes2kitti --normalize_remission: float32 k / 255, a step the scan lacks written
        // as the nearest float32.
        let norm: Vec<f32> = (0..3000)
            .map(|i| ((i % 120) * 2) as f32 / 255.0f32)
            .collect();
        let g = IntensityGrid::detect(norm.iter().copied()).unwrap();
        assert_eq!(
            g.resolution(),
            "1/255",
            "the sample's smallest gap is 2/255"
        );
        assert_eq!(g.snap(10.4 / 255.0), 10.0f32 / 255.0);
        assert_eq!(g.snap(11.2 / 255.0), (11.0f64 / 255.0) as f32);
    }

    /// Values as KITTI writes them: a reflectance in [0, 1) read as an 8-bit code c, stored
    /// as c / 256 to two decimals (here in f64, ties to even). The codes per hundredth are
    /// counted the same way, independently of the grid's own code.
    fn kitti_written(v: f64) -> f32 {
        let c = (v * 256.0).floor().min(255.0);
        ((c * 100.0 / 256.0).round_ties_even() / 100.0) as f32
    }

    fn codes_per_hundredth() -> Vec<usize> {
        let mut held = vec![0; 101];
        for c in 0..256 {
            held[(c as f64 * 100.0 / 256.0).round_ties_even() as usize] += 1;
        }
        held
    }

    /// A smooth spread of reflectances (two uniform draws summed: a triangle on 0-0.8).
    fn reflectances(n: usize, seed: u64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| 0.4 * (rng.random::<f64>() + rng.random::<f64>()))
            .collect()
    }

    /// A scan whose hundredths round 8-bit codes shows it in its histogram (a hundredth of 3
    /// codes holds 1.5x the values of its neighbours of 2): the grid reads the 256 codes, and
    /// writes values through them, so an object's values fill the steps as the scan's do; the
    /// same values rounded straight to hundredths show no comb, and are written as before.
    #[test]
    fn a_grid_that_rounds_8_bit_codes_writes_values_through_them() {
        let scan: Vec<f32> = reflectances(100_000, 1)
            .into_iter()
            .map(kitti_written)
            .collect();
        let g = IntensityGrid::detect(scan.iter().copied()).unwrap();
        assert_eq!((g.per_unit, g.codes_per_unit), (100, Some(256)));
        assert_eq!(g.resolution(), "1/100 of 1/256");
        // Code 32 is 12.5 hundredths, its tie to even 12: 0.126 is 0.12, where the nearest
        // hundredth is 0.13.
        assert_eq!(g.snap(0.126), 0.12f32);
        let held = codes_per_hundredth();
        let (mut on3, mut on2) = (0usize, 0usize);
        for v in reflectances(40_000, 2) {
            let k = (g.snap(v) as f64 * 100.0).round() as usize;
            if (5..75).contains(&k) {
                match held[k] {
                    3 => on3 += 1,
                    2 => on2 += 1,
                    n => panic!("{n} codes on step {k}"),
                }
            }
        }
        let (n3, n2) = (
            (5..75).filter(|&k| held[k] == 3).count(),
            (5..75).filter(|&k| held[k] == 2).count(),
        );
        let contrast = (on3 as f64 / n3 as f64) / (on2 as f64 / n2 as f64);
        assert!(
            (1.4..1.6).contains(&contrast),
            "values per step of 3 codes / of 2: {contrast}"
        );

        let straight: Vec<f32> = (reflectances(100_000, 1).into_iter())
            .map(|v| ((v * 100.0).round() / 100.0) as f32)
            .collect();
        let g = IntensityGrid::detect(straight.iter().copied()).unwrap();
        assert_eq!((g.per_unit, g.codes_per_unit), (100, None));
        assert_eq!(g.snap(0.126), 0.13f32);
    }

    #[test]
    fn continuous_or_degenerate_intensities_have_no_grid() {
        let cont: Vec<f32> = (0..5000).map(|i| (i as f32 * 0.618034).fract()).collect();
        assert_eq!(IntensityGrid::detect(cont.iter().copied()), None);
        assert_eq!(IntensityGrid::detect([0.5f32; 100].iter().copied()), None);
        assert_eq!(IntensityGrid::detect(std::iter::empty()), None);
        // 16-bit steps: too fine to be given away by a value.
        let fine: Vec<f32> = (0..20000).map(|i| i as f32 / 65535.0).collect();
        assert_eq!(IntensityGrid::detect(fine.iter().copied()), None);
    }
}
