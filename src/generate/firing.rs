//! A scan stored firing by firing (nuScenes) sampled through the range image (§4, §6).
//!
//! The range image decides what an object hides: the cells it wins. But its W = 2048 columns
//! are not the sweep's firings (about 1080 a turn for nuScenes's HDL-32E at 20 Hz): a point per
//! won cell would put about two object points where the laser fired once, and points between
//! the firings break the sweep's period, which is how its rings are read back. So here every
//! firing slot whose beam falls in an object's cell returns from the object instead, along its
//! own beam, at the cell's depth: a real return there (behind the object) is removed and
//! replaced, a no-return slot (at the origin) is taken. The sweep keeps its length, period and
//! every other byte, an object point lies exactly on a beam of the sensor, and the object's
//! visibility (`ObjectLayer::try_add` with `count_returns`) counts the firings it hides.

use crate::io::Point;
use crate::math::{atan2, sin_cos};
use crate::rings::{RingSource, SensorEstimate, SweepMotion};

use super::beams::ObjectBeams;
use super::occlude::ObjectLayer;
use super::shade::BeamHit;

/// A point nuScenes keeps for a beam without a return: at the origin.
pub(crate) fn is_no_return(p: &Point) -> bool {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    x * x + y * y + z * z < 1e-4
}

/// Where a firing-order sweep's no-return slot `i` (of `period` slots a firing) would have
/// been: the azimuth (radians) of the same laser's nearest return in the firings before or
/// after it, up to 4 firings away.
pub(crate) fn no_return_azimuth(points: &[Point], period: usize, i: usize) -> Option<f64> {
    (1..=4).find_map(|k| {
        [i.checked_sub(k * period), Some(i + k * period)]
            .into_iter()
            .flatten()
            .filter(|&j| j < points.len())
            .find(|&j| !is_no_return(&points[j]))
            .map(|j| atan2(points[j][1] as f64, points[j][0] as f64))
    })
}

/// The firing slots of a sweep: which are no-return slots, and where their beams point.
pub struct FiringSlots {
    /// No-return slots, ascending, with the unit direction of their laser's beam (its θ) at
    /// their firing's azimuth (the laser's returns of the firings around it).
    no_returns: Vec<(u32, [f64; 3])>,
    /// The laser of each slot's beam: its elevation model, by slot index.
    ring_of: Vec<u16>,
    rings: Vec<crate::rings::Ring>,
    /// Where the sensor was at each firing, when the sweep's motion explains its rings: a
    /// firing's beam left from there.
    motion: Option<SweepMotion>,
    /// Emitted points stay within this horizontal radius.
    radius_m: f64,
}

impl FiringSlots {
    /// The slots of a scan whose rings come from its firing order; None for any other scan.
    pub fn of(sensor: &SensorEstimate, points: &[Point], radius_m: f64) -> Option<Self> {
        if sensor.source != RingSource::FiringOrder {
            return None;
        }
        let period = sensor.rings.len();
        if period == 0 || !points.len().is_multiple_of(period) {
            return None;
        }
        let no_returns = (0..points.len())
            .filter(|&i| is_no_return(&points[i]))
            .filter_map(|i| {
                let az = no_return_azimuth(points, period, i)?;
                let theta = sensor.rings[sensor.ring_of[i] as usize]
                    .elevation_deg
                    .to_radians();
                Some((i as u32, direction(theta, az)))
            })
            .collect();
        // With the motion, the lasers' models as seen from where the sensor was (as the
        // raycast-moving mode has them).
        let motion =
            crate::rings::sweep_motion(points, sensor).filter(SweepMotion::explains_the_rings);
        let rings = match &motion {
            Some(m) => {
                let seen: Vec<Point> = points.iter().map(|p| m.seen_from_sensor(p)).collect();
                crate::rings::estimate_on_rings(&seen, sensor.ring_of.clone(), sensor.source)
                    .ok()?
                    .rings
            }
            None => sensor.rings.clone(),
        };
        Some(FiringSlots {
            no_returns,
            ring_of: sensor.ring_of.clone(),
            rings,
            motion,
            radius_m,
        })
    }

    /// The no-return slots objects hide: they now return from the object. Added to `removed`
    /// (kept ascending) and counted per object.
    pub fn add_hidden(
        &self,
        layer: &ObjectLayer,
        removed: &mut Vec<u32>,
        per_object: &mut [usize],
    ) {
        for &(i, d) in &self.no_returns {
            if let Some((k, _, _)) = layer.hider(d[0], d[1], d[2]) {
                removed.push(i);
                per_object[k] += 1;
            }
        }
        removed.sort_unstable();
    }

    /// Object `k`'s points: one per slot it hides (`removed`, from `add_hidden`), along the
    /// slot's beam at the depth of the cell it falls in, in slot order.
    pub fn object_beams(
        &self,
        layer: &ObjectLayer,
        points: &[Point],
        removed: &[u32],
        k: usize,
    ) -> ObjectBeams {
        let mut out = ObjectBeams {
            xyz: Vec::new(),
            hits: Vec::new(),
            rings: Vec::new(),
            replaces: Some(Vec::new()),
            on_scan_firings: Vec::new(),
        };
        for &i in removed {
            let p = &points[i as usize];
            let ring = &self.rings[self.ring_of[i as usize] as usize];
            // The slot's beam leaves its laser, h above where the sensor was when it fired (§4,
            // as the raycast modes): through its return, or at its laser's θ for a no-return
            // slot.
            let (beam, hidden, laser) = if is_no_return(p) {
                let Ok(at) = self.no_returns.binary_search_by_key(&i, |s| s.0) else {
                    continue;
                };
                let d = self.no_returns[at].1;
                let Some(hidden) = layer.hider(d[0], d[1], d[2]) else {
                    continue;
                };
                (d, hidden, self.laser_at(atan2(d[1], d[0]), ring))
            } else {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                let Some(hidden) = layer.hider(x, y, z) else {
                    continue;
                };
                // Where the sensor was when this firing returned from p.
                let laser = match &self.motion {
                    Some(m) => {
                        let seen = m.seen_from_sensor(p);
                        [
                            x - seen[0] as f64,
                            y - seen[1] as f64,
                            ring.vertical_offset_m,
                        ]
                    }
                    None => [0.0, 0.0, ring.vertical_offset_m],
                };
                let (dx, dy, dz) = (x - laser[0], y - laser[1], z - laser[2]);
                let r = (dx * dx + dy * dy + dz * dz).sqrt();
                ([dx / r, dy / r, dz / r], hidden, laser)
            };
            let (owner, depth, normal) = hidden;
            if owner != k {
                continue;
            }
            // Along the beam to the cell's depth (its range from the origin); the depth along a
            // beam a little off the cell's centre may lie a few mm past the radius the object
            // stands within: held to it.
            let horizontal = beam[0].hypot(beam[1]);
            let mut q = along_to_range(laser, beam, depth);
            let reach = q[0].hypot(q[1]);
            if reach > self.radius_m - 1e-4 {
                let t = (self.radius_m - 1e-4 - laser[0].hypot(laser[1])) / horizontal;
                q = [0, 1, 2].map(|a| laser[a] + beam[a] * t);
            }
            out.xyz.push([q[0] as f32, q[1] as f32, q[2] as f32]);
            let range = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            out.hits.push(BeamHit {
                direction: [q[0] / range, q[1] / range, q[2] / range],
                range,
                normal,
            });
            out.rings.push(self.ring_of[i as usize]);
            out.replaces.as_mut().expect("made above").push(i);
        }
        out
    }
}

impl FiringSlots {
    /// Where the laser of `ring` was when it fired at `azimuth` (radians), for a slot with no
    /// return to tell.
    fn laser_at(&self, azimuth: f64, ring: &crate::rings::Ring) -> [f64; 3] {
        let o = self
            .motion
            .as_ref()
            .map_or([0.0; 2], |m| m.position_at(azimuth));
        [o[0], o[1], ring.vertical_offset_m]
    }
}

/// The point on the unit beam `d` from `from` at range `r` from the origin: from + t d with
/// |from + t d| = r.
fn along_to_range(from: [f64; 3], d: [f64; 3], r: f64) -> [f64; 3] {
    let b = from[0] * d[0] + from[1] * d[1] + from[2] * d[2];
    let f2 = from[0] * from[0] + from[1] * from[1] + from[2] * from[2];
    let t = -b + (b * b - f2 + r * r).max(0.0).sqrt();
    [0, 1, 2].map(|a| from[a] + d[a] * t)
}

/// The unit vector at elevation `el` and azimuth `az` (radians).
fn direction(el: f64, az: f64) -> [f64; 3] {
    let (se, ce) = sin_cos(el);
    let (sa, ca) = sin_cos(az);
    [ce * ca, ce * sa, se]
}
