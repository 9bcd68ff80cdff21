//! The scan as the sensor saw it (`range-image --sensor-effects`, where the sweep's motion
//! explains the rings): each return seen from where the sensor was when it fired at it
//! (`rings::SensorPath`). A motion-compensated scan puts every firing in one frame; judged
//! there, from the frame's origin, an object hides the returns behind it as seen from a place
//! the sensor never was, so its edges cut the scan's rings where no firing would: seen from
//! the sensor, an object's edge lay under a step from the scan's next return (median 0.53
//! and 0.69 steps on the README's 240 KITTI scans, where real depth edges read 1.05-1.07).
//! The range image of this mode is built in this view instead, so the image's rays are the
//! sensor's, and its objects' points are put back in the scan's frame as they are written.

use crate::io::Point;
use crate::rings::SensorPath;

use super::azimuth::{azimuth_bucket, AZIMUTH_BUCKETS};
use super::grid::Buckets;
use super::index::ScanIndex;

/// Scan points by azimuth bucket, as the z-buffer looks them up (`ObjectLayer`): the scan's
/// own index, or its view from the sensor.
pub trait PointsBySector {
    /// Every point in the marked azimuth buckets, each once.
    fn each_in(&self, marked: &[bool; AZIMUTH_BUCKETS], f: &mut dyn FnMut(usize));
}

impl PointsBySector for ScanIndex {
    fn each_in(&self, marked: &[bool; AZIMUTH_BUCKETS], f: &mut dyn FnMut(usize)) {
        self.points_in(marked, f)
    }
}

/// The scan's points seen from the sensor, in the scan's point order, with the sensor's path,
/// rebuilt per scan into the same memory.
#[derive(Default)]
pub struct SensorView {
    path: Option<SensorPath>,
    points: Vec<Point>,
    by_bucket: Buckets,
}

impl SensorView {
    /// See `points` from the sensor along `path`.
    pub fn rebuild(&mut self, points: &[Point], path: SensorPath) {
        self.path = Some(path);
        self.points.clear();
        self.points.extend(points.iter().map(|p| {
            let q = path.seen([p[0] as f64, p[1] as f64, p[2] as f64]);
            [q[0] as f32, q[1] as f32, q[2] as f32, p[3]]
        }));
        self.by_bucket.reset(AZIMUTH_BUCKETS);
        for q in &self.points {
            self.by_bucket
                .count(azimuth_bucket(q[0] as f64, q[1] as f64) as u32);
        }
        self.by_bucket.offsets();
        for (i, q) in self.points.iter().enumerate().rev() {
            let b = azimuth_bucket(q[0] as f64, q[1] as f64) as u32;
            self.by_bucket.place(b, i as u32);
        }
        self.by_bucket.finish();
    }

    /// The scan's points as the sensor saw them, index for index.
    pub fn points(&self) -> &[Point] {
        &self.points
    }

    /// The sensor's path the view was built along.
    pub fn path(&self) -> SensorPath {
        self.path.expect("a view is rebuilt before it is read")
    }
}

impl PointsBySector for SensorView {
    fn each_in(&self, marked: &[bool; AZIMUTH_BUCKETS], f: &mut dyn FnMut(usize)) {
        for (b, _) in marked.iter().enumerate().filter(|(_, &m)| m) {
            for &i in self.by_bucket.of(b) {
                f(i as usize);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every point of a marked bucket is visited once, by the bucket of its azimuth seen from
    /// the sensor, and the view keeps the scan's point order and intensities.
    #[test]
    fn the_view_finds_each_point_by_its_azimuth_from_the_sensor() {
        let motion = crate::rings::SweepMotion {
            cut_deg: -180.0,
            start_m: [0.4, 0.0],
            per_turn_m: [-0.8, 0.0],
            residual_deg: 0.0,
            static_residual_deg: 1.0,
            rings: vec![[0.0, 0.0]],
        };
        let points: Vec<Point> = (0..3600)
            .map(|k| {
                let a = (k as f64 * 0.1).to_radians();
                let r = 2.0 + (k % 7) as f64 * 3.0;
                [(r * a.cos()) as f32, (r * a.sin()) as f32, -1.0, k as f32]
            })
            .collect();
        let mut view = SensorView::default();
        view.rebuild(&points, motion.path());
        for (p, q) in points.iter().zip(view.points()) {
            assert_eq!(p[3], q[3]);
            assert_eq!(*q, motion.seen_from_sensor(p));
        }
        let mut marked = [false; AZIMUTH_BUCKETS];
        marked[100..140].iter_mut().for_each(|m| *m = true);
        let mut seen = vec![0; points.len()];
        view.each_in(&marked, &mut |i| seen[i] += 1);
        for (i, q) in view.points().iter().enumerate() {
            let b = azimuth_bucket(q[0] as f64, q[1] as f64);
            assert_eq!(seen[i], marked[b] as i32, "point {i}");
        }
        // Seen from the sensor, near points moved buckets: the view is not the scan's own.
        let moved = (points.iter().zip(view.points()))
            .filter(|(p, q)| {
                azimuth_bucket(p[0] as f64, p[1] as f64) != azimuth_bucket(q[0] as f64, q[1] as f64)
            })
            .count();
        assert!(moved > 100, "{moved}");
    }
}
