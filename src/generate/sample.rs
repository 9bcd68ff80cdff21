//! Stage "sample": what to insert into a scan (PROTOCOL.md sections 1-2), and the dense surface
//! sampling of a placed mesh.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::manifest::{ClassTable, SplitRules};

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

/// Dense deterministic sampling of the placed mesh: each triangle gets a regular barycentric
/// grid whose spacing is half the range-image cell size at the triangle's nearest corner, so
/// every cell the triangle covers receives samples (PROTOCOL.md section 4).
pub fn sample_surface(
    placed: &[[f64; 3]],
    triangles: &[[u32; 3]],
    cell_angle: f64,
    out: &mut Vec<SurfaceSample>,
) {
    out.clear();
    const MAX_SUBDIV: usize = 400;
    for (ti, t) in triangles.iter().enumerate() {
        let [a, b, c] = t.map(|i| placed[i as usize]);
        let d = [a, b, c]
            .iter()
            .map(|v| norm(*v))
            .fold(f64::INFINITY, f64::min)
            .max(0.5);
        let spacing = 0.5 * d * cell_angle;
        let edge = dist(a, b).max(dist(b, c)).max(dist(a, c));
        let n = ((edge / spacing).ceil() as usize).clamp(1, MAX_SUBDIV);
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
    let (s, c) = pose.yaw.sin_cos();
    out.extend(vertices.iter().map(|v| {
        let (x, y, z) = (v[0] * pose.scale, v[1] * pose.scale, v[2] * pose.scale);
        [c * x - s * y + pose.x, s * x + c * y + pose.y, z + pose.z]
    }));
}

pub fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_denser_than_cells() {
        // A 1 m triangle 10 m away; cell angle 0.003 rad -> spacing 15 mm.
        let placed = [[10.0, 0.0, 0.0], [10.0, 1.0, 0.0], [10.0, 0.0, 1.0]];
        let mut out = Vec::new();
        sample_surface(&placed, &[[0, 1, 2]], 0.003, &mut out);
        let n = ((1.0f64.hypot(1.0)) / (0.5 * 10.0 * 0.003)).ceil() as usize;
        assert_eq!(out.len(), (n + 1) * (n + 2) / 2);
        assert!(out
            .iter()
            .all(|s| (s.p[0] - 10.0).abs() < 1e-12 && s.p[1] >= -1e-12 && s.p[2] >= -1e-12));
    }
}
