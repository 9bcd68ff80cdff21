//! Summaries of scans, label files, meshes and dataset folders (`lidar-ood inspect`).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Error, Result};
use crate::intensity::IntensityGrid;
use crate::io::{read_labels, read_labels_for, read_nuscenes_sweep, read_scan, Label, Point};
use crate::layout;
use crate::manifest::LabelTable;
use crate::mesh::{load_mesh, Repairs};
use crate::rings::RingSource;

#[derive(Debug, Clone, Serialize)]
pub struct ClassCount {
    pub id: u16,
    pub name: Option<String>,
    pub count: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ScanSummary {
    pub path: PathBuf,
    pub points: usize,
    pub range_m: [f64; 2],
    pub z_m: [f64; 2],
    pub elevation_deg: [f64; 2],
    pub intensity: [f64; 2],
    /// The grid the scan writes intensities on, as `generate` writes an object's at
    /// (`1/100 of 1/256`: hundredths rounding 8-bit codes; `1`; `1/255`; `continuous`).
    pub intensity_resolution: String,
    /// Azimuth jumps above 180° in file order: about the ring count for raw Velodyne order.
    pub azimuth_wraps: usize,
    /// Distinct ring ids (nuScenes sweeps only).
    pub rings: Option<usize>,
    /// The sensor as the `raycast` mode estimates it from the points, or why it cannot.
    pub sensor: Option<SensorSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_error: Option<String>,
    pub labels: Option<LabelSummary>,
}

/// `rings::estimate` of a scan, in brief.
#[derive(Debug, Clone, Serialize)]
pub struct SensorSummary {
    pub rings: usize,
    pub source: RingSource,
    /// Top and bottom ring's θ.
    pub elevation_deg: [f64; 2],
    pub vertical_offset_m: [f64; 2],
    /// Median over rings.
    pub azimuth_step_deg: f64,
    pub median_residual_deg: f64,
    /// How the sensor moved over the sweep (`rings::sweep_motion`), when it can be fitted.
    pub motion: Option<Box<crate::rings::SweepMotion>>,
}

impl SensorSummary {
    /// The estimate of `points`, with its SemanticPOSS tag grid (`tag/<id>.tag` beside
    /// `velodyne/`, of the built-in POSS manifest's rows) when it has one.
    fn of(scan: &Path, points: &[Point]) -> std::result::Result<Self, String> {
        let tag = sibling_tag(scan).filter(|p| p.exists());
        let rows = crate::manifest::Manifest::load("semanticposs-ood")
            .map_err(|e| e.to_string())?
            .file
            .sensor
            .beams;
        // Without a tag grid the sensor is unknown here, so clustered rings are not held to a
        // beam count (generate holds them to its manifest's).
        let est = match tag {
            Some(tag) => crate::rings::estimate_scan(points, Some(&tag), rows),
            None => crate::rings::estimate(points),
        }
        .map_err(|e| e.to_string())?;
        let median = |mut v: Vec<f64>| crate::rings::median(&mut v).unwrap_or(f64::NAN);
        let rings = &est.rings;
        let h: Vec<f64> = rings.iter().map(|r| r.vertical_offset_m).collect();
        Ok(SensorSummary {
            rings: rings.len(),
            source: est.source,
            elevation_deg: [rings[0].elevation_deg, rings[rings.len() - 1].elevation_deg],
            vertical_offset_m: [
                h.iter().copied().fold(f64::INFINITY, f64::min),
                h.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ],
            azimuth_step_deg: median(rings.iter().map(|r| r.azimuth_step_deg).collect()),
            median_residual_deg: median(rings.iter().map(|r| r.median_residual_deg).collect()),
            motion: crate::rings::sweep_motion(points, &est).map(Box::new),
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct LabelSummary {
    pub path: PathBuf,
    pub count: usize,
    pub histogram: Vec<ClassCount>,
    pub distinct_instances: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct MeshSummary {
    pub path: PathBuf,
    pub file_vertices: usize,
    pub file_faces: usize,
    pub vertices: usize,
    pub triangles: usize,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    pub repairs: Repairs,
}

#[derive(Debug, Clone, Serialize)]
pub struct SequenceSummary {
    pub sequence: String,
    pub scans: usize,
    pub missing_labels: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    pub path: PathBuf,
    pub layout: crate::manifest::BaseLayout,
    pub sequences: Vec<SequenceSummary>,
}

#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Summary {
    Scan(ScanSummary),
    Labels(LabelSummary),
    Mesh(MeshSummary),
    Dataset(DatasetSummary),
}

/// Summarise whatever `path` is.
pub fn inspect(path: &Path, table: &LabelTable) -> Result<Summary> {
    if path.is_dir() {
        return inspect_dataset(path).map(Summary::Dataset);
    }
    if !path.exists() {
        return Err(Error::invalid(path, "no such file or folder"));
    }
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    if name.ends_with(".pcd.bin") {
        let sweep = read_nuscenes_sweep(path)?;
        let pts: Vec<Point> = sweep.iter().map(|p| [p[0], p[1], p[2], p[3]]).collect();
        let mut s = summarize_points(path, &pts);
        (s.sensor, s.sensor_error) = split(SensorSummary::of(path, &pts));
        let mut rings: Vec<i64> = sweep.iter().map(|p| p[4] as i64).collect();
        rings.sort_unstable();
        rings.dedup();
        s.rings = Some(rings.len());
        return Ok(Summary::Scan(s));
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("bin") => {
            let pts = read_scan(path)?;
            let mut s = summarize_points(path, &pts);
            (s.sensor, s.sensor_error) = split(SensorSummary::of(path, &pts));
            let label_path = sibling_labels(path);
            if let Some(lp) = label_path.filter(|p| p.exists()) {
                let labels = read_labels_for(&lp, "labels", path, pts.len())?;
                s.labels = Some(summarize_labels(&lp, &labels, table));
            }
            Ok(Summary::Scan(s))
        }
        Some("label") => {
            let labels = read_labels(path)?;
            Ok(Summary::Labels(summarize_labels(path, &labels, table)))
        }
        Some("off") | Some("obj") => {
            let m = load_mesh(path)?;
            let (lo, hi) = m.mesh.bounds();
            Ok(Summary::Mesh(MeshSummary {
                path: path.to_path_buf(),
                file_vertices: m.file_vertices,
                file_faces: m.file_faces,
                vertices: m.mesh.vertices.len(),
                triangles: m.mesh.triangles.len(),
                bbox_min: lo,
                bbox_max: hi,
                repairs: m.repairs,
            }))
        }
        _ => Err(Error::invalid(
            path,
            "unknown file type (expected .bin, .pcd.bin, .label, .off, .obj or a folder)",
        )),
    }
}

fn split<T>(r: std::result::Result<T, String>) -> (Option<T>, Option<String>) {
    match r {
        Ok(v) => (Some(v), None),
        Err(e) => (None, Some(e)),
    }
}

/// `seq/velodyne/x.bin` -> `seq/tag/x.tag` (SemanticPOSS).
fn sibling_tag(scan: &Path) -> Option<PathBuf> {
    let dir = scan.parent()?;
    let stem = scan.file_stem()?.to_str()?;
    Some(dir.parent()?.join("tag").join(format!("{stem}.tag")))
}

/// `seq/velodyne/x.bin` -> `seq/labels/x.label`.
pub fn sibling_labels(scan: &Path) -> Option<PathBuf> {
    let dir = scan.parent()?;
    let stem = scan.file_stem()?.to_str()?;
    Some(dir.parent()?.join("labels").join(format!("{stem}.label")))
}

fn summarize_points(path: &Path, pts: &[Point]) -> ScanSummary {
    let mut range = [f64::INFINITY, f64::NEG_INFINITY];
    let mut z = range;
    let mut elev = range;
    let mut inten = range;
    let mut wraps = 0;
    let mut prev_az: Option<f64> = None;
    let ext = |r: &mut [f64; 2], v: f64| {
        r[0] = r[0].min(v);
        r[1] = r[1].max(v);
    };
    for p in pts {
        let (x, y, zz) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let r = (x * x + y * y + zz * zz).sqrt();
        ext(&mut range, r);
        ext(&mut z, zz);
        ext(&mut inten, p[3] as f64);
        if r > 3.0 {
            ext(&mut elev, zz.atan2(x.hypot(y)).to_degrees());
        }
        let az = y.atan2(x).to_degrees();
        if let Some(pa) = prev_az {
            if (az - pa).abs() > 180.0 {
                wraps += 1;
            }
        }
        prev_az = Some(az);
    }
    ScanSummary {
        path: path.to_path_buf(),
        points: pts.len(),
        range_m: range,
        z_m: z,
        elevation_deg: elev,
        intensity: inten,
        intensity_resolution: IntensityGrid::resolution_of(
            IntensityGrid::detect(pts.iter().map(|p| p[3])).as_ref(),
        ),
        azimuth_wraps: wraps,
        rings: None,
        sensor: None,
        sensor_error: None,
        labels: None,
    }
}

pub fn histogram(labels: &[Label]) -> BTreeMap<u16, u64> {
    let mut h = BTreeMap::new();
    for l in labels {
        *h.entry(l.semantic()).or_insert(0u64) += 1;
    }
    h
}

fn summarize_labels(path: &Path, labels: &[Label], table: &LabelTable) -> LabelSummary {
    let mut inst: Vec<u16> = labels
        .iter()
        .map(|l| l.instance())
        .filter(|&i| i != 0)
        .collect();
    inst.sort_unstable();
    inst.dedup();
    LabelSummary {
        path: path.to_path_buf(),
        count: labels.len(),
        histogram: histogram(labels)
            .into_iter()
            .map(|(id, count)| ClassCount {
                id,
                name: table.name(id).map(str::to_string),
                count,
            })
            .collect(),
        distinct_instances: inst.len(),
    }
}

fn inspect_dataset(path: &Path) -> Result<DatasetSummary> {
    let layout = layout::detect_layout(path);
    let mut sequences = Vec::new();
    for seq in layout::sequences_present(path, layout)? {
        let scans = layout::scans_of_sequence(path, layout, &seq)?;
        sequences.push(SequenceSummary {
            missing_labels: scans.iter().filter(|s| !s.labels.exists()).count(),
            scans: scans.len(),
            sequence: seq,
        });
    }
    Ok(DatasetSummary {
        path: path.to_path_buf(),
        layout,
        sequences,
    })
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Summary::Scan(s) => {
                writeln!(f, "scan        {}", s.path.display())?;
                writeln!(f, "points      {}", s.points)?;
                writeln!(
                    f,
                    "range       {:.3} .. {:.3} m",
                    s.range_m[0], s.range_m[1]
                )?;
                writeln!(f, "z           {:.3} .. {:.3} m", s.z_m[0], s.z_m[1])?;
                writeln!(
                    f,
                    "elevation   {:.2} .. {:.2} deg (points beyond 3 m)",
                    s.elevation_deg[0], s.elevation_deg[1]
                )?;
                writeln!(
                    f,
                    "intensity   {:.3} .. {:.3}, on {} (objects are written so)",
                    s.intensity[0], s.intensity[1], s.intensity_resolution
                )?;
                writeln!(f, "az. wraps   {}", s.azimuth_wraps)?;
                if let Some(r) = s.rings {
                    writeln!(f, "rings       {r}")?;
                }
                match (&s.sensor, &s.sensor_error) {
                    (Some(e), _) => writeln!(
                        f,
                        "sensor      {} rings ({}), θ {:.2} .. {:.2} deg, laser offsets {:.3} .. {:.3} m, azimuth step {:.4} deg, ring residual {:.4} deg (median)",
                        e.rings,
                        serde_json::to_value(e.source).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default(),
                        e.elevation_deg[0],
                        e.elevation_deg[1],
                        e.vertical_offset_m[0],
                        e.vertical_offset_m[1],
                        e.azimuth_step_deg,
                        e.median_residual_deg
                    )?,
                    (None, Some(why)) => writeln!(f, "sensor      not recovered: {why}")?,
                    (None, None) => {}
                }
                if let Some(m) = s.sensor.as_ref().and_then(|e| e.motion.as_ref()) {
                    writeln!(
                        f,
                        "motion      {:.3} m over the sweep (from {:.0} deg), ring residual {:.4} deg with it, {:.4} deg without (median)",
                        m.distance_m(),
                        m.cut_deg,
                        m.residual_deg,
                        m.static_residual_deg
                    )?;
                }
                if let Some(l) = &s.labels {
                    write!(f, "{}", LabelsDisplay(l))?;
                }
                Ok(())
            }
            Summary::Labels(l) => write!(f, "{}", LabelsDisplay(l)),
            Summary::Mesh(m) => {
                writeln!(f, "mesh        {}", m.path.display())?;
                writeln!(
                    f,
                    "file        {} vertices, {} faces",
                    m.file_vertices, m.file_faces
                )?;
                writeln!(
                    f,
                    "clean       {} vertices, {} triangles",
                    m.vertices, m.triangles
                )?;
                writeln!(f, "bbox        {:?} .. {:?}", m.bbox_min, m.bbox_max)?;
                let r = &m.repairs;
                writeln!(
                    f,
                    "repaired    fused header: {}, CRLF: {}, polygons split: {}, degenerate faces dropped: {}, unreferenced vertices: {} ({} removed with the dropped faces' corners)",
                    r.fused_header, r.crlf_line_endings, r.polygons_triangulated, r.degenerate_faces_dropped, r.unreferenced_vertices, r.unreferenced_vertices_removed
                )
            }
            Summary::Dataset(d) => {
                writeln!(
                    f,
                    "dataset     {} ({:?} layout)",
                    d.path.display(),
                    d.layout
                )?;
                for s in &d.sequences {
                    writeln!(
                        f,
                        "  {:<14} {:>6} scans, {} without labels",
                        s.sequence, s.scans, s.missing_labels
                    )?;
                }
                Ok(())
            }
        }
    }
}

struct LabelsDisplay<'a>(&'a LabelSummary);

impl fmt::Display for LabelsDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let l = self.0;
        writeln!(
            f,
            "labels      {} ({} labels, {} instances)",
            l.path.display(),
            l.count,
            l.distinct_instances
        )?;
        for c in &l.histogram {
            writeln!(
                f,
                "  {:>5} {:<22} {:>8}",
                c.id,
                c.name.as_deref().unwrap_or("?"),
                c.count
            )?;
        }
        Ok(())
    }
}
