//! The ring estimator (`lidar_ood::rings`) against known truth: synthetic sensors with
//! realistic calibrations (non-uniform elevations, vertical offsets in blocks, azimuth offsets),
//! and the real scans' own ring structure.

mod common;

use lidar_ood::rings::{estimate, estimate_scan, estimate_with, RingSource, TagGrid};
use lidar_ood::synth::{synthetic_scan, synthetic_scan_grid, SensorProfile};

/// The real nuScenes sweep of `../shared` (x, y, z, intensity, ring per point).
fn real_nuscenes_sweep(real: &std::path::Path) -> Vec<[f32; 5]> {
    let sweep = std::fs::read_dir(real.join("nuscenes/samples/LIDAR_TOP"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".pcd.bin"))
        .expect("a sweep");
    lidar_ood::io::read_nuscenes_sweep(&sweep).unwrap()
}

/// The built-in synthetic sensors and their beams.
const SENSORS: [(&str, usize); 3] = [
    ("semantickitti", 64),
    ("semanticposs", 40),
    ("nuscenes", 32),
];

/// θ within 0.02°, h within 2 cm, every ring found, for the 64-, 40- and 32-beam sensors.
#[test]
fn rings_of_synthetic_scans_match_their_lasers() {
    for (sensor, beams) in SENSORS {
        let profile = SensorProfile::builtin(sensor).unwrap();
        let lasers = profile.lasers();
        assert_eq!(lasers.len(), beams);
        // The calibration is realistic: offsets present, elevations off the nominal table.
        assert!(
            lasers.iter().all(|l| l.vertical_offset_m > 0.01),
            "{sensor}"
        );
        for index in 0..2 {
            let (points, _) = synthetic_scan(&profile, 3, index).unwrap();
            let est = estimate(&points).unwrap();
            assert_eq!(est.source, RingSource::PointOrder, "{sensor}");
            assert_eq!(est.rings.len(), beams, "{sensor} scan {index}");
            let (mut worst_theta, mut worst_h) = (0.0f64, 0.0f64);
            for (ring, laser) in est.rings.iter().zip(&lasers) {
                worst_theta = worst_theta.max((ring.elevation_deg - laser.elevation_deg).abs());
                worst_h = worst_h.max((ring.vertical_offset_m - laser.vertical_offset_m).abs());
                let step = 360.0 / profile.azimuth_steps as f64;
                assert!(
                    (ring.azimuth_step_deg - step).abs() < 1e-3 * step,
                    "{sensor}: step {}",
                    ring.azimuth_step_deg
                );
            }
            eprintln!("{sensor} scan {index}: worst θ {worst_theta:.4}°, worst h {worst_h:.4} m");
            assert!(
                worst_theta <= 0.02,
                "{sensor} scan {index}: θ off by {worst_theta}°"
            );
            assert!(
                worst_h <= 0.02,
                "{sensor} scan {index}: h off by {worst_h} m"
            );
        }
    }
}

/// Ring k of the estimate has laser k's elevation, to 0.02°.
fn assert_each_ring_on_its_laser(est: &lidar_ood::rings::SensorEstimate, profile: &SensorProfile) {
    for (k, (ring, laser)) in est.rings.iter().zip(profile.lasers()).enumerate() {
        assert!(
            (ring.elevation_deg - laser.elevation_deg).abs() <= 0.02,
            "ring {k}: θ {} against {}",
            ring.elevation_deg,
            laser.elevation_deg
        );
    }
}

/// Two adjacent lasers a tenth of a degree apart with different offsets can swap the medians of
/// their turns (synthetic KITTI, seed 0, scan 118, found by the benchmark's 500 scans): the rings
/// are still found, each on its own laser.
#[test]
fn rings_whose_medians_swap_are_still_found() {
    let profile = SensorProfile::builtin("semantickitti").unwrap();
    let (points, _) = synthetic_scan(&profile, 0, 118).unwrap();
    let est = estimate(&points).unwrap();
    assert_eq!(est.rings.len(), 64);
    assert_each_ring_on_its_laser(&est, &profile);
}

/// An upper ring that sees only what stands in front (synthetic nuScenes, seed 11, scan 0: its
/// top rings return 250-340 points, all ahead) ends its turn without crossing straight ahead
/// again; its turn still ends where the next ring's starts, and every laser gets its own ring
/// (the rule of a wrap through 0° alone merged the top three).
#[test]
fn a_sparse_ring_ends_where_the_next_begins() {
    let profile = SensorProfile::builtin("nuscenes").unwrap();
    let (points, _) = synthetic_scan(&profile, 11, 0).unwrap();
    let est = estimate(&points).unwrap();
    assert_eq!(est.source, RingSource::PointOrder);
    assert_eq!(est.rings.len(), 32);
    assert!(
        est.rings[0].points < 400,
        "a sparse top ring: {:?}",
        est.rings[0]
    );
    assert_each_ring_on_its_laser(&est, &profile);
}

/// SemanticPOSS's tag grid gives each point's row (its loaders do `proj[tags] = points`). With
/// its rows stored from the back (as a range image is), the point order would split every row
/// in two at straight ahead; the grid still gives each laser its own ring.
#[test]
fn rings_of_a_poss_scan_come_from_its_tag_grid() {
    let profile = SensorProfile::builtin("semanticposs").unwrap();
    let lasers = profile.lasers();
    let (points, _, tag) = synthetic_scan_grid(&profile, 3, 0).unwrap();
    let steps = profile.azimuth_steps;
    assert_eq!(tag.len(), 40 * 1800);
    assert_eq!(tag.iter().filter(|&&t| t == 1).count(), points.len());
    // The same scan with every row starting at the back: the tag's columns turned by half.
    let mut cells: Vec<usize> = (0..tag.len()).filter(|&c| tag[c] == 1).collect();
    let turned = |c: usize| (c / steps) * steps + (c % steps + steps / 2) % steps;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by_key(|&i| turned(cells[i]));
    let back_first: Vec<_> = order.iter().map(|&i| points[i]).collect();
    let mut back_tag = vec![0u8; tag.len()];
    for c in cells.iter_mut() {
        back_tag[turned(*c)] = 1;
    }
    for (pts, t) in [(&points, &tag), (&back_first, &back_tag)] {
        let grid = TagGrid { cells: t, rows: 40 };
        let est = estimate_with(pts, Some(grid)).unwrap();
        assert_eq!(est.source, RingSource::TagGrid);
        assert_eq!(est.rings.len(), 40);
        for (k, (ring, laser)) in est.rings.iter().zip(&lasers).enumerate() {
            assert!(
                (ring.elevation_deg - laser.elevation_deg).abs() <= 0.02
                    && (ring.vertical_offset_m - laser.vertical_offset_m).abs() <= 0.02,
                "ring {k}: {ring:?} against {laser:?}"
            );
        }
    }
    // Without the grid, the back-first order is cut at straight ahead: not the lasers.
    let by_order = estimate(&back_first);
    assert!(
        by_order.as_ref().map_or(true, |e| e.rings.len() != 40
            || e.rings
                .iter()
                .zip(&lasers)
                .any(|(r, l)| (r.elevation_deg - l.elevation_deg).abs() > 0.02)),
        "{by_order:?}"
    );
    // A grid that does not describe the scan is refused.
    let short = TagGrid {
        cells: &tag[..tag.len() - 1800],
        rows: 40,
    };
    let e = estimate_with(&points, Some(short)).unwrap_err().to_string();
    assert!(e.contains("the tag grid marks"), "{e}");
}

/// A fixed pseudo-random permutation of `n` (a stride permutation would keep a period of the
/// firing order).
fn permutation(n: usize) -> Vec<usize> {
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(n as u64));
    order
}

fn shuffled<T: Copy>(v: &[T]) -> Vec<T> {
    permutation(v.len()).into_iter().map(|i| v[i]).collect()
}

/// Of the points at least 2.5 m away, the share whose ring in `mixed` is the ring `ordered`
/// gives the same point (`mixed` is `shuffled(points)`).
fn same_ring_share(points: &[lidar_ood::io::Point], ordered: &[u16], mixed: &[u16]) -> f64 {
    let order = permutation(points.len());
    let far: Vec<usize> = (0..points.len())
        .filter(|&i| {
            let p = points[order[i]];
            (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() >= 2.5
        })
        .collect();
    let same = far
        .iter()
        .filter(|&&i| mixed[i] == ordered[order[i]])
        .count();
    same as f64 / far.len() as f64
}

/// Points in no known order (neither ring by ring nor firing by firing, no tag grid): the rings
/// come from clustering the elevations, and they are the lasers' own: θ within 0.02°, h within
/// 2 cm, the azimuth step, and every point beyond 2.5 m on the ring the stored order gives it.
#[test]
fn rings_of_a_scan_in_no_known_order_come_from_its_elevations() {
    for (sensor, beams) in SENSORS {
        let profile = SensorProfile::builtin(sensor).unwrap();
        let lasers = profile.lasers();
        // Scans 0 and 1 of seed 3, and for KITTI's 64 rings the three of 540 where a ring was
        // fitted between two before the fine peak (3/9) and uncrossing (3/24, 0/32) were added.
        let mut scans = vec![(3, 0), (3, 1)];
        if beams == 64 {
            scans.extend([(3, 9), (3, 24), (0, 32)]);
        }
        for (seed, index) in scans {
            let (points, _) = synthetic_scan(&profile, seed, index).unwrap();
            let ordered = estimate(&points).unwrap();
            let mixed = shuffled(&points);
            let est = estimate_scan(&mixed, None, beams).unwrap();
            assert_eq!(est.source, RingSource::ElevationClusters, "{sensor}");
            assert_eq!(est.rings.len(), beams, "{sensor} scan {seed}/{index}");
            let step = 360.0 / profile.azimuth_steps as f64;
            for (k, (ring, laser)) in est.rings.iter().zip(&lasers).enumerate() {
                assert!(
                    (ring.elevation_deg - laser.elevation_deg).abs() <= 0.02
                        && (ring.vertical_offset_m - laser.vertical_offset_m).abs() <= 0.02
                        && (ring.azimuth_step_deg - step).abs() < 1e-3 * step,
                    "{sensor} scan {seed}/{index} ring {k}: {ring:?} against {laser:?}"
                );
            }
            let same = same_ring_share(&points, &ordered.ring_of, &est.ring_of);
            assert!(
                same >= 0.9999,
                "{sensor} scan {seed}/{index}: {same} on the same ring"
            );
        }
    }
    let profile = SensorProfile::builtin("nuscenes").unwrap();
    let (points, _) = synthetic_scan(&profile, 3, 0).unwrap();
    assert!(estimate(&points[..500]).is_err(), "too few points");
}

/// Real scans, reordered. A raw KITTI scan (the object benchmark's, not motion-compensated)
/// gets its 64 rings back from its elevations: the rings the point order gives, to 0.05°.
/// Motion-compensated scans (SemanticKITTI's, nuScenes's sweeps) are refused by name: their
/// rings bend with azimuth (nuScenes's lower rings by ±1°, almost their 1.33° spacing), so a
/// ring's elevations are no single line and split into several too close to be separate
/// lasers. Clusters are checked before they are used.
#[test]
fn real_scans_in_no_known_order() {
    let Some(real) = common::real_data() else {
        return;
    };
    let raw = real.join("kitti_object/training/velodyne/004139.bin");
    let points = lidar_ood::io::read_scan(&raw).unwrap();
    let ordered = estimate(&points).unwrap();
    assert_eq!(ordered.source, RingSource::PointOrder);
    let est = estimate_scan(&shuffled(&points), None, 64).unwrap();
    assert_eq!(est.source, RingSource::ElevationClusters);
    let same = same_ring_share(&points, &ordered.ring_of, &est.ring_of);
    let worst = (est.rings.iter().zip(&ordered.rings))
        .map(|(a, b)| (a.elevation_deg - b.elevation_deg).abs())
        .fold(0.0, f64::max);
    eprintln!("raw KITTI in no known order: {same} on the same ring, θ within {worst:.4}°");
    assert!(same >= 0.999 && worst <= 0.05, "{same}, {worst}");
    let kitti = real.join("semantickitti/sequences/00/velodyne/000000.bin");
    let points = lidar_ood::io::read_scan(&kitti).unwrap();
    let raw = real_nuscenes_sweep(&real);
    let sweep_points: Vec<lidar_ood::io::Point> =
        raw.iter().map(|p| [p[0], p[1], p[2], p[3]]).collect();
    for (what, points, beams) in [("KITTI", points, 64), ("nuScenes", sweep_points, 32)] {
        let e = estimate_scan(&shuffled(&points), None, beams)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        eprintln!("{what}: {e}");
        assert!(
            e.contains("rings cannot be recovered") || e.contains("where the sensor has"),
            "{what}: {e}"
        );
    }
}

/// The real KITTI scans: 64 turns in point order, elevations descending, and the upper block's
/// effective vertical offset where Velodyne's HDL-64E calibrations put it (0.19-0.21 m).
#[test]
fn real_kitti_scans_have_64_rings_with_the_hdl64_upper_block_offsets() {
    let Some(real) = common::real_data() else {
        return;
    };
    let mut scans: Vec<_> = std::fs::read_dir(real.join("semantickitti/sequences/00/velodyne"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    scans.sort();
    assert!(!scans.is_empty());
    for p in scans {
        let points = lidar_ood::io::read_scan(&p).unwrap();
        let est = estimate(&points).unwrap();
        assert_eq!(est.source, RingSource::PointOrder, "{}", p.display());
        assert_eq!(est.rings.len(), 64, "{}", p.display());
        assert!(est
            .rings
            .windows(2)
            .all(|w| w[1].elevation_deg < w[0].elevation_deg));
        let mut upper: Vec<f64> = est.rings[..32]
            .iter()
            .map(|r| r.vertical_offset_m)
            .collect();
        upper.sort_by(f64::total_cmp);
        let h = upper[16];
        assert!(
            (0.18..=0.23).contains(&h),
            "{}: upper-block h {h}",
            p.display()
        );
        // The native azimuth step of the HDL-64E at 10 Hz, about 0.17-0.18 degrees.
        let step = est.rings[10].azimuth_step_deg;
        assert!((0.15..0.2).contains(&step), "step {step}");
        eprintln!("{}: upper h {h:.3} m, step {step:.4}", p.display());
    }
}

/// A real nuScenes sweep, laid out as nuscenes2kitti writes it (x, y, z, intensity; the ring
/// column dropped, the order kept): its rings are recovered from the firing order, and agree
/// with the ring column the sweep carries.
#[test]
fn real_nuscenes_sweep_rings_come_from_the_firing_order() {
    let Some(real) = common::real_data() else {
        return;
    };
    let raw = real_nuscenes_sweep(&real);
    let points: Vec<lidar_ood::io::Point> = raw.iter().map(|p| [p[0], p[1], p[2], p[3]]).collect();
    let est = estimate(&points).unwrap();
    assert_eq!(est.source, RingSource::FiringOrder);
    assert_eq!(est.rings.len(), 32);
    // nuScenes numbers its rings bottom to top; ours go top to bottom.
    for (p, &ring) in raw.iter().zip(&est.ring_of) {
        assert_eq!(31 - ring as u32, p[4] as u32);
    }
    assert!(est
        .rings
        .windows(2)
        .all(|w| w[1].elevation_deg < w[0].elevation_deg));
    let step = est.rings[16].azimuth_step_deg;
    assert!(
        (0.3..0.36).contains(&step),
        "HDL-32E at 20 Hz: ~1084 returns a turn, step {step}"
    );
}

/// The fidelity measure on objects whose answer is known: a piece of a ring cut from the scan
/// itself follows the beams (residual 0, density 1x); the same piece with a point between
/// every two has twice the density; the piece lifted by half a degree is off the beams.
#[test]
fn beam_fidelity_of_known_objects() {
    let profile = SensorProfile::builtin("semantickitti").unwrap();
    let (points, _) = synthetic_scan(&profile, 3, 1).unwrap();
    let est = estimate(&points).unwrap();
    let az = |p: &lidar_ood::io::Point| (p[1] as f64).atan2(p[0] as f64).to_degrees();
    let piece: Vec<lidar_ood::io::Point> = points
        .iter()
        .zip(&est.ring_of)
        .filter(|(p, &r)| r == 40 && (10.0..20.0).contains(&az(p)))
        .map(|(p, _)| *p)
        .collect();
    assert!(piece.len() >= 30, "{} points", piece.len());
    let f = est.fidelity(&points, &points, &[&piece]);
    assert!(
        f.real_residual_deg < 1e-3 && f.object_residual_deg < 1e-3,
        "{f:?}"
    );
    assert_eq!(f.density_ratio, Some(1.0));
    let mut dense = piece.clone();
    for w in piece.windows(2) {
        let m = |i: usize| (w[0][i] + w[1][i]) / 2.0;
        dense.push([m(0), m(1), m(2), m(3)]);
    }
    let f = est.fidelity(&points, &points, &[&dense]);
    let d = f.density_ratio.unwrap();
    assert!((1.9..=2.1).contains(&d), "{d}");
    let lifted: Vec<_> = piece
        .iter()
        .map(|p| {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            [p[0], p[1], p[2] + r * 0.5f32.to_radians().tan(), p[3]]
        })
        .collect();
    let f = est.fidelity(&points, &points, &[&lifted]);
    assert!(f.object_residual_deg > 0.1, "{f:?}");
}

/// A ring whose returns are not spread like a spinning sensor's (here every point doubled, so
/// half the gaps are nothing) still gets its step from the others; a ring packed far finer
/// than any LiDAR is refused rather than made into millions of cells.
#[test]
fn implausible_azimuth_steps_are_refused() {
    let profile = SensorProfile::builtin("semantickitti").unwrap();
    let (points, _) = synthetic_scan(&profile, 3, 0).unwrap();
    let doubled: Vec<_> = points.iter().flat_map(|p| [*p, *p]).collect();
    let est = estimate(&doubled).unwrap();
    let step = 360.0 / profile.azimuth_steps as f64;
    assert!(est
        .rings
        .iter()
        .all(|r| (r.azimuth_step_deg - step).abs() < 1e-3 * step));
    // Every ring squeezed into a tenth of a degree of azimuth: steps of ~5e-5°.
    let squeezed: Vec<_> = points
        .iter()
        .map(|p| {
            let (r, az) = (
                (p[0] as f64).hypot(p[1] as f64),
                (p[1] as f64).atan2(p[0] as f64),
            );
            let az = az / 1800.0;
            [(r * az.cos()) as f32, (r * az.sin()) as f32, p[2], p[3]]
        })
        .collect();
    let e = estimate(&squeezed).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("azimuth step"), "{e}");
}

/// A synthetic sweep taken while the sensor moved: each point seen from where the sensor was
/// at its firing (0.6 m over the turn, starting at the back), stored in one frame as the
/// datasets do. The motion is recovered, and it explains the rings' bend.
#[test]
fn the_sweep_motion_of_a_moving_sensor_is_recovered() {
    let profile = SensorProfile::builtin("semantickitti").unwrap();
    let (points, _) = synthetic_scan(&profile, 3, 0).unwrap();
    let (start, per_turn) = ([-0.3, 0.05], [0.6, -0.1]);
    let moved = common::moved_sensor(&points, start, per_turn);
    let still = lidar_ood::rings::sweep_motion(&points, &estimate(&points).unwrap()).unwrap();
    eprintln!("still: {still:?}");
    assert!(still.distance_m() < 0.01, "{still:?}");
    let est = estimate(&moved).unwrap();
    assert_eq!(est.rings.len(), 64);
    let m = lidar_ood::rings::sweep_motion(&moved, &est).unwrap();
    eprintln!("moving: {m:?}");
    assert!(m.cut_deg.abs() >= 165.0, "{m:?}");
    for k in 0..2 {
        assert!((m.per_turn_m[k] - per_turn[k]).abs() < 0.01, "{m:?}");
        assert!((m.start_m[k] - start[k]).abs() < 0.01, "{m:?}");
    }
    assert!(m.residual_deg < 0.02 * m.static_residual_deg, "{m:?}");
    // Every point is on a beam of the moving sensor, not of a still one.
    let mut moving: Vec<f64> = (moved.iter())
        .filter(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() >= 2.5)
        .map(|p| m.residual_deg(p))
        .collect();
    moving.sort_by(f64::total_cmp);
    let median = moving[moving.len() / 2];
    assert!(median < 0.001, "median {median}°");
}

/// The real sweeps: SemanticKITTI's two consecutive scans moved 0.81 m over their turn (8.1 m/s
/// at 10 Hz) and agree with each other, nuScenes's sweep 0.43 m (8.6 m/s at 20 Hz); modelling
/// it leaves a fifth or less of the rings' scatter (0.0054° of 0.067°, 0.0071° of 0.066°). The
/// raw KITTI scan did not move.
#[test]
fn real_sweeps_bend_their_rings_by_the_sensor_motion() {
    let Some(real) = common::real_data() else {
        return;
    };
    let motion = |points: &[lidar_ood::io::Point]| {
        let m = lidar_ood::rings::sweep_motion(points, &estimate(points).unwrap()).unwrap();
        eprintln!("{m:?}");
        m
    };
    let kitti = real.join("semantickitti/sequences/00/velodyne");
    let a = motion(&lidar_ood::io::read_scan(&kitti.join("000000.bin")).unwrap());
    let b = motion(&lidar_ood::io::read_scan(&kitti.join("000001.bin")).unwrap());
    for m in [&a, &b] {
        assert!((0.6..=1.1).contains(&m.distance_m()), "{m:?}");
        assert!(m.residual_deg < 0.2 * m.static_residual_deg, "{m:?}");
    }
    assert!(
        (a.distance_m() - b.distance_m()).abs() < 0.05,
        "{a:?} {b:?}"
    );
    let raw = real_nuscenes_sweep(&real);
    let points: Vec<lidar_ood::io::Point> = raw.iter().map(|p| [p[0], p[1], p[2], p[3]]).collect();
    let n = motion(&points);
    assert!((0.2..=0.5).contains(&n.distance_m()), "{n:?}");
    assert!(n.residual_deg < 0.3 * n.static_residual_deg, "{n:?}");
    let raw_kitti = real.join("kitti_object/training/velodyne/004139.bin");
    let r = motion(&lidar_ood::io::read_scan(&raw_kitti).unwrap());
    assert!(r.distance_m() < 0.01, "{r:?}");
}
