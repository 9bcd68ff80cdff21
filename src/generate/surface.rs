//! Dense deterministic surface sampling of a placed mesh (§4): the samples the range image
//! sees of an object before occlusion.

use crate::math::{atan2, hypot};

/// A point on the placed mesh surface, with the triangle it lies on (for its normal).
#[derive(Debug, Clone, Copy)]
pub struct SurfaceSample {
    pub p: [f64; 3],
    pub tri: u32,
}

/// Dense deterministic sampling of the placed mesh (§4), fine enough that
/// every cell a triangle covers receives samples, judged from the corners' own angles:
///
/// - the triangle is seen from the corner `a` opposite its longest edge `bc`;
/// - samples lie on the lattice a + (i / n_b)(b - a) + (j / n_c)(c - a) inside the triangle,
///   each step spanning at most half a cell in azimuth and in elevation (so every cell lying
///   inside the triangle holds a lattice point), plus the edge bc at the same pitch;
/// - n_b and n_c are chosen per edge, so a long thin triangle costs its area, not the square
///   of its length, and an edge along a beam costs nothing.
pub fn sample_surface(
    placed: &[[f64; 3]],
    triangles: &[[u32; 3]],
    (cell_az, cell_el): (f64, f64),
    angles: &mut Vec<[f64; 2]>,
    out: &mut Vec<SurfaceSample>,
) {
    use std::f64::consts::{PI, TAU};
    out.clear();
    angles.clear();
    angles.extend(
        placed
            .iter()
            .map(|v| [atan2(v[1], v[0]), atan2(v[2], hypot(v[0], v[1]))]),
    );
    // Steps along an edge so that each spans at most half a cell in both directions. No cap:
    // the count is bounded by the edge's own angular span (at most half a turn in azimuth),
    // so a large face near the sensor gets every step it needs.
    let steps = |p: [f64; 2], q: [f64; 2]| {
        let daz = (p[0] - q[0]).abs();
        let daz = if daz > PI { TAU - daz } else { daz };
        let cells = (daz / cell_az).max((p[1] - q[1]).abs() / cell_el);
        ((2.0 * cells).ceil() as usize).max(1)
    };
    for (ti, t) in triangles.iter().enumerate() {
        let g = t.map(|i| angles[i as usize]);
        // Edge k is the one opposite corner k; the first longest one is bc.
        let edge = [steps(g[1], g[2]), steps(g[2], g[0]), steps(g[0], g[1])];
        let k = (0..3).fold(0, |best, e| if edge[e] > edge[best] { e } else { best });
        let [ia, ib, ic] = [k, (k + 1) % 3, (k + 2) % 3].map(|e| t[e] as usize);
        let (a, b, c) = (placed[ia], placed[ib], placed[ic]);
        let (nb, nc, na) = (edge[(k + 2) % 3], edge[(k + 1) % 3], edge[k]);
        let tri = ti as u32;
        let (inv_b, inv_c) = (1.0 / nb as f64, 1.0 / nc as f64);
        for i in 0..=nb {
            // i / n_b + j / n_c <= 1, in integers.
            for j in 0..=(nc * (nb - i)) / nb {
                let (wb, wc) = (i as f64 * inv_b, j as f64 * inv_c);
                let wa = 1.0 - wb - wc;
                out.push(SurfaceSample {
                    p: [
                        wa * a[0] + wb * b[0] + wc * c[0],
                        wa * a[1] + wb * b[1] + wc * c[1],
                        wa * a[2] + wb * b[2] + wc * c[2],
                    ],
                    tri,
                });
            }
        }
        // The edge bc between its ends (the lattice has b and c).
        let inv_a = 1.0 / na as f64;
        for l in 1..na {
            let w = l as f64 * inv_a;
            out.push(SurfaceSample {
                p: [
                    (1.0 - w) * b[0] + w * c[0],
                    (1.0 - w) * b[1] + w * c[1],
                    (1.0 - w) * b[2] + w * c[2],
                ],
                tri,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::project::{kitti, Projection};

    /// The cells the samples of `placed` / `tris` fall in.
    fn sampled_cells(
        proj: &Projection,
        placed: &[[f64; 3]],
        tris: &[[u32; 3]],
    ) -> std::collections::BTreeSet<usize> {
        let (mut angles, mut out) = (Vec::new(), Vec::new());
        sample_surface(placed, tris, proj.cell_size(), &mut angles, &mut out);
        out.iter()
            .map(|s| proj.cell(s.p[0], s.p[1], s.p[2]).0)
            .collect()
    }

    /// A 2.5 m x 2 m face standing square to the sensor, `d` metres in front of it (the
    /// ground 1.73 m below): every cell whose centre ray hits the face holds a sample.
    fn uncovered_cells_of_near_face(d: f64) -> (usize, usize) {
        let proj = kitti();
        let (y0, y1, z0, z1) = (-1.25, 1.25, -1.73, 0.27);
        let placed = [[d, y0, z0], [d, y1, z0], [d, y1, z1], [d, y0, z1]];
        let sampled = sampled_cells(&proj, &placed, &[[0, 1, 2], [0, 2, 3]]);
        let (mut covered, mut missing) = (0, 0);
        for cell in 0..proj.h * proj.w {
            let (el, az) = proj.cell_angles(cell);
            let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            if dir[0] <= 0.0 {
                continue;
            }
            let t = d / dir[0];
            let (y, z) = (t * dir[1], t * dir[2]);
            if y > y0 && y < y1 && z > z0 && z < z1 {
                covered += 1;
                missing += !sampled.contains(&cell) as usize;
            }
        }
        (covered, missing)
    }

    #[test]
    fn a_large_face_near_the_sensor_leaves_no_covered_cell_empty() {
        for d in [1.8, 3.0] {
            let (covered, missing) = uncovered_cells_of_near_face(d);
            assert!(covered > 1000, "{covered} cells covered at {d} m");
            assert_eq!(
                missing, 0,
                "{missing} of {covered} covered cells without a sample at {d} m"
            );
        }
    }

    #[test]
    fn every_covered_cell_receives_samples() {
        use rand::{Rng, SeedableRng};
        let proj = kitti();
        // A slanted 1.5 m triangle 8 m away, one seen almost edge-on, and a 2 m sliver (a
        // table leg's face) standing 6 m away.
        let placed = [
            [8.0, -0.5, -1.7],
            [8.6, 0.9, -1.6],
            [7.7, 0.2, -0.3],
            [12.0, 2.0, -1.7],
            [14.0, 2.05, -1.7],
            [13.0, 2.02, -0.5],
            [6.0, -1.0, -1.7],
            [6.0, -0.96, -1.7],
            [6.0, -1.0, 0.3],
        ];
        let tris = [[0, 1, 2], [3, 4, 5], [6, 7, 8]];
        let sampled = sampled_cells(&proj, &placed, &tris);
        let (mut angles, mut out) = (Vec::new(), Vec::new());
        sample_surface(&placed, &tris, proj.cell_size(), &mut angles, &mut out);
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
        // Per-edge pitch: the sliver costs its area, not the square of its length (one
        // uniform pitch for all three edges needed 4.6x as many samples here).
        assert!(
            out.len() < 3_000,
            "{} samples: far denser than needed",
            out.len()
        );
    }
}
