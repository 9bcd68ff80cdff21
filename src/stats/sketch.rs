//! Quantiles of many float32 values in bounded memory: a count per bucket of the value's top
//! bits. Every float maps to the bucket of its sign, exponent and 11 mantissa bits, so a
//! quantile is exact to a relative 2^-12 (0.02 %) of the value, whatever the scale (KITTI's
//! 0–1 remission and POSS's 0–255 alike). Counts add, so sketches merge in any order to the
//! same result.

use std::collections::BTreeMap;

use serde::Serialize;

/// Mantissa bits dropped from a float's bit pattern to make its bucket.
const DROPPED_BITS: u32 = 12;

/// An order-preserving key of a float's bits: negative floats flip entirely, others gain the
/// sign bit, so keys compare as the floats do.
fn key(v: f32) -> u32 {
    let b = v.to_bits();
    let ordered = if b >> 31 == 1 { !b } else { b | 0x8000_0000 };
    ordered >> DROPPED_BITS
}

/// The float in the middle of a bucket.
fn value_of(key: u32) -> f32 {
    let ordered = (key << DROPPED_BITS) | (1 << (DROPPED_BITS - 1));
    let b = if ordered >> 31 == 1 {
        ordered & 0x7fff_ffff
    } else {
        !ordered
    };
    f32::from_bits(b)
}

#[derive(Debug, Clone, Default)]
pub struct Sketch {
    buckets: BTreeMap<u32, u64>,
    count: u64,
    /// Sum of the values in f64; merged in scan order, so the mean is deterministic.
    sum: f64,
}

/// Mean and quartiles of a set of values (all None when it is empty).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub count: u64,
    pub mean: Option<f64>,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
}

impl Sketch {
    /// Add a value; NaN is not a value and is left out.
    pub fn add(&mut self, v: f32) {
        if v.is_nan() {
            return;
        }
        *self.buckets.entry(key(v)).or_insert(0) += 1;
        self.count += 1;
        self.sum += v as f64;
    }

    pub fn merge(&mut self, other: &Sketch) {
        for (k, n) in &other.buckets {
            *self.buckets.entry(*k).or_insert(0) += n;
        }
        self.count += other.count;
        self.sum += other.sum;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The q-quantile by nearest rank: the smallest value v with at least ⌈q n⌉ values ≤ v
    /// (at least one), to the bucket's precision.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (k, n) in &self.buckets {
            seen += n;
            if seen >= rank {
                return Some(value_of(*k) as f64);
            }
        }
        unreachable!("rank is at most the count")
    }

    pub fn spread(&self) -> Spread {
        Spread {
            count: self.count,
            mean: (self.count > 0).then(|| self.sum / self.count as f64),
            q1: self.quantile(0.25),
            median: self.quantile(0.5),
            q3: self.quantile(0.75),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_order_as_the_floats_and_buckets_hold_their_values() {
        let values = [
            -300.0f32, -1.0, -0.001, -0.0, 0.0, 1e-6, 0.01, 0.28, 0.5, 1.0, 37.0, 255.0,
        ];
        for w in values.windows(2) {
            assert!(key(w[0]) <= key(w[1]), "{} {}", w[0], w[1]);
        }
        for v in values {
            let back = value_of(key(v));
            assert!(
                (back - v).abs() <= v.abs() * 2f32.powi(-11) + 1e-30,
                "{v} -> {back}"
            );
        }
    }

    #[test]
    fn quantiles_match_the_sorted_values_to_the_bucket_precision() {
        // Every integer 1..=1000 once: nearest-rank quartiles are 250, 500, 750.
        let mut s = Sketch::default();
        for i in (1..=1000).rev() {
            s.add(i as f32);
        }
        s.add(f32::NAN);
        let sp = s.spread();
        assert_eq!(sp.count, 1000);
        assert_eq!(sp.mean, Some(500.5));
        for (got, want) in [(sp.q1, 250.0), (sp.median, 500.0), (sp.q3, 750.0)] {
            let got = got.unwrap();
            assert!(
                (got - want).abs() <= want * 2f64.powi(-11),
                "{got} vs {want}"
            );
        }
        assert_eq!(s.quantile(0.0).map(|v| v.round()), Some(1.0));
        assert_eq!(s.quantile(1.0).map(|v| v.round()), Some(1000.0));
        assert_eq!(Sketch::default().spread().median, None);
    }

    #[test]
    fn merging_in_any_order_gives_the_same_quantiles() {
        let (mut a, mut b, mut all) = (Sketch::default(), Sketch::default(), Sketch::default());
        for i in 0..500 {
            let v = (i as f32 * 0.37).sin().abs();
            if i % 3 == 0 { &mut a } else { &mut b }.add(v);
            all.add(v);
        }
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        for q in [0.1, 0.25, 0.5, 0.75, 0.9] {
            assert_eq!(ab.quantile(q), all.quantile(q));
            assert_eq!(ba.quantile(q), all.quantile(q));
        }
    }
}
