//! Triangle meshes from ModelNet `.off` (with the quirks real files have) and `.obj` (tobj).

use std::path::Path;

use crate::error::{Error, Result};

/// A triangle mesh in file units, with only the vertices its faces use.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// What the reader had to fix to produce a clean mesh.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Repairs {
    /// The header fused the counts onto the keyword (`OFF3514 3546 0`).
    pub fused_header: bool,
    pub crlf_line_endings: bool,
    /// Polygons with more than three corners, split into triangle fans.
    pub polygons_triangulated: usize,
    /// Faces with a repeated corner or zero area, dropped.
    pub degenerate_faces_dropped: usize,
    /// Vertices no face of the file refers to.
    pub unreferenced_vertices: usize,
    /// Vertices removed in all: the unreferenced ones and those only degenerate faces used
    /// (they would distort the bounding box).
    pub unreferenced_vertices_removed: usize,
}

#[derive(Debug, Clone)]
pub struct LoadedMesh {
    pub mesh: Mesh,
    /// Vertex and face counts as announced by the file, before repair.
    pub file_vertices: usize,
    pub file_faces: usize,
    pub repairs: Repairs,
}

impl Mesh {
    /// Axis-aligned bounding box (min, max).
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (lo, hi)
    }

    pub fn surface_area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| triangle_area(self.vertex(t[0]), self.vertex(t[1]), self.vertex(t[2])))
            .sum()
    }

    pub fn vertex(&self, i: u32) -> [f64; 3] {
        self.vertices[i as usize]
    }
}

/// (b − a) × (c − a): the triangle's normal scaled by twice its area.
pub fn triangle_cross(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

pub fn triangle_area(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let n = triangle_cross(a, b, c);
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// Load `.off` or `.obj` by extension.
pub fn load_mesh(path: &Path) -> Result<LoadedMesh> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
    {
        Some(e) if e == "off" => {
            let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
            parse_off(&bytes).map_err(|m| Error::invalid(path, m))
        }
        Some(e) if e == "obj" => load_obj(path),
        _ => Err(Error::invalid(
            path,
            "unknown mesh format (expected .off or .obj)",
        )),
    }
}

/// Parse an OFF file. Errors are plain messages; [`load_mesh`] adds the path.
pub fn parse_off(bytes: &[u8]) -> std::result::Result<LoadedMesh, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not a text file: {e}"))?;
    let mut repairs = Repairs {
        crlf_line_endings: text.contains("\r\n"),
        ..Repairs::default()
    };
    // Content lines with their 1-based numbers; comments and blank lines dropped.
    let mut lines = text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.split('#').next().unwrap_or("").trim();
        (!l.is_empty()).then_some((i + 1, l))
    });

    let (first_no, first) = lines.next().ok_or("empty file: no OFF header")?;
    let rest = first
        .strip_prefix("OFF")
        .ok_or_else(|| format!("line {first_no}: expected the OFF keyword, found {first:?}"))?;
    let counts_line = if rest.trim().is_empty() {
        lines.next().ok_or("header has no vertex/face counts")?
    } else {
        // `OFF3514 3546 0`, or `OFF 3514 3546 0` on one line.
        repairs.fused_header = !rest.starts_with(char::is_whitespace);
        (first_no, rest.trim())
    };
    let counts: Vec<&str> = counts_line.1.split_whitespace().collect();
    if counts.len() < 2 {
        return Err(format!(
            "line {}: expected vertex and face counts, found {:?}",
            counts_line.0, counts_line.1
        ));
    }
    let parse_count = |t: &str| {
        t.parse::<usize>().map_err(|_| {
            format!(
                "line {}: count {t:?} is not a non-negative integer",
                counts_line.0
            )
        })
    };
    let (nv, nf) = (parse_count(counts[0])?, parse_count(counts[1])?);

    // Never trust the header for allocation: every vertex or face needs at least one line,
    // and a line at least two bytes.
    let max_records = bytes.len() / 2 + 1;
    if nv.saturating_add(nf) > max_records {
        return Err(format!(
            "header announces {nv} vertices and {nf} faces, more than a {}-byte file can hold",
            bytes.len()
        ));
    }

    let mut vertices = Vec::with_capacity(nv);
    for k in 0..nv {
        let (no, line) = lines
            .next()
            .ok_or_else(|| format!("header announces {nv} vertices but the file ends after {k}"))?;
        let mut it = line.split_whitespace();
        let mut v = [0f64; 3];
        for (c, slot) in v.iter_mut().enumerate() {
            let tok = it
                .next()
                .ok_or_else(|| format!("line {no}: vertex {k} has {c} coordinates, expected 3"))?;
            *slot = tok
                .parse::<f64>()
                .map_err(|_| format!("line {no}: vertex coordinate {tok:?} is not a number"))?;
            if !slot.is_finite() {
                return Err(format!(
                    "line {no}: vertex {k} has a non-finite coordinate {tok:?}"
                ));
            }
        }
        vertices.push(v);
    }

    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(nf);
    let mut corners: Vec<u32> = Vec::new();
    for k in 0..nf {
        let (no, line) = lines
            .next()
            .ok_or_else(|| format!("header announces {nf} faces but the file ends after {k}"))?;
        let mut it = line.split_whitespace();
        let n_tok = it.next().unwrap_or("");
        let n: usize = n_tok
            .parse()
            .map_err(|_| format!("line {no}: face corner count {n_tok:?} is not an integer"))?;
        corners.clear();
        for _ in 0..n {
            let tok = it.next().ok_or_else(|| {
                format!("line {no}: face {k} announces {n} corners but has fewer")
            })?;
            let idx: usize = tok
                .parse()
                .map_err(|_| format!("line {no}: face index {tok:?} is not an integer"))?;
            if idx >= nv {
                return Err(format!(
                    "line {no}: face {k} refers to vertex {idx}, but there are only {nv}"
                ));
            }
            corners.push(idx as u32);
        }
        // Anything after the corners (per-face colour) is ignored, as the OFF format allows.
        if n < 3 {
            repairs.degenerate_faces_dropped += 1;
            continue;
        }
        if n > 3 {
            repairs.polygons_triangulated += 1;
        }
        for j in 1..n - 1 {
            triangles.push([corners[0], corners[j], corners[j + 1]]);
        }
    }
    finish(vertices, triangles, nv, nf, repairs)
}

/// Drop degenerate triangles and unreferenced vertices; reject a mesh with no faces left.
fn finish(
    vertices: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    file_vertices: usize,
    file_faces: usize,
    mut repairs: Repairs,
) -> std::result::Result<LoadedMesh, String> {
    let mut used = vec![false; vertices.len()];
    for t in &triangles {
        for &i in t {
            used[i as usize] = true;
        }
    }
    repairs.unreferenced_vertices = used.iter().filter(|u| !**u).count();
    let mut kept = Vec::with_capacity(triangles.len());
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || triangle_area(a, b, c) <= 0.0 {
            repairs.degenerate_faces_dropped += 1;
        } else {
            kept.push(t);
        }
    }
    if kept.is_empty() {
        return Err("no non-degenerate faces left".into());
    }
    let mut remap = vec![u32::MAX; vertices.len()];
    let mut compact = Vec::with_capacity(vertices.len());
    for t in kept.iter_mut() {
        for i in t.iter_mut() {
            let r = &mut remap[*i as usize];
            if *r == u32::MAX {
                *r = compact.len() as u32;
                compact.push(vertices[*i as usize]);
            }
            *i = *r;
        }
    }
    repairs.unreferenced_vertices_removed = vertices.len() - compact.len();
    Ok(LoadedMesh {
        mesh: Mesh {
            vertices: compact,
            triangles: kept,
        },
        file_vertices,
        file_faces,
        repairs,
    })
}

fn load_obj(path: &Path) -> Result<LoadedMesh> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) =
        tobj::load_obj(path, &opts).map_err(|e| Error::invalid(path, e.to_string()))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for m in &models {
        let base = vertices.len() as u32;
        let pos = &m.mesh.positions;
        for p in pos.chunks_exact(3) {
            let v = [p[0] as f64, p[1] as f64, p[2] as f64];
            if !v.iter().all(|c| c.is_finite()) {
                return Err(Error::invalid(path, format!("non-finite vertex {v:?}")));
            }
            vertices.push(v);
        }
        let n = (pos.len() / 3) as u32;
        for t in m.mesh.indices.chunks_exact(3) {
            if t.iter().any(|&i| i >= n) {
                return Err(Error::invalid(
                    path,
                    format!("face index out of range in {t:?}"),
                ));
            }
            triangles.push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    let (nv, nf) = (vertices.len(), triangles.len());
    finish(vertices, triangles, nv, nf, Repairs::default()).map_err(|m| Error::invalid(path, m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fused_header_crlf_comments_quads() {
        let src = b"OFF5 2 0\r\n# a comment\r\n\r\n0 0 0 \r\n1 0 0\r\n1 1 0\r\n0 1 0\r\n9 9 9\r\n4 0 1 2 3\r\n3 0 0 1\r\n";
        let m = parse_off(src).unwrap();
        assert!(m.repairs.fused_header && m.repairs.crlf_line_endings);
        assert_eq!(m.repairs.polygons_triangulated, 1);
        assert_eq!(m.repairs.degenerate_faces_dropped, 1);
        assert_eq!(m.repairs.unreferenced_vertices, 1);
        assert_eq!(m.repairs.unreferenced_vertices_removed, 1);
        assert_eq!(m.mesh.triangles.len(), 2);
        assert_eq!(m.mesh.vertices.len(), 4);
        assert!((m.mesh.surface_area() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_untrusted_counts_without_allocating() {
        let e = parse_off(b"OFF\n4000000000 4000000000 0\n0 0 0\n").unwrap_err();
        assert!(e.contains("more than"), "{e}");
    }

    #[test]
    fn rejects_bad_index_and_nan() {
        let e = parse_off(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n").unwrap_err();
        assert!(e.contains("line 6") && e.contains("vertex 3"), "{e}");
        let e = parse_off(b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n").unwrap_err();
        assert!(e.contains("non-finite"), "{e}");
        let e = parse_off(b"OFF\n3 1 0\n0 0 0\nx 0 0\n0 1 0\n3 0 1 2\n").unwrap_err();
        assert!(e.contains("line 4") && e.contains("not a number"), "{e}");
        let e = parse_off(b"OFF\n3 1 0\n0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n").unwrap_err();
        assert!(e.contains("no non-degenerate faces"), "{e}");
    }
}
