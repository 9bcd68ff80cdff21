//! The object layer of the run's sampling mode: where the placed objects win over the scan.
//! `range-image` (§4) judges that on the H x W range image, from the meshes' dense surface
//! samples; `raycast` on the scan's native grid, one ray per cell and firing (`native`).

use crate::effects::HalfSteps;
use crate::io::Point;
use crate::manifest::PlacementRules;
use crate::rings::SensorEstimate;

use super::beams::{ObjectBeams, PlacedMesh};
use super::firing::FiringSlots;
use super::index::ScanIndex;
use super::native::NativeLayer;
use super::occlude::{ObjectLayer, PlacedSurface};
use super::order::StoredRings;
use super::record::Rejection;
use super::row_firings::fire_rows;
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
    },
    Raycast(&'w mut NativeLayer),
}

impl Layer<'_> {
    /// Whether the objects' points come from the range image (§4), whose cells take the
    /// normal of their nearest surface sample, not of the face a beam hits.
    pub fn is_range_image(&self) -> bool {
        matches!(self, Layer::RangeImage { .. })
    }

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
                ..
            } => {
                let triangles = &object.mesh.mesh.triangles;
                let cell_size = layer.projection().cell_size();
                sample_surface(object.placed, triangles, cell_size, angles, samples);
                let surface = PlacedSurface {
                    samples,
                    placed: object.placed,
                    triangles,
                };
                layer.try_add(&surface, points, index, rules)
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
            Layer::RangeImage { layer, firing, .. } => {
                let (mut removed, mut per_object) = layer.occluded_scan_points(points, index);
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
                        (proj.emitted_point(cell, range), hit)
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
            ..
        } = self
        else {
            return self.object_beams(k, points, removed);
        };
        let cells: Vec<(usize, f64, [f64; 3])> = layer.final_cells(k).collect();
        let fired = fire_rows(layer.projection(), &cells, s, half_steps, radius_m, rng);
        // An object the firings leave fewer points than its cells, and than placement asked
        // of it (§3.4), emits a point per cell.
        if fired.len() < cells.len().min(min_visible) {
            return self.object_beams(k, points, removed);
        }
        // Each return is written in the turn of the ring that fired it (the one nearest its
        // cell), whose beam it is then put on.
        let rings = fired.iter().map(|f| f.ring as u16).collect();
        let (xyz, hits) = fired.into_iter().map(|f| (f.xyz, f.hit)).unzip();
        ObjectBeams {
            xyz,
            hits,
            rings,
            replaces: None,
        }
    }
}
