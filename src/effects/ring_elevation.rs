//! Ring elevation (`RingElevation`): each ring's beam as the sensor saw it, and how far its
//! returns stray from it by range, so that an object point is put on its ring's beam and off
//! it as the scan's returns are.

use super::{kept_evenly, mad_sigma, range_m, MIN_RANGE_M};
use crate::io::Point;
use crate::rings::{median, SensorEstimate};

/// Returns per ring the spread of a ring's elevations is read from (about).
const SPREAD_SAMPLES: usize = 256;

/// How a scan's returns lie on its rings: each ring's beam model, seen from where the sensor
/// was when the sweep's motion explains the rings (el = θ + h / R, `rings::SweepMotion`), from
/// the origin otherwise (`Ring::elevation_at`), and how far the ring's returns stray from it in
/// elevation, ring by ring and range bin by range bin (their signed residuals, 2.5 m out or
/// more, about `SPREAD_SAMPLES` returns a ring evenly over the scan; σ = 1.4826 MAD of a
/// ring's). The paper's range image re-projects an object point at its row's centre, between
/// the rings; with effects it is put on the beam of the ring it is written in, as the sensor
/// would have seen it (`put_on_ring`).
#[derive(Debug, Clone, PartialEq)]
pub struct RingElevation {
    model: RingModel,
    /// Per ring: σ of its returns' elevations about the model, rad.
    pub sigma_rad: Vec<f64>,
    /// Per ring, per range bin (`OFFSET_RANGES_M`): the signed residuals of the ring's sampled
    /// returns at that range, rad, sorted: how far off its beam the ring's returns lie there.
    pub residual_rad: Vec<Vec<Vec<f64>>>,
    /// Per range bin: every ring's sampled residuals there, sorted (at most
    /// `MAX_SPREAD_SAMPLES`, taken evenly), for a (ring, bin) of fewer than
    /// `MIN_CELL_RESIDUALS`; a bin of fewer than `MIN_OFFSET_RETURNS` takes all the bins'.
    pub pooled_residual_rad: Vec<Vec<f64>>,
    /// `scan-objects`: per ring, per range bin (`OFFSET_RANGES_M`), how far the real objects'
    /// returns lie off the model, rad (`on_real_objects`); empty: on the beam.
    pub offset_rad: Vec<Vec<f64>>,
}

/// The range bins the real objects' offsets are read in: lower edges, m.
const OFFSET_RANGES_M: [f64; 11] = [
    2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0,
];
/// A (ring, range bin) of fewer real-object returns takes the range bin's offset over all rings.
const MIN_OFFSET_RETURNS: usize = 30;
/// A range bin's pooled residuals are at most this many, taken evenly.
const MAX_SPREAD_SAMPLES: usize = 1024;
/// A (ring, range bin) of at least this many sampled returns lends their residuals; fewer, and
/// the range bin's over all rings stand in.
const MIN_CELL_RESIDUALS: usize = 16;

fn offset_bin(r: f64) -> usize {
    OFFSET_RANGES_M
        .partition_point(|&e| e <= r)
        .saturating_sub(1)
}

/// The rings' beams, as the moving sensor had them or as the still one has them.
#[derive(Debug, Clone, PartialEq)]
enum RingModel {
    Moving(crate::rings::SweepMotion),
    Still(Vec<crate::rings::Ring>),
}

impl RingElevation {
    /// The rings of `sensor` on the scan's `points`, with the sweep's motion when it explains
    /// them.
    pub fn estimate(points: &[Point], sensor: &SensorEstimate) -> Self {
        Self::with_motion(points, sensor, crate::rings::sweep_motion(points, sensor))
    }

    /// As `estimate`, with the sweep's motion already fitted (`rings::sweep_motion`).
    pub fn with_motion(
        points: &[Point],
        sensor: &SensorEstimate,
        motion: Option<crate::rings::SweepMotion>,
    ) -> Self {
        let model = match motion {
            Some(m) if m.explains_the_rings() => RingModel::Moving(m),
            _ => RingModel::Still(sensor.rings.clone()),
        };
        let mut ring = RingElevation {
            model,
            sigma_rad: Vec::new(),
            residual_rad: Vec::new(),
            pooled_residual_rad: Vec::new(),
            offset_rad: Vec::new(),
        };
        // Each ring's spread from up to about `SPREAD_SAMPLES` of its returns, evenly over the
        // scan (seeing a point from the moving sensor takes a few steps).
        let rings = sensor.rings.len();
        let stride = (points.len() / (SPREAD_SAMPLES * rings).max(1)).max(1);
        let mut residuals: Vec<Vec<f64>> = vec![Vec::new(); rings];
        let bins = OFFSET_RANGES_M.len();
        let mut by_cell: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); bins]; rings];
        for (p, &k) in points.iter().zip(&sensor.ring_of).step_by(stride) {
            if range_m(p) < MIN_RANGE_M {
                continue;
            }
            let (_, r, el, _) = ring.seen(p);
            let d = el - ring.elevation(k as usize, r);
            residuals[k as usize].push(d);
            by_cell[k as usize][offset_bin(r)].push(d);
        }
        ring.sigma_rad = residuals.iter_mut().map(|v| mad_sigma(v)).collect();
        ring.pooled_residual_rad = pooled_by_range(&by_cell);
        for v in by_cell.iter_mut().flatten() {
            v.sort_by(f64::total_cmp);
        }
        ring.residual_rad = by_cell;
        ring
    }

    /// The model fitted on the scan's returns, the ground's mostly, leaves an object's returns
    /// off it: on the real KITTI scans a ring's car, building and pole returns lie 0.005-0.018°
    /// off, one way at one range and the other at another, where the ground at the same ring
    /// and range lies within 0.004°. `scan-objects` reads that offset per ring and range bin on
    /// the real objects of the scan (`object_of`: each point's object, None for the rest): the
    /// median signed residual of their returns 2.5 m out or more; a (ring, bin) of fewer than
    /// `MIN_OFFSET_RETURNS` takes the bin's over all rings, a bin without one is on the beam.
    pub fn on_real_objects(
        mut self,
        points: &[Point],
        sensor: &SensorEstimate,
        object_of: &[Option<u32>],
    ) -> Self {
        let (rings, bins) = (self.sigma_rad.len(), OFFSET_RANGES_M.len());
        let mut by_cell: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); bins]; rings];
        for ((p, &k), o) in points.iter().zip(&sensor.ring_of).zip(object_of) {
            if o.is_none() || range_m(p) < MIN_RANGE_M {
                continue;
            }
            let (_, r, el, _) = self.seen(p);
            by_cell[k as usize][offset_bin(r)].push(el - self.elevation(k as usize, r));
        }
        let by_bin: Vec<f64> = (0..bins)
            .map(|b| {
                let mut all: Vec<f64> = by_cell.iter().flat_map(|c| c[b].iter().copied()).collect();
                if all.len() >= MIN_OFFSET_RETURNS {
                    median(&mut all).unwrap_or(0.0)
                } else {
                    0.0
                }
            })
            .collect();
        self.offset_rad = (by_cell.iter_mut())
            .map(|cells| {
                (cells.iter_mut().zip(&by_bin))
                    .map(|(v, &fallback)| {
                        if v.len() >= MIN_OFFSET_RETURNS {
                            median(v).unwrap_or(fallback)
                        } else {
                            fallback
                        }
                    })
                    .collect()
            })
            .collect();
        self
    }

    /// A point as the sensor saw it: where the sensor was (x, y), its range, elevation and
    /// azimuth from there (rad).
    fn seen(&self, p: &Point) -> ([f64; 2], f64, f64, f64) {
        let q = match &self.model {
            RingModel::Moving(m) => m.seen_from_sensor(p),
            RingModel::Still(_) => *p,
        };
        let o = [(p[0] - q[0]) as f64, (p[1] - q[1]) as f64];
        let (x, y, z) = (q[0] as f64, q[1] as f64, q[2] as f64);
        let d = (x * x + y * y).sqrt();
        let atan2 = crate::math::atan2;
        (o, (d * d + z * z).sqrt(), atan2(z, d), atan2(y, x))
    }

    /// Ring `k`'s beam elevation at range `r` from where the sensor was, rad.
    fn elevation(&self, k: usize, r: f64) -> f64 {
        match &self.model {
            RingModel::Moving(m) => {
                let [theta, h] = m.rings[k];
                theta + h / r
            }
            RingModel::Still(rings) => rings[k].elevation_at(r).to_radians(),
        }
    }

    /// Point `p` moved onto ring `k`'s beam at its range and azimuth as the sensor saw it, off
    /// it as one of the ring's returns at that range lies off it (one draw among the ring's
    /// sampled residuals there, or the range bin's over all rings where the ring has too few);
    /// with the real objects' offsets (`scan-objects`), by their offset there and N(0, σ of the
    /// ring), one draw. (The real objects' own spread about those offsets is narrower: a
    /// (ring, bin) holds a car or two, whose median it tracks; drawn from it, the objects'
    /// median residual was 0.0055° against the real objects' 0.0085° on the real KITTI scans,
    /// where the ring's σ gives 0.0101°.)
    pub fn put_on_ring(&self, p: &Point, k: usize, rng: &mut impl rand::Rng) -> [f32; 3] {
        let (o, r, _, az) = self.seen(p);
        let b = offset_bin(r);
        let sigma = self.sigma_rad.get(k).copied().unwrap_or(0.0);
        let off = match self.offset_rad.get(k) {
            Some(o) => o[b] + crate::math::gaussian(rng, sigma),
            None => {
                let cell = (self.residual_rad.get(k)).map_or(&[][..], |c| c[b].as_slice());
                let from = if cell.len() >= MIN_CELL_RESIDUALS {
                    cell
                } else {
                    (self.pooled_residual_rad.get(b)).map_or(&[][..], |v| v.as_slice())
                };
                match from.len() {
                    0 => 0.0,
                    n => from[rng.random_range(0..n)],
                }
            }
        };
        let el = self.elevation(k, r) + off;
        let ((se, ce), (sa, ca)) = (crate::math::sin_cos(el), crate::math::sin_cos(az));
        [
            (o[0] + r * ce * ca) as f32,
            (o[1] + r * ce * sa) as f32,
            (r * se) as f32,
        ]
    }
}

/// Per range bin, every ring's sampled residuals there, sorted, at most `MAX_SPREAD_SAMPLES` of
/// them taken evenly; a bin of fewer than `MIN_OFFSET_RETURNS` takes all the bins'. A ring's
/// returns do not stray alike at every range: on the real KITTI scans one 5-7.5 m out, the
/// road's, lies 0.003° off its ring (median), one 10-15 m out, among cars and walls, 0.008°;
/// one σ per ring put the range image's objects nearer their rings than the scan's returns at
/// their range.
fn pooled_by_range(by_cell: &[Vec<Vec<f64>>]) -> Vec<Vec<f64>> {
    let bins = OFFSET_RANGES_M.len();
    let by_bin: Vec<Vec<f64>> = (0..bins)
        .map(|b| by_cell.iter().flat_map(|c| c[b].iter().copied()).collect())
        .collect();
    let all: Vec<f64> = by_bin.iter().flatten().copied().collect();
    kept_evenly(by_bin, &all, MIN_OFFSET_RETURNS, MAX_SPREAD_SAMPLES)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::real_object_of;
    use crate::synth::{synthetic_scan, SensorProfile};

    /// A synthetic scan whose returns are each moved off their ring in elevation by N(0, 0.002°)
    /// nearer than 10 m and N(0, 0.008°) farther (the road near the car against the walls
    /// beyond, as on the real KITTI scans): a point put on a ring at 6 m lies off it by the
    /// first, at 20 m by the second (median over the rings within 10 %, nearly every ring
    /// within 0.75-1.33x: a (ring, bin) lends 16 or more sampled residuals).
    #[test]
    fn a_point_put_on_a_ring_strays_as_the_scans_returns_at_its_range_do() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let truth = |r: f64| if r < 10.0 { 0.002f64 } else { 0.008 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for p in &mut points {
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            let (d, r) = (x.hypot(y), (x * x + y * y + z * z).sqrt());
            let el = z.atan2(d) + crate::math::gaussian(&mut rng, truth(r)).to_radians();
            let (c, s) = (el.cos() * r / d, el.sin() * r);
            [p[0], p[1], p[2]] = [(x * c) as f32, (y * c) as f32, s as f32];
        }
        let sensor = crate::rings::estimate(&points).unwrap();
        let on = RingElevation::estimate(&points, &sensor);
        assert!(matches!(on.model, RingModel::Still(_)));
        let mut ratios: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
        for k in 0..sensor.rings.len() {
            for (i, r) in [6.0f64, 20.0].into_iter().enumerate() {
                let el = sensor.rings[k].elevation_at(r).to_radians();
                let p = [(r * el.cos()) as f32, 0.0, (r * el.sin()) as f32, 0.0];
                let mut off: Vec<f64> = (0..2000)
                    .map(|_| {
                        let q = on.put_on_ring(&p, k, &mut rng);
                        let got = (q[2] as f64).atan2((q[0] as f64).hypot(q[1] as f64));
                        (got - el).to_degrees()
                    })
                    .collect();
                ratios[i].push(mad_sigma(&mut off) / truth(r));
            }
        }
        for (r, v) in [6, 20].iter().zip(ratios.iter_mut()) {
            let within = v.iter().filter(|x| (0.75..=1.33).contains(*x)).count();
            let med = median(v).unwrap();
            eprintln!(
                "{r} m: median {med:.3}x the truth, {within} of {} rings within",
                v.len()
            );
            assert!((0.9..=1.1).contains(&med), "{r} m: {med}x");
            assert!(
                within >= 58,
                "{r} m: {within} of 64 rings near the truth: {v:?}"
            );
        }
    }

    /// The synthetic sensor's rings are exact (a laser's elevation is constant, seen from its
    /// offset origin): their returns stray by nothing, and a point between two rings is put on
    /// the beam of the one it is given, at its range and azimuth.
    #[test]
    fn a_point_between_the_rings_is_put_on_its_rings_beam() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (points, _) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let on = RingElevation::estimate(&points, &sensor);
        assert!(
            matches!(on.model, RingModel::Still(_)),
            "the synthetic sensor stands still"
        );
        let mut sigma = on.sigma_rad.clone();
        assert!(median(&mut sigma).unwrap().to_degrees() < 1e-3, "{sigma:?}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for k in [5usize, 40] {
            let (a, b) = (&sensor.rings[k], &sensor.rings[k + 1]);
            // Halfway between ring k and the next, 12 m out at azimuth 30°.
            let el = ((a.elevation_deg + b.elevation_deg) / 2.0).to_radians();
            let (r, az) = (12.0f64, 30f64.to_radians());
            let p = [
                (r * el.cos() * az.cos()) as f32,
                (r * el.cos() * az.sin()) as f32,
                (r * el.sin()) as f32,
                0.0,
            ];
            let q = on.put_on_ring(&p, k, &mut rng);
            let (x, y, z) = (q[0] as f64, q[1] as f64, q[2] as f64);
            let d = (x * x + y * y).sqrt();
            assert!(((d * d + z * z).sqrt() - r).abs() < 1e-4);
            assert!((y.atan2(x) - az).abs() < 1e-5);
            let want = a.elevation_at(r);
            let got = z.atan2(d).to_degrees();
            assert!((got - want).abs() < 2e-3, "ring {k}: {got} for {want}");
            assert!(
                (got - el.to_degrees()).abs() > 0.1,
                "it moved onto the ring"
            );
        }
    }

    /// `scan-objects`: the synthetic sensor's cars lifted 0.01° off their rings read back as
    /// each (ring, range bin)'s offset, and a point put on a ring there lies that far off it;
    /// range bins without cars stay on the beam.
    #[test]
    fn the_real_objects_offset_from_their_rings_is_read_back_and_given() {
        use rand::SeedableRng;
        let profile = SensorProfile::builtin("semantickitti").unwrap();
        let (mut points, labels) = synthetic_scan(&profile, 0, 1).unwrap();
        let sensor = crate::rings::estimate(&points).unwrap();
        let lift = 0.01f64.to_radians();
        let car = |l: u16| l == 10;
        for (p, l) in points.iter_mut().zip(&labels) {
            if car(l.semantic()) {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                let (d, r) = (x.hypot(y), (x * x + y * y + z * z).sqrt());
                let el = z.atan2(d) + lift;
                let (c, s) = (el.cos() * r / d, el.sin() * r);
                [p[0], p[1], p[2]] = [(x * c) as f32, (y * c) as f32, s as f32];
            }
        }
        let object_of = real_object_of(&labels, car);
        let on =
            RingElevation::estimate(&points, &sensor).on_real_objects(&points, &sensor, &object_of);
        let mut with_cars = vec![0usize; OFFSET_RANGES_M.len()];
        for (p, o) in points.iter().zip(&object_of) {
            if o.is_some() && range_m(p) >= MIN_RANGE_M {
                with_cars[offset_bin(range_m(p))] += 1;
            }
        }
        let mut lifted = 0;
        for row in &on.offset_rad {
            for (b, &o) in row.iter().enumerate() {
                if with_cars[b] >= MIN_OFFSET_RETURNS {
                    assert!((o - lift).abs() < 0.001f64.to_radians(), "bin {b}: {o}");
                    lifted += 1;
                } else {
                    assert_eq!(o, 0.0, "bin {b} has no cars");
                }
            }
        }
        assert!(lifted > 0, "the synthetic scan has cars");
        let (k, b) = (
            30usize,
            with_cars
                .iter()
                .position(|&n| n >= MIN_OFFSET_RETURNS)
                .unwrap(),
        );
        let r = OFFSET_RANGES_M[b] + 0.5;
        let el = sensor.rings[k].elevation_at(r).to_radians();
        let p = [(r * el.cos()) as f32, 0.0, (r * el.sin()) as f32, 0.0];
        let q = on.put_on_ring(&p, k, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let got = (q[2] as f64).atan2(q[0] as f64);
        assert!(
            (got - el - lift).abs() < 0.002f64.to_radians(),
            "{got} for {}",
            el + lift
        );
    }
}
