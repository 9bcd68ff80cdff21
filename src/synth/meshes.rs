//! A ModelNet40-like tree of recognisable procedural shapes for the 29 classes, in arbitrary
//! units (inch-like) with z up, including ModelNet's quirks (fused header, CRLF).

use std::path::Path;

use crate::error::Result;
use crate::io::write_atomic_bytes;

use super::geometry::Builder;

fn legs(b: &mut Builder, w: f64, d: f64, h: f64, t: f64) {
    for (x, y) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let (cx, cy) = (x * (w / 2.0 - t), y * (d / 2.0 - t));
        b.cuboid(
            [cx - t / 2.0, cy - t / 2.0, 0.0],
            [cx + t / 2.0, cy + t / 2.0, h],
            0,
        );
    }
}

fn open_box(b: &mut Builder, w: f64, d: f64, h: f64, t: f64) {
    b.cuboid([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, d / 2.0, t], 0);
    b.cuboid([-w / 2.0, -d / 2.0, 0.0], [-w / 2.0 + t, d / 2.0, h], 0);
    b.cuboid([w / 2.0 - t, -d / 2.0, 0.0], [w / 2.0, d / 2.0, h], 0);
    b.cuboid([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, -d / 2.0 + t, h], 0);
    b.cuboid([-w / 2.0, d / 2.0 - t, 0.0], [w / 2.0, d / 2.0, h], 0);
}

/// The shape of a class, in file units; `variant` perturbs proportions.
pub fn shape(class: &str, variant: usize) -> Builder {
    let mut b = Builder::default();
    let v = 1.0 + 0.1 * variant as f64;
    match class {
        "bathtub" => open_box(&mut b, 60.0 * v, 30.0, 22.0, 2.0),
        "bed" => {
            b.cuboid([-40.0 * v, -30.0, 0.0], [40.0 * v, 30.0, 20.0], 0);
            b.cuboid([-42.0 * v, -30.0, 0.0], [-40.0 * v, 30.0, 40.0], 0);
        }
        "bookshelf" => {
            open_box(&mut b, 36.0, 12.0, 70.0 * v, 1.5);
            for k in 1..4 {
                let z = 70.0 * v * k as f64 / 4.0;
                b.cuboid([-18.0, -6.0, z], [18.0, 6.0, z + 1.5], 0);
            }
        }
        "bottle" => b.lathe(
            0.0,
            0.0,
            &[
                (0.0, 0.0),
                (3.0, 0.0),
                (3.0, 8.0 * v),
                (1.0, 10.0 * v),
                (1.0, 12.0 * v),
                (0.0, 12.0 * v),
            ],
            16,
            0,
        ),
        "bowl" => b.lathe(
            0.0,
            0.0,
            &[
                (0.0, 0.0),
                (3.0, 0.0),
                (7.0, 3.0),
                (8.0 * v, 4.0),
                (7.0, 1.0),
                (0.0, 1.0),
            ],
            20,
            0,
        ),
        "chair" => {
            legs(&mut b, 18.0, 18.0, 18.0, 1.5);
            b.cuboid([-9.0, -9.0, 18.0], [9.0, 9.0, 20.0], 0);
            b.cuboid([-9.0, 7.5, 20.0], [9.0, 9.0, 36.0 * v], 0);
        }
        "cup" => b.lathe(
            0.0,
            0.0,
            &[
                (0.0, 0.0),
                (3.0, 0.0),
                (3.5 * v, 8.0),
                (3.0, 8.0),
                (2.5, 1.0),
                (0.0, 1.0),
            ],
            16,
            0,
        ),
        "desk" => {
            b.cuboid([-30.0 * v, -15.0, 28.0], [30.0 * v, 15.0, 30.0], 0);
            b.cuboid([-30.0 * v, -15.0, 0.0], [-28.0 * v, 15.0, 28.0], 0);
            b.cuboid([16.0 * v, -15.0, 0.0], [30.0 * v, 15.0, 28.0], 0);
        }
        "dresser" => b.cuboid([-20.0 * v, -10.0, 0.0], [20.0 * v, 10.0, 36.0], 0),
        "flower_pot" => b.lathe(
            0.0,
            0.0,
            &[
                (0.0, 0.0),
                (4.0, 0.0),
                (6.0 * v, 9.0),
                (5.5, 9.0),
                (0.0, 8.0),
            ],
            18,
            0,
        ),
        "glass_box" => b.cuboid([-10.0 * v, -10.0, 0.0], [10.0 * v, 10.0, 15.0], 0),
        "lamp" => {
            b.lathe(
                0.0,
                0.0,
                &[(0.0, 0.0), (5.0, 0.0), (5.0, 1.0), (0.0, 1.0)],
                16,
                0,
            );
            b.lathe(
                0.0,
                0.0,
                &[(0.0, 1.0), (0.6, 1.0), (0.6, 40.0 * v), (0.0, 40.0 * v)],
                8,
                0,
            );
            b.lathe(
                0.0,
                0.0,
                &[
                    (0.0, 38.0 * v),
                    (8.0, 34.0 * v),
                    (4.0, 46.0 * v),
                    (0.0, 46.0 * v),
                ],
                16,
                0,
            );
        }
        "laptop" => {
            b.cuboid([-7.0 * v, -5.0, 0.0], [7.0 * v, 5.0, 0.8], 0);
            b.quad(
                [-7.0 * v, 5.0, 0.8],
                [7.0 * v, 5.0, 0.8],
                [7.0 * v, 7.0, 10.0],
                [-7.0 * v, 7.0, 10.0],
                0,
            );
        }
        "mantel" => {
            b.cuboid([-30.0 * v, -6.0, 0.0], [-20.0 * v, 6.0, 40.0], 0);
            b.cuboid([20.0 * v, -6.0, 0.0], [30.0 * v, 6.0, 40.0], 0);
            b.cuboid([-34.0 * v, -8.0, 40.0], [34.0 * v, 8.0, 44.0], 0);
        }
        "monitor" => {
            b.cuboid([-4.0, -3.0, 0.0], [4.0, 3.0, 0.5], 0);
            b.cuboid([-0.5, -0.5, 0.5], [0.5, 0.5, 5.0], 0);
            b.cuboid([-11.0 * v, -0.6, 5.0], [11.0 * v, 0.6, 18.0], 0);
        }
        "night_stand" => {
            legs(&mut b, 18.0, 16.0, 6.0, 1.5);
            b.cuboid([-9.0, -8.0, 6.0], [9.0, 8.0, 22.0 * v], 0);
        }
        "piano" => {
            b.cuboid([-28.0 * v, -12.0, 0.0], [28.0 * v, 12.0, 48.0], 0);
            b.cuboid([-28.0 * v, -20.0, 26.0], [28.0 * v, -12.0, 29.0], 0);
        }
        "radio" => {
            b.cuboid([-8.0 * v, -3.0, 0.0], [8.0 * v, 3.0, 8.0], 0);
            b.lathe(
                6.0,
                0.0,
                &[(0.0, 8.0), (0.3, 8.0), (0.3, 16.0), (0.0, 16.0)],
                6,
                0,
            );
        }
        "range_hood" => {
            b.lathe(
                0.0,
                0.0,
                &[
                    (18.0 * v, 0.0),
                    (18.0 * v, 3.0),
                    (5.0, 12.0),
                    (5.0, 30.0),
                    (0.0, 30.0),
                ],
                4,
                0,
            );
        }
        "sink" => {
            open_box(&mut b, 24.0 * v, 18.0, 8.0, 1.0);
            b.cuboid([-2.0, -1.0, -24.0], [2.0, 1.0, 0.0], 0);
        }
        "sofa" => {
            b.cuboid([-35.0 * v, -15.0, 0.0], [35.0 * v, 15.0, 16.0], 0);
            b.cuboid([-35.0 * v, 10.0, 16.0], [35.0 * v, 15.0, 32.0], 0);
            b.cuboid([-35.0 * v, -15.0, 16.0], [-31.0 * v, 10.0, 24.0], 0);
            b.cuboid([31.0 * v, -15.0, 16.0], [35.0 * v, 10.0, 24.0], 0);
        }
        "stool" => {
            legs(&mut b, 12.0, 12.0, 22.0 * v, 1.2);
            b.lathe(
                0.0,
                0.0,
                &[
                    (0.0, 22.0 * v),
                    (7.0, 22.0 * v),
                    (7.0, 24.0 * v),
                    (0.0, 24.0 * v),
                ],
                16,
                0,
            );
        }
        "table" => {
            legs(&mut b, 50.0 * v, 30.0, 28.0, 2.0);
            b.cuboid([-25.0 * v, -15.0, 28.0], [25.0 * v, 15.0, 30.0], 0);
        }
        "tent" => {
            let (w, d, h) = (40.0 * v, 50.0, 35.0);
            b.quad([-w, -d, 0.0], [w, -d, 0.0], [w, 0.0, h], [-w, 0.0, h], 0);
            b.quad([w, d, 0.0], [-w, d, 0.0], [-w, 0.0, h], [w, 0.0, h], 0);
            let (p, q, r) = (
                b.vertex([-w, -d, 0.0]),
                b.vertex([-w, d, 0.0]),
                b.vertex([-w, 0.0, h]),
            );
            b.face(&[p, q, r], 0);
            let (p, q, r) = (
                b.vertex([w, d, 0.0]),
                b.vertex([w, -d, 0.0]),
                b.vertex([w, 0.0, h]),
            );
            b.face(&[p, q, r], 0);
        }
        "toilet" => {
            b.lathe(
                0.0,
                0.0,
                &[
                    (0.0, 0.0),
                    (5.0, 0.0),
                    (6.0, 10.0),
                    (8.0 * v, 15.0),
                    (0.0, 15.0),
                ],
                16,
                0,
            );
            b.cuboid([-8.0, 6.0, 10.0], [8.0, 12.0, 30.0], 0);
        }
        "tv_stand" => {
            b.cuboid([-25.0 * v, -10.0, 0.0], [25.0 * v, 10.0, 3.0], 0);
            b.cuboid([-25.0 * v, -10.0, 18.0], [25.0 * v, 10.0, 21.0], 0);
            b.cuboid([-25.0 * v, -10.0, 0.0], [-23.0 * v, 10.0, 18.0], 0);
            b.cuboid([23.0 * v, -10.0, 0.0], [25.0 * v, 10.0, 18.0], 0);
        }
        "vase" => b.lathe(
            0.0,
            0.0,
            &[
                (0.0, 0.0),
                (3.0, 0.0),
                (6.0, 6.0),
                (3.0, 14.0 * v),
                (4.0, 18.0 * v),
                (0.0, 17.0 * v),
            ],
            18,
            0,
        ),
        "wardrobe" => b.cuboid([-24.0 * v, -12.0, 0.0], [24.0 * v, 12.0, 72.0], 0),
        "xbox" => b.cuboid([-6.0, -2.0 * v, 0.0], [6.0, 2.0 * v, 12.0], 0),
        other => panic!("no procedural shape for class {other}"),
    }
    b
}

/// Write `<root>/<class>/train/<class>_000K.off` for every class of the table, `per_class`
/// models each. The first model of bathtub uses the fused header, of chair CRLF line endings.
pub fn write_modelnet_tree(root: &Path, classes: &[String], per_class: usize) -> Result<()> {
    for class in classes {
        for k in 0..per_class {
            let b = shape(class, k);
            let fused = class == "bathtub" && k == 0;
            let crlf = class == "chair" && k == 0;
            let path = root
                .join(class)
                .join("train")
                .join(format!("{class}_{:04}.off", k + 1));
            write_atomic_bytes(&path, b.to_off(fused, crlf).as_bytes())?;
        }
    }
    Ok(())
}
