//! Two reference methods for the demo and the benchmarks: an uninformed one (random scores)
//! and a geometric one (height above the lowest return around the point).

use std::collections::HashMap;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::Result;
use crate::io::{read_scan, write_atomic_bytes, Point};
use crate::layout::list_scans;
use crate::manifest::BaseLayout;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    Random,
    HeightAboveGround,
}

impl Baseline {
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Random => "random",
            Baseline::HeightAboveGround => "height",
        }
    }

    pub fn scores(self, points: &[Point], seed: u64) -> Vec<f32> {
        match self {
            Baseline::Random => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                points.iter().map(|_| rng.random::<f32>()).collect()
            }
            Baseline::HeightAboveGround => height_above_ground(points),
        }
    }
}

/// z minus the lowest z within the 3 x 3 neighbourhood of 1 m cells; low objects on the road
/// score above the road, but so do cars and walls, so it is informative, not good.
pub fn height_above_ground(points: &[Point]) -> Vec<f32> {
    let key = |p: &Point| ((p[0].floor() as i32), (p[1].floor() as i32));
    let mut lowest: HashMap<(i32, i32), f32> = HashMap::new();
    for p in points {
        let e = lowest.entry(key(p)).or_insert(f32::INFINITY);
        *e = e.min(p[2]);
    }
    points
        .iter()
        .map(|p| {
            let (i, j) = key(p);
            let mut g = f32::INFINITY;
            for di in -1..=1 {
                for dj in -1..=1 {
                    if let Some(z) = lowest.get(&(i + di, j + dj)) {
                        g = g.min(*z);
                    }
                }
            }
            // Far above the ground is a building or tree, not debris on the road.
            let h = p[2] - g;
            if h > 2.5 {
                0.0
            } else {
                h
            }
        })
        .collect()
}

/// Write `sequences/<seq>/scores/<id>.bin` for every scan of a generated dataset.
pub fn write_predictions(dataset: &Path, out: &Path, baseline: Baseline) -> Result<()> {
    let scans = list_scans(dataset, BaseLayout::Semantickitti, None)?;
    scans.par_iter().enumerate().try_for_each(|(k, s)| {
        let points = read_scan(&s.scan)?;
        let scores = baseline.scores(&points, k as u64);
        let bytes: Vec<u8> = scores.iter().flat_map(|v| v.to_le_bytes()).collect();
        write_atomic_bytes(
            &out.join("sequences")
                .join(&s.sequence)
                .join("scores")
                .join(format!("{}.bin", s.id)),
            &bytes,
        )
    })
}
