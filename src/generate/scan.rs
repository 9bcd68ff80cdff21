//! One scan through the protocol: `generate_scan` is the table of contents, one named call per
//! stage (sample, index, place, occlude, re-project and shade, label, order, record); each stage is a
//! module of its own with plain data in and out. The sampling mode decides only which object
//! layer the stages use (`layer`): the range image of §4, or the scan's native grid.

use std::path::Path;
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;

use crate::effects::{
    real_object_of, AzimuthJitter, HoleRuns, IntensityResponse, RangeNoise, RayDrop,
    ResponseSource, RingElevation, ScanEffects, SensorEffects,
};
use crate::error::{Error, Result};
use crate::io::{Label, Point};
use crate::manifest::{ClassTable, Manifest, PlacementRules, SamplingMode, SplitRules};
use crate::math::hypot;
use crate::real_objects::RealObjects;
use crate::rings;

use super::beams::{ObjectBeams, PlacedMesh};
use super::firing::FiringSlots;
use super::grid::AllowedSurfaces;
use super::index::ScanIndex;
use super::label::{object_labels, ObjectPoints};
use super::layer::Layer;
use super::models::{MeshCache, PreparedMesh};
use super::native::NativeLayer;
use super::occlude::ObjectLayer;
use super::order::{object_slots, ObjectOrder, Slot};
use super::place::{fit_ground, free_space, Footprint, GroundPlane, Pose};
use super::project::Projection;
use super::record::{FailureRecord, ObjectRecord, PoseRecord, Rejection};
use super::sample::{draw_objects, ObjectDraw};
use super::sensor_view::SensorView;
use super::shade::{object_intensity, Material, ScanIntensity};
use super::surface::SurfaceSample;
use super::ObjectSampling;

/// Everything a scan needs that is the same for the whole run.
pub struct Context<'a> {
    pub split: &'a SplitRules,
    pub rules: &'a PlacementRules,
    pub surfaces: &'a AllowedSurfaces,
    pub classes: &'a ClassTable,
    pub models: &'a MeshCache,
    pub projection: Projection,
    pub sampling: SamplingMode,
    pub sensor_effects: SensorEffects,
    /// The labels whose objects `--sensor-effects scan-objects` reads the response on.
    pub real_objects: &'a RealObjects,
    pub anomaly_label: u16,
}

impl<'a> Context<'a> {
    /// The context of a run of manifest `m` with the split's `rules`, the classes drawn and
    /// the meshes (the manifest gives placement, sensor and anomaly label).
    pub fn of_run(
        m: &'a Manifest,
        split: &'a SplitRules,
        surfaces: &'a AllowedSurfaces,
        classes: &'a ClassTable,
        models: &'a MeshCache,
        real_objects: &'a RealObjects,
        sampling: ObjectSampling,
    ) -> Self {
        Context {
            split,
            rules: &m.file.placement,
            surfaces,
            classes,
            models,
            projection: Projection::new(&m.file.sensor),
            sampling: sampling.mode,
            sensor_effects: sampling.effects,
            real_objects,
            anomaly_label: m.file.anomaly_label,
        }
    }
}

/// What the protocol did to a scan; `label::OutputScan` turns it into the output files.
pub struct GeneratedScan {
    /// Base points behind an object, ascending.
    pub removed: Vec<u32>,
    pub object_points: Vec<ObjectPoints>,
    /// Where each object point is written among the kept base points (§6).
    pub slots: Vec<Slot>,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
    /// The resolution of the scan's intensities the objects were written at (`1/100`, `1`,
    /// `continuous`), for a scan that drew objects.
    pub intensity_resolution: Option<String>,
}

impl GeneratedScan {
    /// A scan that receives no object: written as it was read.
    fn untouched() -> Self {
        GeneratedScan {
            removed: vec![],
            object_points: vec![],
            slots: vec![],
            objects: vec![],
            failures: vec![],
            intensity_resolution: None,
        }
    }
}

/// Memory a thread reuses from scan to scan: the scan index, the object layers (range image:
/// H x W cells, reset cell by cell; native grid: remade per scan) and the sampling buffers.
/// Nothing in it carries over between scans but capacity.
#[derive(Default)]
pub struct Workspace {
    range_image: Option<ObjectLayer>,
    native: NativeLayer,
    index: ScanIndex,
    /// The range image mode's estimate of the scan's rings (where object points are written).
    sensor: Option<rings::SensorEstimate>,
    /// Its firing slots, for a scan stored firing by firing.
    firing: Option<FiringSlots>,
    /// The scan's sensor effects, with `--sensor-effects scan`.
    effects: Option<ScanEffects>,
    /// The sweep's motion, where the run fits it (with effects, and in `raycast-moving`) and it
    /// explains the rings: the sensor wrote its returns in the order it fired them.
    motion: Option<rings::SweepMotion>,
    /// The range image's scan as the sensor saw it, with effects where the motion explains
    /// the rings (`sensor_view`).
    view: SensorView,
    /// Whether `view` is this scan's.
    viewed: bool,
    /// The placed vertices of the proposal being checked.
    placed: Vec<[f64; 3]>,
    /// The range image's surface sampling buffers.
    angles: Vec<[f64; 2]>,
    samples: Vec<SurfaceSample>,
}

/// Insert anomalies into one base scan. The body is the protocol, stage by stage.
pub fn generate_scan(
    ctx: &Context,
    points: &[Point],
    labels: &[Label],
    tag: Option<&Path>,
    ws: &mut Workspace,
    rng: &mut ChaCha8Rng,
) -> Result<GeneratedScan> {
    // sample (§1-2): does this scan get objects, and which?
    let draws = draw_objects(ctx.split, ctx.classes, ctx.models, rng);
    if draws.is_empty() {
        return Ok(GeneratedScan::untouched());
    }
    // index: what the stages look up in the base scan, built once per scan; in the raycast
    // mode also the scan's own sensor, which gives the cells of the object layer.
    let (scan, mut layer, scratch) = ws.prepare(ctx, points, labels, tag)?;
    // place (§3), each object in turn; a proposal's visibility is judged through occlusion.
    let (placements, failures) = place_objects(ctx, &scan, draws, &mut layer, scratch, rng)?;
    // occlude (§4): the scan points that lie behind an object.
    let (removed, removed_per_object) = layer.occluded_scan_points(scan.points, scan.index);
    // re-project and shade (§4-5): one point per object-won cell (or, in a scan stored firing
    // by firing, per firing it hides), with its intensity; with sensor effects (§5b, opt-in)
    // as imperfect as the scan's own returns.
    let shaded = reproject_and_shade(ctx, &scan, &layer, &placements, &removed, rng);
    // order (§6): each object point where the sensor would have written it.
    let slots = {
        let objects: Vec<ObjectOrder> = (shaded.iter())
            .map(|o| ObjectOrder {
                points: &o.points,
                rings: &o.rings,
                replaces: o.replaces.as_deref(),
            })
            .collect();
        object_slots(layer.stored_rings(), scan.motion, scan.points, &objects)
    };
    // label (§6): the anomaly label and a fresh instance id per object.
    let shaded = shaded.into_iter().map(|o| o.points).collect();
    let object_points = label_objects(ctx, scan.index.max_instance, shaded)?;
    // record (§6): what insertions.jsonl says about each object.
    let objects = record_objects(&placements, &object_points, &removed_per_object);
    Ok(GeneratedScan {
        removed,
        object_points,
        slots,
        objects,
        failures,
        intensity_resolution: Some(scan.index.intensity.resolution()),
    })
}

/// The base scan with its index: what every stage reads.
struct IndexedScan<'s> {
    points: &'s [Point],
    index: &'s ScanIndex,
    /// The sensor's imperfections, as the scan shows them (`--sensor-effects scan`).
    effects: Option<&'s ScanEffects>,
    /// The sweep's motion, when the run fitted it and it explains the rings.
    motion: Option<&'s rings::SweepMotion>,
}

impl Workspace {
    /// Index the scan and make the object layer of the run's mode ready for it. The raycast
    /// mode estimates the scan's sensor here: a scan whose rings cannot be recovered is an
    /// error.
    fn prepare<'s>(
        &'s mut self,
        ctx: &Context,
        points: &'s [Point],
        labels: &[Label],
        tag: Option<&Path>,
    ) -> Result<(IndexedScan<'s>, Layer<'s>, &'s mut Vec<[f64; 3]>)> {
        self.index.rebuild(points, labels, ctx.surfaces, ctx.rules);
        self.effects = None;
        self.motion = None;
        self.viewed = false;
        let wanted = !ctx.sensor_effects.is_none();
        let on_objects = ctx.sensor_effects == SensorEffects::ScanObjects;
        // The effects are read off the scan itself, ring by ring (range noise on its ground).
        let effects = |sensor: Option<&rings::SensorEstimate>| -> Result<Option<ScanEffects>> {
            if !wanted {
                return Ok(None);
            }
            let option = ctx.sensor_effects.as_str();
            let sensor = sensor.ok_or_else(|| {
                Error::usage(format!(
                    "--sensor-effects {option}: the scan's rings cannot be estimated"
                ))
            })?;
            let ground = |l: u16| ctx.surfaces.contains(Label::new(l, 0));
            let real_object = |l: u16| on_objects && ctx.real_objects.contains(l);
            ScanEffects::estimate(points, labels, sensor, ground, real_object)
                .map(Some)
                .map_err(|why| Error::usage(format!("--sensor-effects {option}: {why}")))
        };
        // The rings' beams for the object points (§5b ring elevation), off them as the real
        // objects' returns are when the response was read on them (`scan-objects`).
        let on_rings = |e: &ScanEffects, sensor: &rings::SensorEstimate, motion| {
            let on = RingElevation::with_motion(points, sensor, motion);
            if e.response_source == ResponseSource::RealObjects {
                let object_of = real_object_of(labels, |l| ctx.real_objects.contains(l));
                on.on_real_objects(points, sensor, &object_of)
            } else {
                on
            }
        };
        let (angles, samples) = (&mut self.angles, &mut self.samples);
        let layer = match ctx.sampling {
            SamplingMode::RangeImage => {
                if !(self.range_image.as_ref()).is_some_and(|l| l.fits(&ctx.projection)) {
                    self.range_image = Some(ObjectLayer::new(ctx.projection));
                }
                // The scan's rings say where object points are written; a scan whose rings
                // cannot be recovered keeps the paper's layout (objects after the scan). A
                // scan stored firing by firing has its objects take its firings' slots.
                self.sensor = rings::estimate_scan(points, tag, ctx.projection.h).ok();
                self.effects = effects(self.sensor.as_ref())?;
                self.firing = (self.sensor.as_ref())
                    .and_then(|s| FiringSlots::of(s, points, ctx.rules.radius_m));
                // The image's rows are not the rings: with effects, its points go on the beams
                // of the rings they are written in (a firing-order scan's already take its
                // firings' beams).
                // Where the sweep's motion explains the rings, the image is built as the sensor
                // saw the scan, so that its objects hide what the sensor's own rays would.
                if let (Some(e), Some(s), None) = (&mut self.effects, &self.sensor, &self.firing) {
                    let motion = rings::sweep_motion(points, s);
                    self.motion = motion.clone().filter(|m| m.explains_the_rings());
                    e.on_rings = Some(on_rings(e, s, motion));
                    if let Some(m) = &self.motion {
                        self.view.rebuild(points, m.path());
                        self.viewed = true;
                    }
                }
                let layer = self.range_image.as_mut().expect("just made");
                let path = self.viewed.then(|| self.view.path());
                layer.reset(self.firing.is_some(), path);
                Layer::RangeImage {
                    layer,
                    angles,
                    samples,
                    sensor: self.sensor.as_ref(),
                    firing: self.firing.as_ref(),
                    view: self.viewed.then_some(&self.view),
                }
            }
            SamplingMode::Raycast | SamplingMode::RaycastMoving => {
                // SemanticPOSS's tag grid has the sensor's beams as rows; it is read only for
                // the scans that receive objects.
                let sensor = rings::estimate_scan(points, tag, ctx.projection.h)?;
                self.effects = effects(Some(&sensor))?;
                // The rays follow the beams; with effects the objects' returns lie off them as
                // the scan's returns at their range do (and, `scan-objects`, as the real
                // objects' do), seen from where the sensor was: `raycast` casts from where the
                // sweep started, a firing-order sweep's rays too.
                let moving = ctx.sampling == SamplingMode::RaycastMoving;
                let off_beams = self.effects.is_some();
                let motion = (moving || off_beams)
                    .then(|| rings::sweep_motion(points, &sensor))
                    .flatten();
                self.motion = motion.clone().filter(|m| m.explains_the_rings());
                if let Some(e) = self.effects.as_mut().filter(|_| off_beams) {
                    e.on_rings = Some(on_rings(e, &sensor, motion.clone()));
                }
                // The moving mode casts from where the sensor was at each firing, when the
                // sweep's motion explains the rings (a still sensor is the plain mode).
                let motion = motion.filter(|m| moving && m.explains_the_rings());
                match motion {
                    Some(m) => self.native.prepare_moving(sensor, m, points)?,
                    None => self.native.prepare(sensor, points),
                }
                Layer::Raycast(&mut self.native)
            }
        };
        let scan = IndexedScan {
            points,
            index: &self.index,
            effects: self.effects.as_ref(),
            motion: self.motion.as_ref(),
        };
        Ok((scan, layer, &mut self.placed))
    }
}

/// A drawn object with its mesh and the size of its scaled bounding box.
struct Candidate {
    draw: ObjectDraw,
    mesh: Arc<PreparedMesh>,
    /// Metres per model unit.
    scale: f64,
    /// Footprint half extents and height after scaling (m).
    hx: f64,
    hy: f64,
    height: f64,
}

impl Candidate {
    fn new(ctx: &Context, draw: ObjectDraw) -> Result<Self> {
        let mesh = ctx.models.get(&draw.class, draw.model)?;
        let scale = draw.size_m / mesh.max_extent;
        let (lo, hi) = mesh.mesh.bounds();
        Ok(Candidate {
            hx: lo[0].abs().max(hi[0].abs()) * scale,
            hy: lo[1].abs().max(hi[1].abs()) * scale,
            height: hi[2] * scale,
            draw,
            mesh,
            scale,
        })
    }

    /// The footprint if the object stood at (x, y).
    fn footprint_at(&self, (cx, cy): (f64, f64)) -> Footprint {
        Footprint {
            cx,
            cy,
            yaw: self.draw.yaw,
            hx: self.hx,
            hy: self.hy,
            height: self.height,
        }
    }
}

/// An object that found its place.
struct Placement {
    object: Candidate,
    pose: Pose,
    footprint: Footprint,
    ground: GroundPlane,
    attempts: usize,
}

/// Place the drawn objects one after the other (§3.5): each gets up to `attempts` proposals;
/// the first that passes every check is committed to the object layer, and an object that
/// never fits is recorded as a failure.
fn place_objects(
    ctx: &Context,
    scan: &IndexedScan,
    draws: Vec<ObjectDraw>,
    layer: &mut Layer,
    placed: &mut Vec<[f64; 3]>,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Placement>, Vec<FailureRecord>)> {
    let mut placer = Placer {
        ctx,
        scan,
        layer,
        placed,
    };
    let (mut placements, mut failures) = (Vec::new(), Vec::new());
    for draw in draws {
        let object = Candidate::new(ctx, draw)?;
        match placer.place(object, &placements, rng) {
            Ok(placement) => placements.push(placement),
            Err(failure) => failures.push(failure),
        }
    }
    Ok((placements, failures))
}

/// What placing an object consults and changes.
struct Placer<'p, 's, 'w> {
    ctx: &'p Context<'p>,
    scan: &'p IndexedScan<'s>,
    layer: &'p mut Layer<'w>,
    /// The proposal's placed vertices.
    placed: &'p mut Vec<[f64; 3]>,
}

impl Placer<'_, '_, '_> {
    /// Up to `attempts` proposals; the first that passes `check_proposal` is the placement.
    /// A failure records the reason of the last proposal and how many were made.
    fn place(
        &mut self,
        object: Candidate,
        placed: &[Placement],
        rng: &mut ChaCha8Rng,
    ) -> std::result::Result<Placement, FailureRecord> {
        let (mut reason, mut attempts) = (Rejection::NoAllowedSurface, 0);
        for attempt in 1..=self.ctx.rules.attempts {
            attempts = attempt;
            let Some(spot) = self.scan.index.grid.propose(rng) else {
                reason = Rejection::NoAllowedSurface;
                break;
            };
            let footprint = object.footprint_at(spot);
            match self.check_proposal(&object, &footprint, placed) {
                Ok((pose, ground)) => {
                    return Ok(Placement {
                        object,
                        pose,
                        footprint,
                        ground,
                        attempts: attempt,
                    })
                }
                Err(r) => reason = r,
            }
        }
        Err(FailureRecord {
            class: object.draw.class.clone(),
            model: object.mesh.rel_path.clone(),
            reason,
            attempts,
        })
    }

    /// The §3 checks of one proposal, cheapest first; the first that fails rejects it. On
    /// success the object is committed to the object layer.
    fn check_proposal(
        &mut self,
        object: &Candidate,
        fp: &Footprint,
        placed: &[Placement],
    ) -> std::result::Result<(Pose, GroundPlane), Rejection> {
        let rules = self.ctx.rules;
        let (grid, points) = (&self.scan.index.grid, self.scan.points);
        // §3.1: the whole footprint within the radius.
        if fp
            .corners()
            .iter()
            .any(|c| hypot(c[0], c[1]) > rules.radius_m)
        {
            return Err(Rejection::OutsideRadius);
        }
        // §3.3: not on an object already placed in this scan.
        if placed
            .iter()
            .any(|p| p.footprint.overlaps(fp, rules.free_space_margin_m))
        {
            return Err(Rejection::OverlapsObject);
        }
        // §3.2: a ground plane under the footprint, not too steep.
        let support = hypot(fp.hx, fp.hy) + rules.support_margin_m;
        let ground = fit_ground(grid, points, fp.cx, fp.cy, support, rules)?;
        // §3.3: nothing of another class inside the object's box.
        free_space(grid, points, fp, &ground, rules)?;
        // The lowest point on the plane; every vertex within the radius.
        let pose = Pose {
            x: fp.cx,
            y: fp.cy,
            z: ground.height(fp.cx, fp.cy),
            yaw: fp.yaw,
            scale: object.scale,
        };
        pose.apply(&object.mesh.mesh.vertices, self.placed);
        let r2_max = rules.radius_m * rules.radius_m;
        if self
            .placed
            .iter()
            .any(|v| v[0] * v[0] + v[1] * v[1] > r2_max)
        {
            return Err(Rejection::OutsideRadius);
        }
        // §3.4: visible after occlusion (§4), judged on the mode's object layer.
        let placed = PlacedMesh {
            placed: self.placed,
            mesh: &object.mesh,
            pose: &pose,
        };
        self.layer
            .try_add(&placed, points, self.scan.index, rules)?;
        Ok((pose, ground))
    }
}

/// An object's points, shaded, with what the order stage needs of them.
struct ShadedObject {
    points: Vec<Point>,
    rings: Vec<u16>,
    replaces: Option<Vec<u32>>,
}

/// Every placed object's points on their beams, shaded, with the scan's sensor effects when
/// the run asks for them.
fn reproject_and_shade(
    ctx: &Context,
    scan: &IndexedScan,
    layer: &Layer,
    placements: &[Placement],
    removed: &[u32],
    rng: &mut ChaCha8Rng,
) -> Vec<ShadedObject> {
    let response = scan.effects.map(|e| &e.intensity);
    (placements.iter().enumerate())
        .map(|(k, placement)| {
            let beams = match scan.effects {
                Some(e) => {
                    let limits = (ctx.rules.radius_m, ctx.rules.min_visible_points);
                    let mut beams = layer.object_beams_fired(
                        k,
                        scan.points,
                        removed,
                        &e.half_steps,
                        limits,
                        rng,
                    );
                    layer.shade_by_the_faces_hit(
                        &mut beams,
                        &placement.object.mesh,
                        &placement.pose,
                    );
                    beams
                }
                None => layer.object_beams(k, scan.points, removed),
            };
            let shaded = shade(ctx, &beams, placement, &scan.index.intensity, response, rng);
            match scan.effects {
                Some(e) => {
                    let radius = ctx.rules.radius_m;
                    let mut noisy = add_range_noise(shaded, &beams, &e.range_noise, radius, rng);
                    if layer.emits_at_model_azimuths() {
                        jitter_azimuths(&mut noisy, &beams.on_scan_firings, &e.azimuth_jitter, rng);
                    }
                    if let Some(rings) = &e.on_rings {
                        put_on_rings(&mut noisy, rings, rng);
                    }
                    drop_rays(noisy, &e.ray_drop, ctx.rules.min_visible_points, rng)
                }
                None => shaded,
            }
        })
        .collect()
}

/// Each object point turned about the sensor's axis by N(0, σ of its ring) degrees
/// (`effects::AzimuthJitter`), one draw per point in emission order: its range and elevation
/// stay, its azimuth strays from the model's even step as the scan's own returns do. A point
/// on one of the scan's own firings (`on_scan_firings`) already strays as they do, and stays.
fn jitter_azimuths(
    shaded: &mut ShadedObject,
    on_scan_firings: &[bool],
    jitter: &AzimuthJitter,
    rng: &mut ChaCha8Rng,
) {
    for (k, (p, &ring)) in shaded.points.iter_mut().zip(&shaded.rings).enumerate() {
        if on_scan_firings.get(k) == Some(&true) {
            continue;
        }
        let sigma = jitter.sigma_deg.get(ring as usize).copied().unwrap_or(0.0);
        let (s, c) = crate::math::sin_cos(crate::math::gaussian(rng, sigma).to_radians());
        let (x, y) = (p[0] as f64, p[1] as f64);
        p[0] = (x * c - y * s) as f32;
        p[1] = (x * s + y * c) as f32;
    }
}

/// Each object point put on the beam of the ring it is written in (`effects::RingElevation`),
/// at its range and azimuth as the sensor saw it, one draw per point in emission order.
fn put_on_rings(shaded: &mut ShadedObject, rings: &RingElevation, rng: &mut ChaCha8Rng) {
    for (p, &ring) in shaded.points.iter_mut().zip(&shaded.rings) {
        let q = rings.put_on_ring(p, ring as usize, rng);
        p[..3].copy_from_slice(&q);
    }
}

/// Each object point lost with its ring's drop rate (`effects::RayDrop`), one draw per point
/// in emission order, or (`scan-objects`) in the holes of a real object's ring, stretched over
/// each of its rings (`lost_in_holes`); a drop that would leave the object fewer than
/// `min_visible` points is not taken. The scan points behind a dropped point stay removed: the
/// beam hit the object.
fn drop_rays(
    shaded: ShadedObject,
    drop: &RayDrop,
    min_visible: usize,
    rng: &mut ChaCha8Rng,
) -> ShadedObject {
    use rand::Rng;
    let lost: Vec<bool> = match &drop.runs {
        None => (shaded.rings.iter())
            .map(|&ring| rng.random::<f64>() < drop.rate.get(ring as usize).copied().unwrap_or(0.0))
            .collect(),
        Some(runs) => lost_in_holes(&shaded, runs, rng),
    };
    let n = lost.len();
    let mut kept = 0;
    let keep: Vec<bool> = (lost.iter().enumerate())
        .map(|(j, &l)| {
            let k = !l || kept + (n - j - 1) < min_visible;
            kept += usize::from(k);
            k
        })
        .collect();
    fn only_kept<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
        (v.iter().zip(keep))
            .filter(|(_, &k)| k)
            .map(|(x, _)| *x)
            .collect()
    }
    ShadedObject {
        points: only_kept(&shaded.points, &keep),
        rings: only_kept(&shaded.rings, &keep),
        replaces: shaded.replaces.as_deref().map(|r| only_kept(r, &keep)),
    }
}

/// `scan-objects`: which object points fall in a hole. Each ring of the object, its points
/// along its turn (by azimuth, the short way round), takes the holes of one run of the real
/// objects of its range bin (by its middle point; one draw a ring), stretched over it
/// (`effects::RealRun::lost_of`).
fn lost_in_holes(shaded: &ShadedObject, runs: &HoleRuns, rng: &mut ChaCha8Rng) -> Vec<bool> {
    let mut lost = vec![false; shaded.points.len()];
    for turn in along_rings(shaded) {
        let p = &shaded.points[turn[turn.len() / 2]];
        let range = hypot(hypot(p[0] as f64, p[1] as f64), p[2] as f64);
        if let Some(run) = runs.at(range).draw(rng) {
            for (&i, l) in turn.iter().zip(run.lost_of(turn.len())) {
                lost[i] = l;
            }
        }
    }
    lost
}

/// The object's points ring by ring (ascending), each ring's along its turn
/// (`math::along_turn`: by azimuth, the short way round the ±180° seam; ties in emission
/// order).
fn along_rings(shaded: &ShadedObject) -> Vec<Vec<usize>> {
    let mut by_ring: std::collections::BTreeMap<u16, Vec<(f64, usize)>> = Default::default();
    for (i, (p, &ring)) in shaded.points.iter().zip(&shaded.rings).enumerate() {
        let az = crate::math::atan2(p[1] as f64, p[0] as f64).to_degrees();
        by_ring.entry(ring).or_default().push((az, i));
    }
    (by_ring.into_values())
        .map(|mut turn| {
            crate::math::along_turn(&mut turn);
            turn.into_iter().map(|(_, i)| i).collect()
        })
        .collect()
}

/// An object's points on their beams (§4 emission), shaded (§5).
fn shade(
    ctx: &Context,
    beams: &ObjectBeams,
    placement: &Placement,
    scan_intensity: &ScanIntensity,
    response: Option<&IntensityResponse>,
    rng: &mut ChaCha8Rng,
) -> ShadedObject {
    let class = ctx
        .classes
        .get(&placement.object.draw.class)
        .expect("drawn from the table");
    let material = Material {
        rho: class.rho,
        rho_mean: ctx.classes.rho_mean,
        noise_fraction: ctx.classes.noise_sigma_fraction,
    };
    let intensity = object_intensity(&material, scan_intensity, &beams.hits, response, rng);
    let points = (beams.xyz.iter().zip(&intensity))
        .map(|(p, &i)| [p[0], p[1], p[2], i])
        .collect();
    ShadedObject {
        points,
        rings: beams.rings.clone(),
        replaces: beams.replaces.clone(),
    }
}

/// Each object point moved along its beam by N(0, σ) of its ring, σ read off the scan
/// (`effects::RangeNoise`), one draw per point in emission order after its shading; a point
/// the draw would put past the placement radius stays where it was.
fn add_range_noise(
    mut shaded: ShadedObject,
    beams: &ObjectBeams,
    noise: &RangeNoise,
    radius_m: f64,
    rng: &mut ChaCha8Rng,
) -> ShadedObject {
    for (p, (hit, &ring)) in shaded
        .points
        .iter_mut()
        .zip(beams.hits.iter().zip(&beams.rings))
    {
        let sigma = noise.sigma_m.get(ring as usize).copied().unwrap_or(0.0);
        let n = crate::math::gaussian(rng, sigma);
        let d = hit.direction;
        let q = [0, 1, 2].map(|k| (p[k] as f64 + n * d[k]) as f32);
        if (q[0] as f64).hypot(q[1] as f64) <= radius_m - 1e-4 {
            p[..3].copy_from_slice(&q);
        }
    }
    shaded
}

/// Each object's points with the anomaly label and its fresh instance id.
fn label_objects(
    ctx: &Context,
    max_instance: u16,
    shaded: Vec<Vec<Point>>,
) -> Result<Vec<ObjectPoints>> {
    let labels = object_labels(max_instance, shaded.len(), ctx.anomaly_label)?;
    Ok(shaded
        .into_iter()
        .zip(labels)
        .map(|(points, label)| ObjectPoints { points, label })
        .collect())
}

/// What `insertions.jsonl` says about each placed object.
fn record_objects(
    placements: &[Placement],
    object_points: &[ObjectPoints],
    removed_per_object: &[usize],
) -> Vec<ObjectRecord> {
    placements
        .iter()
        .zip(object_points)
        .zip(removed_per_object)
        .map(|((pl, obj), &removed)| ObjectRecord {
            class: pl.object.draw.class.clone(),
            model: pl.object.mesh.rel_path.clone(),
            model_sha256: pl.object.mesh.sha256.clone(),
            instance: obj.label.instance(),
            pose: PoseRecord {
                x: pl.pose.x,
                y: pl.pose.y,
                z: pl.pose.z,
                yaw: pl.pose.yaw,
            },
            size_m: pl.object.draw.size_m,
            scale: pl.pose.scale,
            half_extent_m: [pl.footprint.hx, pl.footprint.hy],
            height_m: pl.footprint.height,
            ground: [pl.ground.a, pl.ground.b, pl.ground.c],
            points: obj.points.len(),
            removed_scan_points: removed,
            attempts: pl.attempts,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::{RealRun, RealRuns};
    use rand::SeedableRng;

    fn object(rings: &[u16]) -> ShadedObject {
        ShadedObject {
            points: (0..rings.len())
                .map(|i| [i as f32, 0.0, 0.0, 0.0])
                .collect(),
            rings: rings.to_vec(),
            replaces: None,
        }
    }

    /// Every ring of the real objects `firings` long with one hole of `len` at `first`.
    fn holes(firings: u32, first: u32, len: u32) -> RayDrop {
        let run = RealRun {
            firings,
            holes: vec![(first, len)],
        };
        let runs = RealRuns::new(vec![run]);
        RayDrop {
            rate: Vec::new(),
            runs: Some(HoleRuns {
                bins: vec![None; 4],
                all: runs,
            }),
        }
    }

    /// `scan-objects`: each ring of an object takes a real run's holes, stretched over it: the
    /// same share lost, at the same place along it, never its first or last point; the object
    /// keeps its `min_visible` points.
    #[test]
    fn a_ring_takes_a_real_runs_holes_stretched_over_it() {
        // Four rings of 101 points; the real run: 51 firings, 10 lost from firing 20 (at
        // 0.39-0.59 of its length): points 39-58 of each ring.
        let rings: Vec<u16> = (0..4u16)
            .flat_map(|r| std::iter::repeat_n(r, 101))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let kept = drop_rays(object(&rings), &holes(51, 20, 10), 10, &mut rng);
        let kept_at: Vec<usize> = kept.points.iter().map(|p| p[0] as usize).collect();
        let expected: Vec<usize> = (0..404)
            .filter(|i| !(39..59).contains(&(i % 101)))
            .collect();
        assert_eq!(kept_at, expected);
        // A ring of 11 points: 2 lost (the share, 10 / 50 of the gaps), one of 3 none of its
        // ends.
        let run = RealRun {
            firings: 51,
            holes: vec![(20, 10)],
        };
        let lost = run.lost_of(11);
        assert_eq!(lost.iter().filter(|&&l| l).count(), 2, "{lost:?}");
        assert!(!lost[0] && !lost[10]);
        let edge = RealRun {
            firings: 5,
            holes: vec![(1, 3)],
        };
        assert_eq!(edge.lost_of(3), vec![false, true, false]);
        assert_eq!(edge.lost_of(2), vec![false, false]);
        // Holes everywhere: the object still keeps its floor.
        let kept = drop_rays(object(&[0; 40]), &holes(40, 1, 38), 10, &mut rng);
        assert_eq!(kept.points.len(), 10);
    }

    /// A ring's points are walked along its turn, whatever their emission order: the short way
    /// round the ±180° seam, from the widest gap.
    #[test]
    fn a_rings_turn_is_read_by_azimuth_the_short_way_round_the_seam() {
        let at = |deg: f64| {
            let (s, c) = deg.to_radians().sin_cos();
            [10.0 * c as f32, 10.0 * s as f32, 0.0, 0.0]
        };
        let shaded = ShadedObject {
            points: [179.0, -179.5, 179.5, -179.0, 10.0, 12.0, 11.0]
                .map(at)
                .to_vec(),
            rings: vec![3, 3, 3, 3, 1, 1, 1],
            replaces: None,
        };
        assert_eq!(along_rings(&shaded), vec![vec![4, 6, 5], vec![0, 2, 1, 3]]);
    }
}
