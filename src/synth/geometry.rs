//! A small triangle-soup builder for procedural scenes and objects.

/// Polygons (3 or 4 corners, as OFF allows) over a shared vertex list, each with a tag.
#[derive(Debug, Default, Clone)]
pub struct Builder {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<Vec<u32>>,
    pub tags: Vec<u8>,
}

impl Builder {
    pub fn vertex(&mut self, v: [f64; 3]) -> u32 {
        self.vertices.push(v);
        (self.vertices.len() - 1) as u32
    }

    pub fn face(&mut self, corners: &[u32], tag: u8) {
        self.faces.push(corners.to_vec());
        self.tags.push(tag);
    }

    pub fn quad(&mut self, a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3], tag: u8) {
        let i = [a, b, c, d].map(|v| self.vertex(v));
        self.face(&i, tag);
    }

    /// Closed axis-aligned box.
    pub fn cuboid(&mut self, lo: [f64; 3], hi: [f64; 3], tag: u8) {
        let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        self.oriented_box(
            lo[0] + size[0] / 2.0,
            lo[1] + size[1] / 2.0,
            lo[2],
            size,
            0.0,
            tag,
        );
    }

    /// Box of the given size rotated by `yaw` about z, standing at (x, y, z0).
    pub fn oriented_box(&mut self, x: f64, y: f64, z0: f64, size: [f64; 3], yaw: f64, tag: u8) {
        let (s, c) = crate::math::sin_cos(yaw);
        let first = self.vertices.len() as u32;
        for k in 0..8 {
            let lx = if k & 1 == 0 { -0.5 } else { 0.5 } * size[0];
            let ly = if k & 2 == 0 { -0.5 } else { 0.5 } * size[1];
            let z = z0 + if k & 4 == 0 { 0.0 } else { size[2] };
            self.vertex([x + c * lx - s * ly, y + s * lx + c * ly, z]);
        }
        for f in [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ] {
            self.face(&f.map(|k| first + k), tag);
        }
    }

    /// Surface of revolution about the vertical axis through (cx, cy): `profile` is (radius, z)
    /// from bottom to top; a zero radius closes the end.
    pub fn lathe(&mut self, cx: f64, cy: f64, profile: &[(f64, f64)], segments: usize, tag: u8) {
        let rings: Vec<Vec<u32>> = profile
            .iter()
            .map(|&(r, z)| {
                (0..segments)
                    .map(|k| {
                        let a = std::f64::consts::TAU * k as f64 / segments as f64;
                        {
                            let (s, c) = crate::math::sin_cos(a);
                            self.vertex([cx + r * c, cy + r * s, z])
                        }
                    })
                    .collect()
            })
            .collect();
        for w in rings.windows(2) {
            for k in 0..segments {
                let k1 = (k + 1) % segments;
                self.face(&[w[0][k], w[0][k1], w[1][k1], w[1][k]], tag);
            }
        }
    }

    /// Triangles with their tag (quads fan-split).
    pub fn triangles(&self) -> Vec<([u32; 3], u8)> {
        let mut out = Vec::new();
        for (f, &t) in self.faces.iter().zip(&self.tags) {
            for j in 1..f.len() - 1 {
                out.push(([f[0], f[j], f[j + 1]], t));
            }
        }
        out
    }

    /// OFF text. `fused` writes ModelNet's malformed `OFF<nv> <nf> 0` header; `crlf` uses CRLF.
    pub fn to_off(&self, fused: bool, crlf: bool) -> String {
        let nl = if crlf { "\r\n" } else { "\n" };
        let mut s = String::new();
        if fused {
            s += &format!("OFF{} {} 0{nl}", self.vertices.len(), self.faces.len());
        } else {
            s += &format!("OFF{nl}{} {} 0{nl}", self.vertices.len(), self.faces.len());
        }
        for v in &self.vertices {
            s += &format!("{:.4} {:.4} {:.4}{nl}", v[0], v[1], v[2]);
        }
        for f in &self.faces {
            s += &f.len().to_string();
            for i in f {
                s += &format!(" {i}");
            }
            s += nl;
        }
        s
    }
}
