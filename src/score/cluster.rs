//! Anomaly instances from point scores alone, for the object-level metrics of methods that
//! predict no instances: the points above a threshold (within the evaluated 2.5–50 m) grouped
//! by Euclidean clustering. With DBSCAN's `min_samples = 1` (what STU's
//! `generate_dbscan_instances.py` intends, eps = 1 m) every point is a core point, so the
//! clusters are exactly the connected components of the graph "distance <= radius"; that is
//! computed here in linear time with a voxel grid of the radius and union-find, and labelled
//! deterministically in the order of each cluster's first point.

use std::collections::HashMap;

use serde::Serialize;

/// How the points that form instances are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdRule {
    /// score > T (STU's script, default 0.5).
    Fixed(f64),
    /// score >= the method's own FPR@95 threshold (the ROC point's rule).
    AtFpr95,
}

/// The clustering settings, as recorded in the score report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Clustering {
    pub rule: ThresholdRule,
    pub radius_m: f64,
    /// Clusters with fewer points are not instances (1 keeps every cluster, as DBSCAN with
    /// min_samples 1 does).
    pub min_points: usize,
}

impl Default for Clustering {
    fn default() -> Self {
        Clustering {
            rule: ThresholdRule::Fixed(0.5),
            radius_m: 1.0,
            min_points: 1,
        }
    }
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up; // path halving
        i = up;
    }
    i
}

/// Cluster labels of `points`: 1, 2, … in order of each cluster's first point; two points
/// share a label exactly when a chain of points at most `radius` apart joins them. Clusters of
/// fewer than `min_points` points get 0 and the rest are numbered without gaps.
pub fn cluster(points: &[[f32; 3]], radius: f64, min_points: usize) -> Vec<u32> {
    let n = points.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let r2 = radius * radius;
    let voxel = |p: &[f32; 3]| {
        let k = |v: f32| (v as f64 / radius).floor() as i64;
        (k(p[0]), k(p[1]), k(p[2]))
    };
    // Points by voxel, in ascending index order within each voxel.
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        grid.entry(voxel(p)).or_default().push(i as u32);
    }
    let d2 = |a: &[f32; 3], b: &[f32; 3]| {
        let (x, y, z) = (
            a[0] as f64 - b[0] as f64,
            a[1] as f64 - b[1] as f64,
            a[2] as f64 - b[2] as f64,
        );
        x * x + y * y + z * z
    };
    for (i, p) in points.iter().enumerate() {
        let (vx, vy, vz) = voxel(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(others) = grid.get(&(vx + dx, vy + dy, vz + dz)) else {
                        continue;
                    };
                    for &j in others {
                        if (j as usize) > i && d2(p, &points[j as usize]) <= r2 {
                            let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j));
                            if a != b {
                                // The smaller index is the root: roots are first points.
                                let (lo, hi) = (a.min(b), a.max(b));
                                parent[hi as usize] = lo;
                            }
                        }
                    }
                }
            }
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|i| find(&mut parent, i)).collect();
    let mut size = vec![0usize; n];
    for &r in &roots {
        size[r as usize] += 1;
    }
    let mut label_of_root = vec![0u32; n];
    let mut next = 0;
    roots
        .iter()
        .enumerate()
        .map(|(i, &r)| {
            if size[r as usize] < min_points {
                return 0;
            }
            if r as usize == i {
                next += 1;
                label_of_root[i] = next;
            }
            label_of_root[r as usize]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The definition, in O(n²): components of the "distance <= radius" graph.
    fn brute_force(points: &[[f32; 3]], radius: f64, min_points: usize) -> Vec<u32> {
        let n = points.len();
        let mut comp: Vec<usize> = (0..n).collect();
        let d2 = |a: &[f32; 3], b: &[f32; 3]| {
            (0..3)
                .map(|k| (a[k] as f64 - b[k] as f64).powi(2))
                .sum::<f64>()
        };
        loop {
            let mut changed = false;
            for i in 0..n {
                for j in 0..n {
                    if d2(&points[i], &points[j]) <= radius * radius && comp[j] > comp[i] {
                        comp[j] = comp[i];
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let mut size = std::collections::BTreeMap::new();
        for &c in &comp {
            *size.entry(c).or_insert(0usize) += 1;
        }
        let mut label = std::collections::BTreeMap::new();
        comp.iter()
            .map(|c| {
                if size[c] < min_points {
                    return 0;
                }
                let next = label.len() as u32 + 1;
                *label.entry(*c).or_insert(next)
            })
            .collect()
    }

    #[test]
    fn equals_the_brute_force_components_on_random_clouds() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for case in 0..60 {
            let n = rng.random_range(0..220);
            let extent = [2.0f32, 6.0, 15.0][case % 3];
            let mut points: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    [
                        rng.random_range(-extent..extent),
                        rng.random_range(-extent..extent),
                        rng.random_range(-0.5 * extent..0.5 * extent),
                    ]
                })
                .collect();
            // Exact ties at the radius and duplicate points.
            if n > 3 {
                points[1] = [points[0][0] + 1.0, points[0][1], points[0][2]];
                points[2] = points[3];
            }
            for (radius, min_points) in [(1.0, 1), (0.5, 1), (2.0, 3), (1.0, 5)] {
                assert_eq!(
                    cluster(&points, radius, min_points),
                    brute_force(&points, radius, min_points),
                    "case {case}, radius {radius}, min {min_points}"
                );
            }
        }
    }

    #[test]
    fn labels_follow_first_points_and_small_clusters_drop() {
        let p = [
            [10.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [10.5, 0.0, 0.0],
            [0.9, 0.0, 0.0],
            [30.0, 0.0, 0.0],
        ];
        assert_eq!(cluster(&p, 1.0, 1), vec![1, 2, 1, 2, 3]);
        assert_eq!(cluster(&p, 1.0, 2), vec![1, 2, 1, 2, 0]);
        assert!(cluster(&[], 1.0, 1).is_empty());
    }
}
