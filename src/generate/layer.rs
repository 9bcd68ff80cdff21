//! The object layer of the run's sampling mode: where the placed objects win over the scan.
//! `range-image` (§4) judges that on the H x W range image, from the meshes' dense surface
//! samples (with effects, where the sweep's motion explains the rings, in the sensor's view:
//! `sensor_view`); `raycast` on the scan's native grid, one ray per cell and firing (`native`).

use std::collections::HashMap;

use crate::effects::HalfSteps;
use crate::io::Point;
use crate::manifest::PlacementRules;
use crate::rings::{SensorEstimate, SensorPath};

use super::beams::{ObjectBeams, PlacedMesh};
use super::firing::FiringSlots;
use super::index::ScanIndex;
use super::models::PreparedMesh;
use super::native::{ModelFrame, NativeLayer};
use super::occlude::{ObjectLayer, PlacedSurface};
use super::order::StoredRings;
use super::place::Pose;
use super::record::Rejection;
use super::row_firings::{fire_rows, HiddenReturns};
use super::sensor_view::SensorView;
use super::shade::BeamHit;
use super::surface::{sample_surface, SurfaceSample};

/// One scan's object layer, in either mode.
pub enum Layer<'w> {
    RangeImage {
        layer: &'w mut ObjectLayer,
        /// Reused buffers of the surface sampling.
        angles: &'w mut Vec<[f64; 2]>,
        samples: &'w mut Vec<SurfaceSample>,
        /// The scan's own rings, when they could be estimated: where object points are written.
        sensor: Option<&'w SensorEstimate>,
        /// A scan stored firing by firing: objects take the slots of the firings they hide.
        firing: Option<&'w FiringSlots>,
        /// With effects, where the sweep's motion explains the rings: the scan as the sensor
        /// saw it, in which the image is built (`sensor_view`).
        view: Option<&'w SensorView>,
    },
    Raycast(&'w mut NativeLayer),
}

impl Layer<'_> {
    /// Whether the objects' points lie at a model's azimuths (the range image's even columns)
    /// rather than along the scan's own firings (its native grid's real returns, its firing
    /// slots).
    pub fn emits_at_model_azimuths(&self) -> bool {
        matches!(self, Layer::RangeImage { firing: None, .. })
    }

    /// Commit a placed object if enough of it is visible (§3.4); its number, or why not.
    pub fn try_add(
        &mut self,
        object: &PlacedMesh,
        points: &[Point],
        index: &ScanIndex,
        rules: &PlacementRules,
    ) -> Result<usize, Rejection> {
        match self {
            Layer::RangeImage {
                layer,
                angles,
                samples,
                view,
                ..
            } => {
                let triangles = &object.mesh.mesh.triangles;
                let cell_size = layer.projection().cell_size();
                sample_surface(object.placed, triangles, cell_size, angles, samples);
                // In the sensor's view each surface sample is seen from where the sensor was
                // when it fired at it; over an object that is nearly one shift, which leaves
                // its faces' normals as they are.
                if let Some(v) = view {
                    let path = v.path();
                    samples.iter_mut().for_each(|s| s.p = path.seen(s.p));
                }
                let surface = PlacedSurface {
                    samples,
                    placed: object.placed,
                    triangles,
                };
                match view {
                    Some(v) => layer.try_add(&surface, v.points(), *v, rules),
                    None => layer.try_add(&surface, points, index, rules),
                }
            }
            Layer::Raycast(layer) => layer.try_add(object, points, index, rules),
        }
    }

    /// The scan points behind an object, ascending, and how many each object removed.
    pub fn occluded_scan_points(
        &self,
        points: &[Point],
        index: &ScanIndex,
    ) -> (Vec<u32>, Vec<usize>) {
        match self {
            Layer::RangeImage {
                layer,
                firing,
                view,
                ..
            } => {
                let (mut removed, mut per_object) = match view {
                    Some(v) => layer.occluded_scan_points(v.points(), *v),
                    None => layer.occluded_scan_points(points, index),
                };
                if let Some(f) = firing {
                    f.add_hidden(layer, &mut removed, &mut per_object);
                }
                (removed, per_object)
            }
            Layer::Raycast(layer) => layer.occluded_scan_points(index, points),
        }
    }

    /// The base scan's rings as its file stores them, if known.
    pub fn stored_rings(&self) -> Option<StoredRings<'_>> {
        match self {
            Layer::RangeImage { sensor, .. } => sensor.map(|s| StoredRings {
                ring_of: &s.ring_of,
                source: s.source,
            }),
            Layer::Raycast(layer) => Some(layer.stored_rings()),
        }
    }

    /// The points object `k` emits, as written, with what shading and the order stage need
    /// of each; `removed` is what `occluded_scan_points` found hidden.
    pub fn object_beams(&self, k: usize, points: &[Point], removed: &[u32]) -> ObjectBeams {
        match self {
            Layer::RangeImage {
                layer,
                firing: Some(f),
                ..
            } => f.object_beams(layer, points, removed, k),
            Layer::RangeImage { layer, sensor, .. } => {
                let proj = layer.projection();
                // Every final cell emits its point: the layer let no cell past the radius
                // take part.
                let (xyz, hits): (Vec<[f32; 3]>, Vec<BeamHit>) = layer
                    .final_cells(k)
                    .map(|(cell, range, normal)| {
                        let p = proj.reproject(cell, range);
                        let hit = BeamHit {
                            direction: [p[0] / range, p[1] / range, p[2] / range],
                            range,
                            normal,
                        };
                        (layer.emitted_point(cell, range), hit)
                    })
                    .unzip();
                // The range image's rows are not the scan's rings: each point's ring is the
                // one whose beam model lies nearest it (unused without rings).
                let rings = match sensor {
                    Some(s) => (xyz.iter())
                        .map(|p| s.nearest_ring(&[p[0], p[1], p[2], 0.0]) as u16)
                        .collect(),
                    None => vec![0; xyz.len()],
                };
                ObjectBeams {
                    xyz,
                    hits,
                    rings,
                    replaces: None,
                    on_scan_firings: Vec::new(),
                }
            }
            Layer::Raycast(layer) => layer.object_beams(k),
        }
    }

    /// As `object_beams`, with the scan's firings (`--sensor-effects`): the range image's
    /// object rows fired along their rings at the scan's native step and half steps
    /// (`row_firings`), one draw a row and one a firing; the layers that already emit along
    /// the scan's own firings emit as `object_beams` does.
    pub fn object_beams_fired(
        &self,
        k: usize,
        points: &[Point],
        removed: &[u32],
        half_steps: &HalfSteps,
        (radius_m, min_visible): (f64, usize),
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> ObjectBeams {
        let Layer::RangeImage {
            layer,
            sensor: Some(s),
            firing: None,
            view,
            ..
        } = self
        else {
            return self.object_beams(k, points, removed);
        };
        // The image's cells are the sensor's view's, where it has one.
        let seen = view.map_or(points, |v| v.points());
        let cells: Vec<(usize, f64, [f64; 3])> = layer.final_cells(k).collect();
        let proj = layer.projection();
        // The real returns each of the object's cells hides (`removed` holds every object's; a
        // cell is one object's): their rings, and where each ring fired at them.
        let mut hidden = HiddenReturns {
            rings_of_cell: cells.iter().map(|&(c, _, _)| (c, Vec::new())).collect(),
            columns_of_ring: HashMap::new(),
        };
        for &i in removed {
            let q = &seen[i as usize];
            let (c, _) = proj.cell_of_point(q);
            if let Some(rings) = hidden.rings_of_cell.get_mut(&c) {
                let ring = s.ring_of[i as usize] as usize;
                if !rings.contains(&ring) {
                    rings.push(ring);
                }
                let column = proj.column(q[0] as f64, q[1] as f64);
                hidden.columns_of_ring.entry(ring).or_default().push(column);
            }
        }
        hidden.rings_of_cell.retain(|_, rings| !rings.is_empty());
        let image = (proj, layer.path());
        let fired = fire_rows(image, &cells, &hidden, s, half_steps, radius_m, rng);
        // An object the firings leave fewer points than its cells, and than placement asked
        // of it (§3.4), emits a point per cell.
        if fired.len() < cells.len().min(min_visible) {
            return self.object_beams(k, points, removed);
        }
        // Each return is written in the turn of the ring that fired it (the one nearest its
        // cell), whose beam it is then put on.
        let rings = fired.iter().map(|f| f.ring as u16).collect();
        let on_scan_firings = fired.iter().map(|f| f.at_hidden_return).collect();
        let (xyz, hits) = fired.into_iter().map(|f| (f.xyz, f.hit)).unzip();
        ObjectBeams {
            xyz,
            hits,
            rings,
            replaces: None,
            on_scan_firings,
        }
    }

    /// With effects, the returns of a range image take the normal of the face their beam hits
    /// on the model (`shade_by_the_face_hit`); the raycast layers' already do.
    pub fn shade_by_the_faces_hit(
        &self,
        beams: &mut ObjectBeams,
        mesh: &PreparedMesh,
        pose: &Pose,
    ) {
        if let Layer::RangeImage { layer, .. } = self {
            shade_by_the_face_hit(beams, mesh, pose, layer.path());
        }
    }
}

/// With effects, each range-image return is shaded by the face its beam hits (the ray from
/// the sensor through it, cast on the model), where the paper's cell takes the face of its
/// nearest surface sample: at an edge the nearest sample lies on either face alike, whatever
/// share of the cell each covers, so cells took a grazing face's normal far more often than
/// beams meet one (on the 30 real KITTI scans 13.8 % of the range image's object points had
/// |cos| < 0.2 against 5.6 % in `raycast-moving`; 9.2 % shaded so). Its position stays on the
/// cell's plane. A beam that misses the model (past its silhouette: 16 % of them there) takes
/// the face of the beam of its object nearest it in direction that hits (the first of them on
/// a tie): its cell's face, a silhouette's, is as often one the sensor sees edge-on. Without a
/// beam that hits, the cells' faces stay.
fn shade_by_the_face_hit(
    beams: &mut ObjectBeams,
    mesh: &PreparedMesh,
    pose: &Pose,
    path: Option<SensorPath>,
) {
    let Some(mesh) = mesh.ray_mesh() else {
        return;
    };
    let frame = ModelFrame::new(pose);
    // A beam of the sensor's view is cast from where the sensor was when it fired along it.
    let from = |d: [f64; 3]| path.map_or([0.0; 3], |p| p.sensor_at(d));
    let faces: Vec<Option<[f64; 3]>> = (beams.hits.iter())
        .map(|h| {
            frame
                .cast(mesh, from(h.direction), h.direction)
                .map(|(_, n)| n)
        })
        .collect();
    let hitting: Vec<([f64; 3], [f64; 3])> = (beams.hits.iter().zip(&faces))
        .filter_map(|(h, f)| f.map(|n| (h.direction, n)))
        .collect();
    for (hit, face) in beams.hits.iter_mut().zip(&faces) {
        match face {
            Some(n) => hit.normal = *n,
            None => {
                if let Some(n) = face_of_the_nearest_beam(&hitting, hit.direction) {
                    hit.normal = n;
                }
            }
        }
    }
}

/// The face of the beam among `hitting` (direction, face) whose direction is nearest `d` (the
/// largest dot product; the first on a tie), None if there is none.
fn face_of_the_nearest_beam(hitting: &[([f64; 3], [f64; 3])], d: [f64; 3]) -> Option<[f64; 3]> {
    let dot = |u: [f64; 3]| u[0] * d[0] + u[1] * d[1] + u[2] * d[2];
    let mut best: Option<(f64, [f64; 3])> = None;
    for &(u, n) in hitting {
        let c = dot(u);
        if best.is_none_or(|(b, _)| c > b) {
            best = Some((c, n));
        }
    }
    best.map(|(_, n)| n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(p: [f64; 3]) -> [f64; 3] {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        p.map(|x| x / l)
    }

    /// A cube 1 m a side, 10 m ahead: a beam at its front face is shaded by that face, though
    /// its cell held a side face's normal (as the nearest sample at an edge may be); a beam
    /// past its silhouette keeps the cell's.
    #[test]
    fn range_image_returns_are_shaded_by_the_face_their_beam_hits() {
        let dir = tempfile::tempdir().unwrap();
        let off = dir.path().join("cube.off");
        let corners: String = (0..8)
            .map(|i| format!("{} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1))
            .collect();
        let faces = "4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n";
        std::fs::write(&off, format!("OFF\n8 6 0\n{corners}{faces}")).unwrap();
        let mesh = crate::generate::models::prepare(&off, dir.path()).unwrap();
        let pose = Pose {
            x: 10.0,
            y: 0.0,
            z: -1.0,
            yaw: 0.0,
            scale: 1.0,
        };
        let side = [0.0, 1.0, 0.0];
        let beam = |at: [f64; 3]| BeamHit {
            direction: unit(at),
            range: 9.5,
            normal: side,
        };
        let mut beams = ObjectBeams {
            xyz: vec![[9.5, 0.1, -0.4], [9.5, 3.0, -0.5]],
            hits: vec![beam([9.5, 0.1, -0.4]), beam([9.5, 3.0, -0.5])],
            rings: vec![0, 0],
            replaces: None,
            on_scan_firings: Vec::new(),
        };
        // Alone, a beam that misses keeps its cell's face.
        let mut alone = ObjectBeams {
            xyz: vec![beams.xyz[1]],
            hits: vec![beams.hits[1]],
            rings: vec![0],
            replaces: None,
            on_scan_firings: Vec::new(),
        };
        shade_by_the_face_hit(&mut alone, &mesh, &pose, None);
        assert_eq!(alone.hits[0].normal, side, "no beam hits: the cell's face");
        shade_by_the_face_hit(&mut beams, &mesh, &pose, None);
        let n = beams.hits[0].normal;
        assert!(n[0].abs() > 0.999 && n[1].abs() < 1e-3, "front face: {n:?}");
        assert_eq!(
            beams.hits[1].normal, n,
            "a beam that misses takes the face of the beam nearest it that hits"
        );
    }

    /// A miss takes the face of the hitting beam nearest it in direction, the first on a tie.
    #[test]
    fn a_miss_takes_the_face_of_the_nearest_beam_that_hits() {
        let (a, b, c) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let hitting = [
            (unit([10.0, 1.0, 0.0]), a),
            (unit([10.0, -0.5, 0.0]), b),
            (unit([10.0, 0.5, 0.0]), c),
        ];
        let near = |d| face_of_the_nearest_beam(&hitting, unit(d));
        assert_eq!(near([10.0, 0.9, 0.0]), Some(a));
        assert_eq!(near([10.0, -2.0, 0.0]), Some(b));
        assert_eq!(near([10.0, 0.6, 0.1]), Some(c));
        // Halfway between b and c: equally near both, the first listed.
        assert_eq!(near([10.0, 0.0, 0.0]), Some(b));
        assert_eq!(face_of_the_nearest_beam(&[], unit([1.0, 0.0, 0.0])), None);
    }
}
