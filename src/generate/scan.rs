//! One scan through the protocol: sample, (index), place, project, occlude, shade, label.

use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::io::{Label, Point};
use crate::manifest::{ClassTable, PlacementRules, SplitRules};
use crate::math::hypot;

use super::index::ScanIndex;
use super::label::{object_labels, ObjectPoints};
use super::models::{MeshCache, PreparedMesh};
use super::occlude::ObjectLayer;
use super::place::{
    fit_ground, free_space, AllowedSurfaces, Footprint, GroundPlane, Pose, Rejection,
};
use super::project::Projection;
use super::record::{FailureRecord, ObjectRecord, PoseRecord};
use super::sample::{draw_objects, place_vertices, sample_surface, ObjectDraw, SurfaceSample};
use super::shade::object_intensity;

/// Everything a scan needs that is the same for the whole run.
pub struct Context<'a> {
    pub split: &'a SplitRules,
    pub rules: &'a PlacementRules,
    pub surfaces: &'a AllowedSurfaces,
    pub classes: &'a ClassTable,
    pub models: &'a MeshCache,
    pub projection: Projection,
    pub anomaly_label: u16,
}

/// What the protocol did to a scan; `label::OutputScan` turns it into the output files.
pub struct GeneratedScan {
    /// Base points behind an object, ascending.
    pub removed: Vec<u32>,
    pub object_points: Vec<ObjectPoints>,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
}

/// An object that found its place, before shading.
struct Placement {
    draw: ObjectDraw,
    mesh: std::sync::Arc<PreparedMesh>,
    pose: Pose,
    footprint: Footprint,
    ground: GroundPlane,
    attempts: usize,
}

/// Memory a thread reuses from scan to scan: the scan indexes, the object layer (H x W
/// cells, reset cell by cell) and the sampling buffers. Nothing in it carries over between
/// scans but capacity.
#[derive(Default)]
pub struct Workspace {
    layer: Option<ObjectLayer>,
    index: ScanIndex,
    scratch: Scratch,
}

/// Insert anomalies into one base scan. The body is the protocol, stage by stage.
pub fn generate_scan(
    ctx: &Context,
    points: &[Point],
    labels: &[Label],
    ws: &mut Workspace,
    rng: &mut ChaCha8Rng,
) -> Result<GeneratedScan> {
    // sample: does this scan get objects, and which?
    let draws = draw_objects(ctx.split, ctx.classes, ctx.models, rng);
    if draws.is_empty() {
        return Ok(GeneratedScan {
            removed: vec![],
            object_points: vec![],
            objects: vec![],
            failures: vec![],
        });
    }
    if !ws.layer.as_ref().is_some_and(|l| l.fits(&ctx.projection)) {
        ws.layer = Some(ObjectLayer::new(ctx.projection));
    }
    let layer = ws.layer.as_mut().expect("just made");
    layer.reset();
    // index: what the stages look up in the base scan, built once per scan.
    ws.index.rebuild(points, labels, ctx.surfaces, ctx.rules);
    insert(ctx, points, draws, &ws.index, layer, &mut ws.scratch, rng)
}

fn insert(
    ctx: &Context,
    points: &[Point],
    draws: Vec<ObjectDraw>,
    index: &ScanIndex,
    layer: &mut ObjectLayer,
    scratch: &mut Scratch,
    rng: &mut ChaCha8Rng,
) -> Result<GeneratedScan> {
    // place + project + occlude, one object after the other.
    let mut placements: Vec<Placement> = Vec::new();
    let mut failures = Vec::new();
    for draw in draws {
        let mesh = ctx.models.get(&draw.class, draw.model)?;
        match place_object(
            ctx,
            &draw,
            &mesh,
            points,
            index,
            layer,
            &placements,
            scratch,
            rng,
        ) {
            Ok((pose, footprint, ground, attempts)) => placements.push(Placement {
                draw,
                mesh,
                pose,
                footprint,
                ground,
                attempts,
            }),
            Err((reason, attempts)) => failures.push(FailureRecord {
                class: draw.class.clone(),
                model: mesh.rel_path.clone(),
                reason,
                attempts,
            }),
        }
    }

    // occlude: scan points in object-won cells are behind an object.
    let mut removed = Vec::new();
    let removed_per_object = layer.removed_scan_points(points, index, &mut removed);

    // re-project one point per won cell, and shade it.
    let scan_intensity = &index.intensity;
    let mut shaded = Vec::with_capacity(placements.len());
    for (k, pl) in placements.iter().enumerate() {
        let proj = layer.projection();
        let (mut xyz, mut beams, mut normals) = (Vec::new(), Vec::new(), Vec::new());
        // Every final cell emits its point: the layer let no cell past the radius take part.
        for (cell, range, normal) in layer.final_cells(k) {
            let p = proj.reproject(cell, range);
            xyz.push(proj.emitted_point(cell, range));
            beams.push(([p[0] / range, p[1] / range, p[2] / range], range));
            normals.push(normal);
        }
        let class = ctx
            .classes
            .get(&pl.draw.class)
            .expect("drawn from the table");
        let mut intensity = Vec::new();
        object_intensity(
            class.rho,
            ctx.classes.rho_mean,
            ctx.classes.noise_sigma_fraction,
            scan_intensity,
            &beams,
            &normals,
            rng,
            &mut intensity,
        );
        shaded.push(
            xyz.iter()
                .zip(&intensity)
                .map(|(p, &i)| [p[0], p[1], p[2], i])
                .collect::<Vec<Point>>(),
        );
    }

    // label: the objects get the anomaly label and fresh instance ids.
    let object_labels = object_labels(index.max_instance, shaded.len(), ctx.anomaly_label)?;
    let object_points: Vec<ObjectPoints> = shaded
        .into_iter()
        .zip(&object_labels)
        .map(|(points, &label)| ObjectPoints { points, label })
        .collect();
    let records = placements
        .iter()
        .zip(&object_points)
        .zip(removed_per_object)
        .map(|((pl, obj), removed)| ObjectRecord {
            class: pl.draw.class.clone(),
            model: pl.mesh.rel_path.clone(),
            model_sha256: pl.mesh.sha256.clone(),
            instance: obj.label.instance(),
            pose: PoseRecord {
                x: pl.pose.x,
                y: pl.pose.y,
                z: pl.pose.z,
                yaw: pl.pose.yaw,
            },
            size_m: pl.draw.size_m,
            scale: pl.pose.scale,
            half_extent_m: [pl.footprint.hx, pl.footprint.hy],
            height_m: pl.footprint.height,
            ground: [pl.ground.a, pl.ground.b, pl.ground.c],
            points: obj.points.len(),
            removed_scan_points: removed,
            attempts: pl.attempts,
        })
        .collect();
    Ok(GeneratedScan {
        removed,
        object_points,
        objects: records,
        failures,
    })
}

#[derive(Default)]
struct Scratch {
    placed: Vec<[f64; 3]>,
    angles: Vec<[f64; 2]>,
    samples: Vec<SurfaceSample>,
}

/// Up to `attempts` proposals; the first that passes every check is committed to the layer.
#[allow(clippy::too_many_arguments)]
fn place_object(
    ctx: &Context,
    draw: &ObjectDraw,
    mesh: &PreparedMesh,
    points: &[Point],
    index: &ScanIndex,
    layer: &mut ObjectLayer,
    placed_so_far: &[Placement],
    scratch: &mut Scratch,
    rng: &mut ChaCha8Rng,
) -> Result<(Pose, Footprint, GroundPlane, usize), (Rejection, usize)> {
    let (rules, grid) = (ctx.rules, &index.grid);
    let scale = draw.size_m / mesh.max_extent;
    let (lo, hi) = mesh.mesh.bounds();
    let (hx, hy, height) = (
        lo[0].abs().max(hi[0].abs()) * scale,
        lo[1].abs().max(hi[1].abs()) * scale,
        hi[2] * scale,
    );
    let r2_max = rules.radius_m * rules.radius_m;
    let mut last = Rejection::NoAllowedSurface;
    for attempt in 1..=rules.attempts {
        let Some((x, y)) = grid.propose(rng) else {
            return Err((Rejection::NoAllowedSurface, attempt));
        };
        let footprint = Footprint {
            cx: x,
            cy: y,
            yaw: draw.yaw,
            hx,
            hy,
            height,
        };
        let check = (|| {
            if footprint
                .corners()
                .iter()
                .any(|c| hypot(c[0], c[1]) > rules.radius_m)
            {
                return Err(Rejection::OutsideRadius);
            }
            if placed_so_far
                .iter()
                .any(|p| p.footprint.overlaps(&footprint, rules.free_space_margin_m))
            {
                return Err(Rejection::OverlapsObject);
            }
            let ground = fit_ground(
                grid,
                points,
                x,
                y,
                hypot(hx, hy) + rules.support_margin_m,
                rules,
            )?;
            free_space(grid, points, &footprint, &ground, rules)?;
            let pose = Pose {
                x,
                y,
                z: ground.height(x, y),
                yaw: draw.yaw,
                scale,
            };
            place_vertices(&mesh.mesh.vertices, &pose, &mut scratch.placed);
            if scratch
                .placed
                .iter()
                .any(|v| v[0] * v[0] + v[1] * v[1] > r2_max)
            {
                return Err(Rejection::OutsideRadius);
            }
            sample_surface(
                &scratch.placed,
                &mesh.mesh.triangles,
                layer.projection().cell_size(),
                &mut scratch.angles,
                &mut scratch.samples,
            );
            layer.try_add(
                &scratch.samples,
                &scratch.placed,
                &mesh.mesh.triangles,
                points,
                index,
                rules,
            )?;
            Ok((pose, ground))
        })();
        match check {
            Ok((pose, ground)) => return Ok((pose, footprint, ground, attempt)),
            Err(r) => last = r,
        }
    }
    Err((last, rules.attempts))
}
