//! Stage "sample": what to insert into a scan (PROTOCOL.md sections 1-2), and the dense surface
//! sampling of a placed mesh.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::manifest::{ClassTable, SplitRules};
use crate::math::{atan2, hypot, sin_cos};

use super::models::MeshCache;
use super::place::Pose;

/// One object to insert, before placement.
#[derive(Debug, Clone)]
pub struct ObjectDraw {
    pub class: String,
    pub model: usize,
    /// Largest bounding-box extent in metres.
    pub size_m: f64,
    pub yaw: f64,
}

/// Bernoulli per scan, then the object count, then class / model / size / yaw per object.
/// Every class of the table is drawn with equal probability; the model uniformly within it.
pub fn draw_objects(
    split: &SplitRules,
    classes: &ClassTable,
    models: &MeshCache,
    rng: &mut ChaCha8Rng,
) -> Vec<ObjectDraw> {
    if rng.random::<f64>() >= split.anomalous_fraction {
        return Vec::new();
    }
    let u: f64 = rng.random();
    let mut acc = 0.0;
    let mut count = split.object_count_probs.len();
    for (k, p) in split.object_count_probs.iter().enumerate() {
        acc += p;
        if u < acc {
            count = k + 1;
            break;
        }
    }
    (0..count)
        .map(|_| {
            let class = &classes.classes[rng.random_range(0..classes.classes.len())];
            let model = rng.random_range(0..models.models_of(&class.name));
            let [lo, hi] = class.size_m;
            let size_m = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
            ObjectDraw {
                class: class.name.clone(),
                model,
                size_m,
                yaw,
            }
        })
        .collect()
}

/// A point on the placed mesh surface, with the triangle it lies on (for its normal).
#[derive(Debug, Clone, Copy)]
pub struct SurfaceSample {
    pub p: [f64; 3],
    pub tri: u32,
}

/// Dense deterministic sampling of the placed mesh (PROTOCOL.md section 4): each triangle gets
/// a regular barycentric grid fine enough that no sub-triangle edge spans more than half a cell
/// in azimuth or in elevation, judged from the corners' own angles. So every cell the triangle
/// covers receives samples, while an edge along a beam costs nothing and a vertical face is
/// not sampled at the (finer) azimuth pitch in elevation.
pub fn sample_surface(
    placed: &[[f64; 3]],
    triangles: &[[u32; 3]],
    (cell_az, cell_el): (f64, f64),
    angles: &mut Vec<[f64; 2]>,
    out: &mut Vec<SurfaceSample>,
) {
    use std::f64::consts::{PI, TAU};
    out.clear();
    const MAX_SUBDIV: usize = 400;
    angles.clear();
    angles.extend(
        placed
            .iter()
            .map(|v| [atan2(v[1], v[0]), atan2(v[2], hypot(v[0], v[1]))]),
    );
    for (ti, t) in triangles.iter().enumerate() {
        let [a, b, c] = t.map(|i| placed[i as usize]);
        let [ga, gb, gc] = t.map(|i| angles[i as usize]);
        let span = |p: [f64; 2], q: [f64; 2]| {
            let daz = (p[0] - q[0]).abs();
            let daz = if daz > PI { TAU - daz } else { daz };
            (daz / cell_az).max((p[1] - q[1]).abs() / cell_el)
        };
        let cells = span(ga, gb).max(span(gb, gc)).max(span(ga, gc));
        let n = ((2.0 * cells).ceil() as usize).clamp(1, MAX_SUBDIV);
        let inv = 1.0 / n as f64;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (wb, wc) = (i as f64 * inv, j as f64 * inv);
                let wa = 1.0 - wb - wc;
                out.push(SurfaceSample {
                    p: [
                        wa * a[0] + wb * b[0] + wc * c[0],
                        wa * a[1] + wb * b[1] + wc * c[1],
                        wa * a[2] + wb * b[2] + wc * c[2],
                    ],
                    tri: ti as u32,
                });
            }
        }
    }
}

/// Apply the placement to the prepared mesh vertices.
pub fn place_vertices(vertices: &[[f64; 3]], pose: &Pose, out: &mut Vec<[f64; 3]>) {
    out.clear();
    let (s, c) = sin_cos(pose.yaw);
    out.extend(vertices.iter().map(|v| {
        let (x, y, z) = (v[0] * pose.scale, v[1] * pose.scale, v[2] * pose.scale);
        [c * x - s * y + pose.x, s * x + c * y + pose.y, z + pose.z]
    }));
}

pub fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_covered_cell_receives_samples() {
        use crate::generate::project::Projection;
        use crate::manifest::Sensor;
        use rand::{Rng, SeedableRng};
        let proj = Projection::new(&Sensor {
            beams: 64,
            fov_up_deg: 3.0,
            fov_down_deg: -25.0,
            width: 2048,
        });
        // A slanted 1.5 m triangle 8 m away, and one seen almost edge-on.
        let placed = [
            [8.0, -0.5, -1.7],
            [8.6, 0.9, -1.6],
            [7.7, 0.2, -0.3],
            [12.0, 2.0, -1.7],
            [14.0, 2.05, -1.7],
            [13.0, 2.02, -0.5],
        ];
        let tris = [[0, 1, 2], [3, 4, 5]];
        let (mut angles, mut out) = (Vec::new(), Vec::new());
        sample_surface(&placed, &tris, proj.cell_size(), &mut angles, &mut out);
        let sampled: std::collections::BTreeSet<usize> = out
            .iter()
            .map(|s| proj.cell(s.p[0], s.p[1], s.p[2]).0)
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (mut hit, mut total) = (0, 0);
        for t in tris {
            let [a, b, c] = t.map(|i| placed[i as usize]);
            for _ in 0..20_000 {
                let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let p: Vec<f64> = (0..3)
                    .map(|k| a[k] + u * (b[k] - a[k]) + v * (c[k] - a[k]))
                    .collect();
                total += 1;
                hit += sampled.contains(&proj.cell(p[0], p[1], p[2]).0) as usize;
            }
        }
        // Only slivers at cell corners may escape a half-cell grid.
        assert!(
            hit as f64 >= 0.998 * total as f64,
            "{hit}/{total} surface points in sampled cells"
        );
        assert!(
            out.len() < 20_000,
            "{} samples: far denser than needed",
            out.len()
        );
    }
}
