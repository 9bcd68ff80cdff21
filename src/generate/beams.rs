//! What the object layers hand on: a placed mesh as the layers see it, and the points one
//! object emits with what shading and the order stage need of each. A leaf module, so the
//! layers (`layer`, `native`, `firing`) share these types without importing one another.

use super::models::PreparedMesh;
use super::place::Pose;
use super::shade::BeamHit;

/// A placed object as either layer sees it: its placed vertices and triangles (the surface
/// samples, the sectors and cells that can reach it) and the mesh with its pose (the rays).
#[derive(Clone, Copy)]
pub struct PlacedMesh<'a> {
    pub placed: &'a [[f64; 3]],
    pub mesh: &'a PreparedMesh,
    pub pose: &'a Pose,
}

/// The points one object emits, in the layer's cell order.
pub struct ObjectBeams {
    pub xyz: Vec<[f32; 3]>,
    /// What shading needs of each point.
    pub hits: Vec<BeamHit>,
    /// Each point's ring, in the numbering of the layer's stored rings (`Layer::stored_rings`).
    pub rings: Vec<u16>,
    /// In a firing-order scan, the base point whose slot each point takes.
    pub replaces: Option<Vec<u32>>,
    /// Per point, whether it lies on one of the scan's own firings (a return it hides), so its
    /// azimuth is the sensor's and no model's; empty where none does.
    pub on_scan_firings: Vec<bool>,
}
