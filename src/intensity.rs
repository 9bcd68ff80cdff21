//! The resolution a sensor writes intensities at, read off a scan: every SemanticKITTI value is
//! a float32 hundredth (`0.29` is stored as 0.28999999), nuScenes and SemanticPOSS write whole
//! numbers 0-255, nuscenes2kitti's `--normalize_remission` writes k / 255. An inserted point
//! whose intensity is off that grid (`0.32889247` among hundredths) is found by its value
//! alone, so object intensities are written on the scan's own grid, with the very bytes the
//! scan uses for each step (§5).

/// A grid of intensities k / per_unit, k integer, with the float32 the scan stores for each
/// step it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct IntensityGrid {
    /// Steps per unit of intensity: 100 for hundredths, 1 for whole numbers, 255 for k / 255.
    pub per_unit: u32,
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
        for v in intensities {
            let k = step_of(v).expect("checked") - lo;
            bits[k as usize].get_or_insert(v.to_bits());
        }
        Some(IntensityGrid {
            per_unit: per_unit as u32,
            first: lo,
            bits,
        })
    }

    /// The grid's step as a dataset records it: `1/100`, `1`, `1/255`.
    pub fn resolution(&self) -> String {
        match self.per_unit {
            1 => "1".into(),
            n => format!("1/{n}"),
        }
    }

    /// The value on the grid nearest `v`, within the scan's own steps, as the scan stores it
    /// (a step the scan does not hold: the float32 nearest k / per_unit).
    pub fn snap(&self, v: f64) -> f32 {
        let last = self.first + self.bits.len() as i64 - 1;
        let k = ((v * self.per_unit as f64).round() as i64).clamp(self.first, last);
        match self.bits[(k - self.first) as usize] {
            Some(b) => f32::from_bits(b),
            None => (k as f64 / self.per_unit as f64) as f32,
        }
    }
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
