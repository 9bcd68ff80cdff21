//! Before the stages: index the base scan once. One pass over its points feeds every index a
//! stage asks of it: the surface grid (place), the azimuth buckets (project, occlude), the
//! intensity statistics (shade) and the highest instance id (label). Interleaving them lets the
//! processor overlap their dependency chains; done one after the other, each is bound by its
//! own chain.

use crate::io::{Label, Point};
use crate::manifest::PlacementRules;

use super::place::{AllowedSurfaces, SurfaceGrid};
use super::project::AzimuthIndex;
use super::shade::ScanIntensity;

/// Stable counting sort of point indices by a small integer key, reusing its memory:
/// the points with key k are `of(k)`, in ascending index order.
#[derive(Default)]
pub struct Buckets {
    start: Vec<u32>,
    order: Vec<u32>,
}

impl Buckets {
    /// Start counting for `keys` keys.
    pub fn reset(&mut self, keys: usize) {
        self.start.clear();
        self.start.resize(keys + 1, 0);
    }

    #[inline]
    pub fn count(&mut self, key: u32) {
        self.start[key as usize + 1] += 1;
    }

    /// After counting: turn counts into offsets.
    pub fn offsets(&mut self) {
        let mut acc = 0u32;
        for s in &mut self.start {
            acc += *s;
            *s = acc;
        }
        self.order.clear();
        self.order.resize(acc as usize, 0);
    }

    /// After `offsets`, place point `i` (call in descending index order): each key's range is
    /// filled from its end, so the order within a key is ascending.
    #[inline]
    pub fn place(&mut self, key: u32, i: u32) {
        let slot = &mut self.start[key as usize + 1];
        *slot -= 1;
        self.order[*slot as usize] = i;
    }

    /// After every point is placed, `start[k + 1]` holds key k's start: shift back by one.
    pub fn finish(&mut self) {
        let total = self.order.len() as u32;
        self.start.copy_within(1.., 0);
        *self.start.last_mut().expect("reset first") = total;
    }

    #[inline]
    pub fn of(&self, key: usize) -> &[u32] {
        &self.order[self.start[key] as usize..self.start[key + 1] as usize]
    }
}

/// Everything the stages look up in the base scan, rebuilt per scan into the same memory.
#[derive(Default)]
pub struct ScanIndex {
    pub grid: SurfaceGrid,
    pub azimuth: AzimuthIndex,
    pub intensity: ScanIntensity,
    /// Highest instance id in the scan (inserted objects take the ids above it).
    pub max_instance: u16,
}

impl ScanIndex {
    pub fn rebuild(
        &mut self,
        points: &[Point],
        labels: &[Label],
        surfaces: &AllowedSurfaces,
        rules: &PlacementRules,
    ) {
        // Keys first, in branch-free loops that vectorise.
        self.grid.compute_keys(points, labels, surfaces, rules);
        self.azimuth.compute_keys(points);
        // Then one interleaved pass for everything that is a chain.
        let (grid, azimuth) = (&mut self.grid, &mut self.azimuth);
        let (mut sum, mut lo, mut hi) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
        let mut max_instance = 0u16;
        for (i, (p, l)) in points.iter().zip(labels).enumerate() {
            grid.count(i);
            azimuth.count(i);
            let v = p[3] as f64;
            sum += v;
            // Comparisons, not f64::min/max: the input is finite, and these compile to
            // single instructions where min/max need NaN handling.
            if v < lo {
                lo = v;
            }
            if v > hi {
                hi = v;
            }
            max_instance = max_instance.max(l.instance());
        }
        self.intensity = ScanIntensity {
            mean: sum / points.len().max(1) as f64,
            min: lo,
            max: hi,
        };
        self.max_instance = max_instance;
        grid.offsets();
        azimuth.offsets();
        for i in (0..points.len()).rev() {
            grid.place(i);
            azimuth.place(i);
        }
        grid.finish();
        azimuth.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counting_sort_is_stable_and_complete() {
        let keys = [3u32, 0, 3, 1, 0, 3];
        let mut b = Buckets::default();
        b.reset(5);
        for &k in &keys {
            b.count(k);
        }
        b.offsets();
        for (i, &k) in keys.iter().enumerate().rev() {
            b.place(k, i as u32);
        }
        b.finish();
        assert_eq!(b.of(0), &[1, 4]);
        assert_eq!(b.of(1), &[3]);
        assert_eq!(b.of(2), &[] as &[u32]);
        assert_eq!(b.of(3), &[0, 2, 5]);
        assert_eq!(b.of(4), &[] as &[u32]);
    }
}
