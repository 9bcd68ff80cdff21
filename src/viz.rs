//! Rerun recordings of scans, inserted objects and predictions (`lidar-ood visualize`,
//! `generate --rrd`).
//!
//! Every recording carries its own blueprint, so the viewer opens on a layout made for LiDAR
//! anomalies rather than its own guess: the 3D scene over most of the window (ground truth and
//! scores side by side when there are predictions), the range images stacked full width below,
//! the time panel collapsed to its bar. The recording is named after its dataset, split and
//! seed. Recordings are built in memory and written atomically, so a failed run never leaves
//! a truncated `.rrd`; log time is disabled, so two recordings of the same input hold the same
//! data.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rerun::blueprint::{
    Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, Horizontal, Spatial2DView,
    Spatial3DView, Tabs, TimePanel, Vertical,
};
use rerun::external::arrow::array::{ArrayRef, Float64Array, StringArray, UInt64Array};
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::dataset::ObjectRecord;
use crate::error::{Error, Result};
use crate::generate::models::{prepare, PreparedMesh};
use crate::generate::place::Pose;
use crate::generate::project::Projection;
use crate::io::{write_atomic_bytes, Label, Point};
use crate::manifest::LabelTable;

/// Entity paths, shared by the logging code and the blueprint.
pub mod entity {
    pub const WORLD: &str = "world";
    /// The scan's points that are not anomalies, muted by class colour.
    pub const SCAN: &str = "world/scan";
    /// The anomaly points, larger and bright.
    pub const ANOMALY: &str = "world/anomaly";
    pub const SCORES: &str = "world/scores";
    pub const SEMANTIC_PREDICTION: &str = "world/semantic_prediction";
    /// One child per inserted object: its box, its insertion record, its mesh.
    pub const OBJECTS: &str = "world/objects";
    pub const SENSOR: &str = "world/sensor";
    /// The placement (and evaluation) radius around the sensor, on the ground.
    pub const RADIUS: &str = "world/radius";
    pub const RANGE: &str = "range_image/range";
    pub const INTENSITY: &str = "range_image/intensity";
    pub const LABELS: &str = "range_image/labels";
    pub const SCORES_IMAGE: &str = "range_image/scores";
}

/// Point sizes in UI points, so a scan reads the same at any zoom.
const SCAN_POINT_RADIUS: f32 = 1.0;
const ANOMALY_POINT_RADIUS: f32 = 3.0;

/// An inserted object as `insertions.jsonl` describes it.
#[derive(Debug, Clone)]
pub struct ObjectView {
    pub record: ObjectRecord,
    pub pose: Pose,
}

impl ObjectView {
    /// The objects of one `insertions.jsonl` line.
    pub fn from_insertion(line: &crate::dataset::InsertionLine) -> Vec<ObjectView> {
        line.objects
            .iter()
            .map(|o| ObjectView {
                record: o.clone(),
                pose: Pose {
                    x: o.pose.x,
                    y: o.pose.y,
                    z: o.pose.z,
                    yaw: o.pose.yaw,
                    scale: o.scale,
                },
            })
            .collect()
    }
}

/// What is known about one scan for the recording.
pub struct ScanView<'a> {
    pub points: &'a [Point],
    pub labels: &'a [Label],
    pub objects: &'a [ObjectView],
    pub scores: Option<&'a [f32]>,
    pub semantic: Option<&'a [Label]>,
}

/// What a recording shows, fixed before the first scan: it decides the blueprint.
pub struct RecordingSetup<'a> {
    /// `.rrd` file, or None to spawn a viewer.
    pub rrd: Option<&'a Path>,
    pub labels: &'a LabelTable,
    pub projection: Projection,
    pub modelnet: Option<PathBuf>,
    pub recording_id: &'a str,
    /// The name the viewer lists the recording by: dataset, split and seed.
    pub name: &'a str,
    /// The scans covered ("08/000000" or "08/000000 to 08/000049"), for the view titles.
    pub scans: &'a str,
    pub anomaly_label: u16,
    pub radius_m: f64,
    pub scores: bool,
    pub semantics: bool,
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
    anomaly_label: u16,
    radius_m: f64,
    /// Class colours: muted for the scan, bright for the anomaly.
    muted: std::collections::HashMap<u16, [u8; 3]>,
    anomaly_colour: [u8; 3],
    /// Each model is parsed once per recording, however many scans show it.
    meshes: std::cell::RefCell<std::collections::HashMap<String, std::rc::Rc<PreparedMesh>>>,
}

fn rerun_err(e: impl std::fmt::Display) -> Error {
    Error::usage(format!("rerun: {e}"))
}

/// Halfway to a dark grey: the class still shows, the anomaly stands out.
fn muted([r, g, b]: [u8; 3]) -> [u8; 3] {
    let m = |c: u8| ((c as u16 * 45 + 90 * 55) / 100) as u8;
    [m(r), m(g), m(b)]
}

/// The viewer layout of a recording (see the module documentation).
pub fn blueprint(s: &RecordingSetup) -> Blueprint {
    use entity::*;
    let scene = |title: String, points: &[&str]| {
        let mut contents: Vec<String> = points.iter().map(|p| format!("/{p}")).collect();
        contents.extend([
            format!("/{OBJECTS}/**"),
            format!("/{SENSOR}"),
            format!("/{RADIUS}"),
        ]);
        Spatial3DView::new(title)
            .with_origin(WORLD)
            .with_contents(contents)
    };
    let truth = scene(format!("Ground truth: {}", s.scans), &[SCAN, ANOMALY]);
    let top: ContainerLike = if s.scores {
        let scores: ContainerLike = scene(format!("Scores: {}", s.scans), &[SCORES]).into();
        let right = if s.semantics {
            Tabs::new([
                scores,
                scene(
                    format!("Semantic prediction: {}", s.scans),
                    &[SEMANTIC_PREDICTION],
                )
                .into(),
            ])
            .into()
        } else {
            scores
        };
        Horizontal::new([truth.into(), right]).into()
    } else {
        truth.into()
    };
    let mut images = vec![
        ("Range (m)", RANGE),
        ("Intensity", INTENSITY),
        ("Labels", LABELS),
    ];
    if s.scores {
        images.push(("Scores", SCORES_IMAGE));
    }
    let n = images.len() as f32;
    let strips: Vec<ContainerLike> = images
        .into_iter()
        .map(|(title, origin)| {
            Spatial2DView::new(format!("{title}: {}", s.scans))
                .with_origin(origin)
                .into()
        })
        .collect();
    // An H x W strip is W/H (32 for KITTI) times wider than tall: at full width it needs
    // little height, so each gets 5 % and the 3D scene keeps at least 80 %, which
    // is over 60 % of a 16:9 window beside the selection panel.
    let image_share = 0.05 * n;
    let root = Vertical::new([top, Vertical::new(strips).with_name("Range image").into()])
        .with_name(s.name)
        .with_row_shares([1.0 - image_share, image_share]);
    use rerun::blueprint::components::PanelState;
    Blueprint::new(root)
        .with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline("scan"),
        )
}

/// The `scan` timeline value of a scan: sequence and id as one number (`08/000040` is
/// 8000040), so the timeline shows which scan it is; the position in the recording for ids
/// that are not numbers.
pub fn scan_step(key: &str, position: usize) -> i64 {
    let (seq, id) = key.split_once('/').unwrap_or(("", key));
    match (seq.parse::<i64>(), id.parse::<i64>()) {
        (Ok(s), Ok(i)) if id.len() <= 9 => s
            .checked_mul(10i64.pow(id.len() as u32))
            .and_then(|v| v.checked_add(i))
            .unwrap_or(position as i64),
        _ => position as i64,
    }
}

impl Recorder {
    /// A recording written to `rrd` by [`Recorder::finish`], or streamed to a spawned viewer.
    pub fn new(s: &RecordingSetup) -> Result<Self> {
        let builder = RecordingStreamBuilder::new("lidar-ood")
            .recording_id(s.recording_id.to_string())
            .send_properties(false);
        let (rec, sink) = match s.rrd {
            Some(p) => {
                let (rec, storage) = builder.memory().map_err(rerun_err)?;
                (rec, Sink::Memory(storage, p.to_path_buf()))
            }
            None => (builder.spawn().map_err(rerun_err)?, Sink::Viewer),
        };
        rec.set_log_time_enabled(false);
        // Only the name: the default properties carry the wall-clock start time.
        rec.send_recording_name(s.name).map_err(rerun_err)?;
        blueprint(s)
            .send(
                &rec,
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .map_err(rerun_err)?;
        // Class names and colours for points, segmentation images and the legend.
        let infos: Vec<rerun::AnnotationInfo> = s
            .labels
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
        rec.log_static(entity::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(rerun_err)?;
        // The sensor: a point and an arrow pointing forward (+x).
        rec.log_static(
            entity::SENSOR,
            &rerun::Arrows3D::from_vectors([[2.0f32, 0.0, 0.0]])
                .with_origins([[0.0f32, 0.0, 0.0]])
                .with_colors([rerun::Color::from_rgb(255, 255, 255)])
                .with_radii([rerun::Radius::new_ui_points(2.0)])
                .with_labels(["sensor"]),
        )
        .map_err(rerun_err)?;
        let anomaly_colour = s
            .labels
            .labels
            .iter()
            .find(|l| l.id == s.anomaly_label)
            .map_or([255, 255, 0], |l| l.color);
        Ok(Recorder {
            rec,
            sink,
            projection: s.projection,
            modelnet: s.modelnet.clone(),
            anomaly_label: s.anomaly_label,
            radius_m: s.radius_m,
            muted: s
                .labels
                .labels
                .iter()
                .map(|l| (l.id, muted(l.color)))
                .collect(),
            anomaly_colour,
            meshes: Default::default(),
        })
    }

    /// One scan, at `step` of the `scan` timeline.
    pub fn log_scan(&self, step: i64, scan: &ScanView) -> Result<()> {
        let rec = &self.rec;
        let e = rerun_err;
        rec.set_time_sequence("scan", step);
        let xyz: Vec<[f32; 3]> = scan.points.iter().map(|p| [p[0], p[1], p[2]]).collect();
        let is_anomaly: Vec<bool> = scan
            .labels
            .iter()
            .map(|l| l.semantic() == self.anomaly_label)
            .collect();
        let select = |anomaly: bool| {
            let idx: Vec<usize> = (0..xyz.len())
                .filter(|&i| is_anomaly[i] == anomaly)
                .collect();
            let pts: Vec<[f32; 3]> = idx.iter().map(|&i| xyz[i]).collect();
            let ids: Vec<u16> = idx.iter().map(|&i| scan.labels[i].semantic()).collect();
            (pts, ids)
        };
        let (pts, ids) = select(false);
        let colours = ids.iter().map(|id| {
            let [r, g, b] = self.muted.get(id).copied().unwrap_or([90, 90, 90]);
            rerun::Color::from_rgb(r, g, b)
        });
        rec.log(
            entity::SCAN,
            &rerun::Points3D::new(pts)
                .with_class_ids(ids.iter().copied())
                .with_colors(colours)
                .with_radii([rerun::Radius::new_ui_points(SCAN_POINT_RADIUS)]),
        )
        .map_err(e)?;
        let (pts, ids) = select(true);
        let [r, g, b] = self.anomaly_colour;
        rec.log(
            entity::ANOMALY,
            &rerun::Points3D::new(pts)
                .with_class_ids(ids)
                .with_colors([rerun::Color::from_rgb(r, g, b)])
                .with_radii([rerun::Radius::new_ui_points(ANOMALY_POINT_RADIUS)]),
        )
        .map_err(e)?;
        let score_colours: Option<Vec<[u8; 3]>> = scan.scores.map(|scores| {
            let (lo, hi) = scores
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &s| {
                    (a.min(s), b.max(s))
                });
            let span = if hi > lo { hi - lo } else { 1.0 };
            scores
                .iter()
                .map(|&s| crate::math::plasma(((s - lo) / span) as f64))
                .collect()
        });
        if let Some(colours) = &score_colours {
            rec.log(
                entity::SCORES,
                &rerun::Points3D::new(xyz.iter().copied())
                    .with_colors(
                        colours
                            .iter()
                            .map(|&[r, g, b]| rerun::Color::from_rgb(r, g, b)),
                    )
                    .with_radii([rerun::Radius::new_ui_points(SCAN_POINT_RADIUS)]),
            )
            .map_err(e)?;
        }
        if let Some(sem) = scan.semantic {
            rec.log(
                entity::SEMANTIC_PREDICTION,
                &rerun::Points3D::new(xyz.iter().copied())
                    .with_class_ids(sem.iter().map(|l| l.semantic()))
                    .with_radii([rerun::Radius::new_ui_points(SCAN_POINT_RADIUS)]),
            )
            .map_err(e)?;
        }
        self.log_radius(scan.points)?;
        self.log_objects(scan.objects)?;
        self.log_range_image(scan, score_colours.as_deref())
    }

    /// The placement radius as a circle on the scan's ground (the 10th percentile of the
    /// heights of the points 3-20 m away, which is the road for a car-mounted sensor).
    fn log_radius(&self, points: &[Point]) -> Result<()> {
        let mut near: Vec<f32> = points
            .iter()
            .filter(|p| (3.0..20.0).contains(&p[0].hypot(p[1])))
            .map(|p| p[2])
            .collect();
        near.sort_by(f32::total_cmp);
        let ground = near.get(near.len() / 10).copied().unwrap_or(0.0);
        let r = self.radius_m as f32;
        let circle: Vec<[f32; 3]> = (0..=180)
            .map(|k| {
                let a = (k as f32 * 2.0).to_radians();
                [r * a.cos(), r * a.sin(), ground]
            })
            .collect();
        self.rec
            .log(
                entity::RADIUS,
                &rerun::LineStrips3D::new([circle])
                    .with_colors([rerun::Color::from_rgb(200, 200, 200)])
                    .with_radii([rerun::Radius::new_ui_points(1.0)]),
            )
            .map_err(rerun_err)?;
        // The label on the circle itself (a strip's label sits at its centre, the sensor).
        self.rec
            .log(
                entity::RADIUS,
                &rerun::Points3D::new([[r, 0.0, ground]])
                    .with_radii([rerun::Radius::new_ui_points(0.5)])
                    .with_labels([format!("{r:.0} m")]),
            )
            .map_err(rerun_err)?;
        Ok(())
    }

    /// Each object as its own entity: the box with its class, the insertion record as data
    /// (shown when the box is selected) and, given ModelNet, the placed mesh. The previous
    /// scan's objects are cleared first, so none lingers on the timeline.
    fn log_objects(&self, objects: &[ObjectView]) -> Result<()> {
        let rec = &self.rec;
        let e = rerun_err;
        rec.log(entity::OBJECTS, &rerun::Clear::recursive())
            .map_err(e)?;
        let [r, g, b] = self.anomaly_colour;
        for (k, o) in objects.iter().enumerate() {
            let path = format!("{}/{k}", entity::OBJECTS);
            let rc = &o.record;
            rec.log(
                path.as_str(),
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [[
                        o.pose.x as f32,
                        o.pose.y as f32,
                        (o.pose.z + rc.height_m / 2.0) as f32,
                    ]],
                    [[
                        rc.half_extent_m[0] as f32,
                        rc.half_extent_m[1] as f32,
                        (rc.height_m / 2.0) as f32,
                    ]],
                )
                .with_rotation_axis_angles([rerun::RotationAxisAngle::new(
                    [0.0f32, 0.0, 1.0],
                    rerun::Angle::from_radians(o.pose.yaw as f32),
                )])
                .with_colors([rerun::Color::from_rgb(r, g, b)])
                .with_class_ids([self.anomaly_label])
                .with_labels([format!("{} ({} points)", rc.class, rc.points)]),
            )
            .map_err(e)?;
            rec.log(path.as_str(), &insertion_values(rc)).map_err(e)?;
            if let Some(root) = &self.modelnet {
                let mesh = self.mesh(root, &rc.model)?;
                let mut placed = Vec::new();
                o.pose.apply(&mesh.mesh.vertices, &mut placed);
                let v = placed
                    .iter()
                    .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]);
                rec.log(
                    format!("{path}/mesh"),
                    &rerun::Mesh3D::new(v)
                        .with_triangle_indices(mesh.mesh.triangles.iter().copied())
                        .with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(r, g, b, 90)),
                )
                .map_err(e)?;
            }
        }
        Ok(())
    }

    /// The range image, like the paper's intensity figure: the nearest point of each cell.
    fn log_range_image(&self, scan: &ScanView, score_colours: Option<&[[u8; 3]]>) -> Result<()> {
        let e = rerun_err;
        let (h, w) = (self.projection.h, self.projection.w);
        let nearest = self.projection.nearest_points(scan.points);
        let range: Vec<f32> = nearest
            .iter()
            .map(|n| n.map_or(0.0, |(_, r)| r as f32))
            .collect();
        let intensity: Vec<f32> = nearest
            .iter()
            .map(|n| n.map_or(0.0, |(i, _)| scan.points[i][3]))
            .collect();
        let seg: Vec<u16> = nearest
            .iter()
            .map(|n| n.map_or(0, |(i, _)| scan.labels[i].semantic()))
            .collect();
        let res = [w as u32, h as u32];
        let rec = &self.rec;
        rec.log(
            entity::RANGE,
            &rerun::DepthImage::from_data_type_and_bytes(
                bytemuck::cast_slice::<f32, u8>(&range).to_vec(),
                res,
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        )
        .map_err(e)?;
        rec.log(
            entity::INTENSITY,
            &rerun::Image::from_elements(&intensity, res, rerun::ColorModel::L),
        )
        .map_err(e)?;
        rec.log(
            entity::LABELS,
            &rerun::SegmentationImage::new(
                bytemuck::cast_slice::<u16, u8>(&seg).to_vec(),
                rerun::components::ImageFormat::segmentation(res, rerun::ChannelDatatype::U16),
            ),
        )
        .map_err(e)?;
        if let Some(colours) = score_colours {
            let rgb: Vec<u8> = nearest
                .iter()
                .flat_map(|n| n.map_or([0, 0, 0], |(i, _)| colours[i]))
                .collect();
            rec.log(entity::SCORES_IMAGE, &rerun::Image::from_rgb24(rgb, res))
                .map_err(e)?;
        }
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

/// An object's insertion record as named values on its entity (`insertion.class`, ...).
fn insertion_values(o: &ObjectRecord) -> rerun::AnyValues {
    let text = |v: &str| -> ArrayRef { Arc::new(StringArray::from(vec![v.to_string()])) };
    let float = |v: f64| -> ArrayRef { Arc::new(Float64Array::from(vec![v])) };
    let count = |v: usize| -> ArrayRef { Arc::new(UInt64Array::from(vec![v as u64])) };
    let fields: [(&'static str, ArrayRef); 14] = [
        ("insertion.class", text(&o.class)),
        ("insertion.model", text(&o.model)),
        ("insertion.instance", count(o.instance as usize)),
        ("insertion.x_m", float(o.pose.x)),
        ("insertion.y_m", float(o.pose.y)),
        ("insertion.z_m", float(o.pose.z)),
        ("insertion.yaw_deg", float(o.pose.yaw.to_degrees())),
        ("insertion.distance_m", float(o.pose.x.hypot(o.pose.y))),
        ("insertion.size_m", float(o.size_m)),
        ("insertion.scale", float(o.scale)),
        ("insertion.height_m", float(o.height_m)),
        ("insertion.points", count(o.points)),
        (
            "insertion.removed_scan_points",
            count(o.removed_scan_points),
        ),
        ("insertion.attempts", count(o.attempts)),
    ];
    fields
        .into_iter()
        .fold(rerun::AnyValues::default(), |v, (name, array)| {
            v.with_component_from_data(name, array)
        })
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
    let folder = o
        .dataset
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (labels, file, name) = match crate::dataset::DatasetJson::read_if_present(o.dataset)? {
        Some(ds) => {
            let id = &ds.identity;
            let name = format!("{} {}, seed {}", id.dataset, id.split, id.seed);
            (ds.labels(o.dataset)?, ds.manifest_file(o.dataset)?, name)
        }
        None => {
            let m = o.manifest.ok_or_else(|| {
                Error::invalid(o.dataset, "no dataset.json here: pass --manifest")
            })?;
            (m.labels.clone(), m.file.clone(), folder.clone())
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
    let Some((first, last)) = scans.first().zip(scans.last()) else {
        return Err(Error::invalid(o.dataset, "no scans to record"));
    };
    let covered = if scans.len() == 1 {
        first.key()
    } else {
        format!("{} to {} ({} scans)", first.key(), last.key(), scans.len())
    };
    let methods = match o.predictions {
        Some(p) => Some(crate::score::predictions::Method::new(p, None)?),
        None => None,
    };
    let id = format!("lidar-ood:{folder}");
    let recorder = Recorder::new(&RecordingSetup {
        rrd: o.rrd,
        labels: &labels,
        projection: Projection::new(&file.sensor),
        modelnet: o.modelnet.map(Path::to_path_buf),
        recording_id: &id,
        name: &name,
        scans: &covered,
        anomaly_label: file.anomaly_label,
        radius_m: file.placement.radius_m,
        scores: methods.is_some(),
        semantics: methods.as_ref().is_some_and(|m| m.has_semantics),
    })?;
    for (position, s) in scans.iter().enumerate() {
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
            scan_step(&key, position),
            &ScanView {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_steps_spell_the_scan_id() {
        assert_eq!(scan_step("08/000040", 3), 8_000_040);
        assert_eq!(scan_step("0103/000012", 0), 103_000_012);
        assert_eq!(scan_step("00/000000", 5), 0);
        assert_eq!(scan_step("a/b", 7), 7);
    }

    #[test]
    fn muted_colours_keep_their_hue_and_lose_their_punch() {
        let road = muted([255, 0, 255]);
        assert!(road[0] > road[1] && road[2] > road[1]);
        assert!(road[0] < 200 && road[1] > 30);
    }
}
