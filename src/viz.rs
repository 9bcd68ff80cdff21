//! Rerun recordings of scans, inserted objects and predictions (`lidar-ood visualize`,
//! `generate --rrd`).
//!
//! Recordings are built in memory and written atomically, so a failed run never leaves a
//! truncated `.rrd`. Log time is disabled: two recordings of the same input hold the same data.

use std::path::{Path, PathBuf};

use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::error::{Error, Result};
use crate::generate::models::{prepare, PreparedMesh};
use crate::generate::place::Pose;
use crate::generate::project::Projection;
use crate::io::{write_atomic_bytes, Label, Point};
use crate::manifest::LabelTable;

/// An inserted object as `insertions.jsonl` describes it.
#[derive(Debug, Clone)]
pub struct ObjectView {
    pub class: String,
    pub model: String,
    pub points: usize,
    pub pose: Pose,
    pub half_extent: [f64; 2],
    pub height: f64,
}

impl ObjectView {
    /// The objects of one `insertions.jsonl` line.
    pub fn from_insertion(line: &crate::dataset::InsertionLine) -> Vec<ObjectView> {
        line.objects
            .iter()
            .map(|o| ObjectView {
                class: o.class.clone(),
                model: o.model.clone(),
                points: o.points,
                pose: Pose {
                    x: o.pose.x,
                    y: o.pose.y,
                    z: o.pose.z,
                    yaw: o.pose.yaw,
                    scale: o.scale,
                },
                half_extent: o.half_extent_m,
                height: o.height_m,
            })
            .collect()
    }
}

/// What is known about one scan for the recording.
pub struct ScanView<'a> {
    pub key: &'a str,
    pub points: &'a [Point],
    pub labels: &'a [Label],
    pub objects: &'a [ObjectView],
    pub scores: Option<&'a [f32]>,
    pub semantic: Option<&'a [Label]>,
}

enum Sink {
    Memory(rerun::sink::MemorySinkStorage, PathBuf),
    Viewer,
}

pub struct Recorder {
    rec: RecordingStream,
    sink: Sink,
    projection: Projection,
    modelnet: Option<PathBuf>,
    /// Each model is parsed once per recording, however many scans show it.
    meshes: std::cell::RefCell<std::collections::HashMap<String, std::rc::Rc<PreparedMesh>>>,
}

fn rerun_err(e: impl std::fmt::Display) -> Error {
    Error::usage(format!("rerun: {e}"))
}

impl Recorder {
    /// A recording written to `rrd` by [`Recorder::finish`], or streamed to a spawned viewer.
    pub fn new(
        rrd: Option<&Path>,
        labels: &LabelTable,
        projection: Projection,
        modelnet: Option<PathBuf>,
        recording_id: &str,
    ) -> Result<Self> {
        let builder = RecordingStreamBuilder::new("lidar-ood")
            .recording_id(recording_id.to_string())
            .send_properties(false);
        let (rec, sink) = match rrd {
            Some(p) => {
                let (rec, storage) = builder.memory().map_err(rerun_err)?;
                (rec, Sink::Memory(storage, p.to_path_buf()))
            }
            None => (builder.spawn().map_err(rerun_err)?, Sink::Viewer),
        };
        rec.set_log_time_enabled(false);
        // Class names and colours for points, segmentation images and the legend.
        let infos: Vec<rerun::AnnotationInfo> = labels
            .labels
            .iter()
            .map(|l| {
                (
                    l.id,
                    l.name.as_str(),
                    rerun::Rgba32::from_rgb(l.color[0], l.color[1], l.color[2]),
                )
                    .into()
            })
            .collect();
        rec.log_static("/", &rerun::AnnotationContext::new(infos))
            .map_err(rerun_err)?;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(rerun_err)?;
        Ok(Recorder {
            rec,
            sink,
            projection,
            modelnet,
            meshes: Default::default(),
        })
    }

    /// One timeline step of the `scan` sequence.
    pub fn log_scan(&self, step: i64, scan: &ScanView) -> Result<()> {
        let rec = &self.rec;
        let e = rerun_err;
        rec.set_time_sequence("scan", step);
        rec.log("scan_id", &rerun::TextDocument::new(scan.key))
            .map_err(e)?;
        let xyz: Vec<[f32; 3]> = scan.points.iter().map(|p| [p[0], p[1], p[2]]).collect();
        let class_ids: Vec<u16> = scan.labels.iter().map(|l| l.semantic()).collect();
        rec.log(
            "world/scan",
            &rerun::Points3D::new(xyz.iter().copied())
                .with_class_ids(class_ids.iter().copied())
                .with_radii([0.03f32]),
        )
        .map_err(e)?;
        if let Some(scores) = scan.scores {
            let (lo, hi) = scores
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &s| {
                    (a.min(s), b.max(s))
                });
            let span = if hi > lo { hi - lo } else { 1.0 };
            let colors = scores.iter().map(|&s| {
                let [r, g, b] = crate::math::plasma(((s - lo) / span) as f64);
                rerun::Color::from_rgb(r, g, b)
            });
            rec.log(
                "world/scores",
                &rerun::Points3D::new(xyz.iter().copied())
                    .with_colors(colors)
                    .with_radii([0.03f32]),
            )
            .map_err(e)?;
        }
        if let Some(sem) = scan.semantic {
            rec.log(
                "world/semantic_prediction",
                &rerun::Points3D::new(xyz.iter().copied())
                    .with_class_ids(sem.iter().map(|l| l.semantic()))
                    .with_radii([0.03f32]),
            )
            .map_err(e)?;
        }
        // Inserted objects: oriented boxes with a label, and the placed CAD mesh.
        let centers = scan.objects.iter().map(|o| {
            [
                o.pose.x as f32,
                o.pose.y as f32,
                (o.pose.z + o.height / 2.0) as f32,
            ]
        });
        let halves = scan.objects.iter().map(|o| {
            [
                o.half_extent[0] as f32,
                o.half_extent[1] as f32,
                (o.height / 2.0) as f32,
            ]
        });
        let rotations = scan.objects.iter().map(|o| {
            rerun::RotationAxisAngle::new(
                [0.0f32, 0.0, 1.0],
                rerun::Angle::from_radians(o.pose.yaw as f32),
            )
        });
        let names: Vec<String> = scan
            .objects
            .iter()
            .map(|o| format!("{} {} ({} points)", o.class, o.model, o.points))
            .collect();
        rec.log(
            "world/objects",
            &rerun::Boxes3D::from_centers_and_half_sizes(centers, halves)
                .with_rotation_axis_angles(rotations)
                .with_labels(names.iter().map(String::as_str)),
        )
        .map_err(e)?;
        if let Some(root) = &self.modelnet {
            let mut placed = Vec::new();
            for (k, o) in scan.objects.iter().enumerate() {
                let mesh = self.mesh(root, &o.model)?;
                o.pose.apply(&mesh.mesh.vertices, &mut placed);
                let v = placed
                    .iter()
                    .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]);
                rec.log(
                    format!("world/objects/mesh_{k}"),
                    &rerun::Mesh3D::new(v)
                        .with_triangle_indices(mesh.mesh.triangles.iter().copied()),
                )
                .map_err(e)?;
            }
        }
        // The range image, like the paper's intensity figure.
        let (h, w) = (self.projection.h, self.projection.w);
        let mut range = vec![0f32; h * w];
        let mut intensity = vec![0f32; h * w];
        let mut seg = vec![0u16; h * w];
        for (p, l) in scan.points.iter().zip(scan.labels) {
            let (c, r) = self.projection.cell_of_point(p);
            if range[c] == 0.0 || (r as f32) < range[c] {
                range[c] = r as f32;
                intensity[c] = p[3];
                seg[c] = l.semantic();
            }
        }
        let res = [w as u32, h as u32];
        rec.log(
            "range_image/range",
            &rerun::DepthImage::from_data_type_and_bytes(
                bytemuck::cast_slice::<f32, u8>(&range).to_vec(),
                res,
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        )
        .map_err(e)?;
        rec.log(
            "range_image/intensity",
            &rerun::Image::from_elements(&intensity, res, rerun::ColorModel::L),
        )
        .map_err(e)?;
        rec.log(
            "range_image/labels",
            &rerun::SegmentationImage::new(
                bytemuck::cast_slice::<u16, u8>(&seg).to_vec(),
                rerun::components::ImageFormat::segmentation(res, rerun::ChannelDatatype::U16),
            ),
        )
        .map_err(e)?;
        Ok(())
    }

    fn mesh(&self, root: &Path, model: &str) -> Result<std::rc::Rc<PreparedMesh>> {
        if let Some(m) = self.meshes.borrow().get(model) {
            return Ok(m.clone());
        }
        let m = std::rc::Rc::new(prepare(&root.join(model), root)?);
        self.meshes
            .borrow_mut()
            .insert(model.to_string(), m.clone());
        Ok(m)
    }

    /// Flush; a file recording is written atomically now.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking().map_err(rerun_err)?;
        match self.sink {
            Sink::Memory(storage, path) => {
                let bytes = storage.drain_as_bytes().map_err(rerun_err)?;
                write_atomic_bytes(&path, &bytes)
            }
            Sink::Viewer => Ok(()),
        }
    }
}

/// What to record from a dataset folder.
pub struct RecordOptions<'a> {
    pub dataset: &'a Path,
    /// Inclusive range of scan keys (`08/000100`, `08/000140`), or all scans.
    pub range: Option<(String, String)>,
    /// Record every n-th scan of the range (1 = all).
    pub every: usize,
    pub predictions: Option<&'a Path>,
    /// ModelNet root, to show the placed meshes.
    pub modelnet: Option<&'a Path>,
    /// `.rrd` file, or None to spawn a viewer.
    pub rrd: Option<&'a Path>,
    /// Manifest for datasets without a dataset.json.
    pub manifest: Option<&'a crate::manifest::Manifest>,
}

/// Record scans of a dataset (with their insertions and, optionally, predictions).
/// Returns how many scans were recorded.
pub fn record(o: &RecordOptions) -> Result<usize> {
    use crate::layout::list_scans;
    use crate::manifest::BaseLayout;
    let (labels, sensor) = match crate::dataset::DatasetJson::read_if_present(o.dataset)? {
        Some(ds) => (ds.labels(o.dataset)?, ds.manifest_file(o.dataset)?.sensor),
        None => {
            let m = o.manifest.ok_or_else(|| {
                Error::invalid(o.dataset, "no dataset.json here: pass --manifest")
            })?;
            (m.labels.clone(), m.file.sensor)
        }
    };
    let mut insertions = std::collections::BTreeMap::new();
    if o.dataset.join(crate::dataset::INSERTIONS).exists() {
        for line in crate::dataset::read_insertions(o.dataset)? {
            let objects = ObjectView::from_insertion(&line);
            insertions.insert(line.scan, objects);
        }
    }
    let mut scans = list_scans(o.dataset, BaseLayout::Semantickitti, None)?;
    if let Some((a, b)) = &o.range {
        scans.retain(|s| s.key() >= *a && s.key() <= *b);
        if scans.is_empty() {
            return Err(Error::invalid(o.dataset, format!("no scan in {a}..{b}")));
        }
    }
    let scans: Vec<_> = scans.into_iter().step_by(o.every.max(1)).collect();
    let methods = match o.predictions {
        Some(p) => Some(crate::score::predictions::Method::new(p, None)?),
        None => None,
    };
    let id = format!(
        "lidar-ood:{}",
        o.dataset
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default()
    );
    let recorder = Recorder::new(
        o.rrd,
        &labels,
        Projection::new(&sensor),
        o.modelnet.map(Path::to_path_buf),
        &id,
    )?;
    for (step, s) in scans.iter().enumerate() {
        let (points, lab) = crate::io::read_labeled_scan(&s.scan, &s.labels)?;
        let (scores, semantic) = match &methods {
            Some(m) => {
                let scores =
                    crate::score::predictions::read_scores(&m.score_path(s)?, points.len())?;
                let sem = if m.has_semantics {
                    let p = m.semantic_path(s);
                    let sem = crate::io::read_labels_for(
                        &p,
                        "semantic predictions",
                        &s.scan,
                        points.len(),
                    )?;
                    Some(sem)
                } else {
                    None
                };
                (Some(scores), sem)
            }
            None => (None, None),
        };
        let key = s.key();
        let objects = insertions.get(&key).cloned().unwrap_or_default();
        recorder.log_scan(
            step as i64,
            &ScanView {
                key: &key,
                points: &points,
                labels: &lab,
                objects: &objects,
                scores: scores.as_deref(),
                semantic: semantic.as_deref(),
            },
        )?;
    }
    recorder.finish()?;
    Ok(scans.len())
}
