//! The `raycast` sampling mode (issue 12): objects sampled by the scan's own beams.
//!
//! What it must show, on the real KITTI scans and on synthetic 64-, 40- and 32-beam scans:
//! object points as near their scan's ring models as the real points are (median ring residual
//! at most 1.1x), as dense on a ring as the base scan (0.8-1.25x), one point per native cell with
//! the real points behind it removed, the same bytes on any thread count or sharding, and a mesh
//! with inverted face winding shaded the same as the original.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::dataset::read_insertions;
use lidar_ood::fidelity::{measure, DatasetFidelity};
use lidar_ood::io::{read_labeled_scan, read_scan, Point};
use lidar_ood::rings::estimate;
use lidar_ood::synth::SensorProfile;

/// float32 coordinates 50 m away are exact to about 4 µm, 3e-4° of elevation: residuals below
/// this floor are rounding, whatever the ratio of two of them says.
const FLOAT32_FLOOR_DEG: f64 = 1e-3;

/// The two acceptance numbers.
fn assert_follows_the_beams(f: &DatasetFidelity, what: &str) {
    eprintln!("{what}: {f}");
    assert!(
        f.object_points >= 100,
        "{what}: only {} object points",
        f.object_points
    );
    assert!(
        f.object_residual_deg <= 1.1 * f.real_residual_deg + FLOAT32_FLOOR_DEG,
        "{what}: object points {:.4}° off their rings, real points {:.4}°",
        f.object_residual_deg,
        f.real_residual_deg
    );
    let d = f.density_ratio.expect("objects cover rings");
    assert!(
        (0.8..=1.25).contains(&d),
        "{what}: object density {d:.2}x the base scan's"
    );
}

/// The moving mode's acceptance: seen from where the sensor was at each firing, object points
/// as near the rings as the real points (1.1x, above float32 rounding), as dense on a ring.
fn assert_follows_the_moving_beams(f: &DatasetFidelity, what: &str) {
    let [real, object] = f.moving_residual_deg.expect("the sweep's motion fitted");
    assert!(f.object_points >= 100, "{what}: {f}");
    assert!(
        object <= 1.1 * real + FLOAT32_FLOOR_DEG,
        "{what}: object points {object:.4}° off the moving sensor's rings, real points {real:.4}°"
    );
    let d = f.density_ratio.expect("objects cover rings");
    assert!((0.8..=1.25).contains(&d), "{what}: object density {d:.2}x");
}

fn synthetic_base(root: &Path, sensor: &str, scans: usize) -> PathBuf {
    let base = root.join(format!("base-{sensor}"));
    write_synthetic_base(&base, sensor, scans);
    base
}

/// Per object point: its ring and native cell, against the base scan's sensor. Checks what the
/// mode promises of every scan: each object point on its ring's beam (exactly, where the sensor
/// is known exactly), one per cell, every
/// removed base point in an object's cell and behind it, no kept base point in one.
///
/// For a base stored ring by ring, also the independent invariant, read from the files
/// alone: the output unfolds into the base's turns (object points written in their ring's
/// turn), and every removed base point p has an object point of its own turn at its firing
/// (within 0.3 native steps of its azimuth: a ray goes through the return it hides, and a
/// ring's second firing in a cell lies half a step or more off the first), nearer than it and
/// on the beam through it (vertically within what a laser 25 cm off the origin allows): no ring
/// loses returns where the object emits none.
///
/// `moving` (`raycast-moving`): azimuths and ranges seen from where the sensor was at each
/// firing, when the sweep's motion explains the rings (the rays start there).
fn check_native_scan(base_scan: &Path, out: (&Path, &Path), anomaly: u16, moving: bool) -> usize {
    let stored = read_scan(base_scan).unwrap();
    let still = estimate(&stored).unwrap();
    let motion = moving
        .then(|| lidar_ood::rings::sweep_motion(&stored, &still))
        .flatten()
        .filter(|m| m.explains_the_rings());
    let seen = |p: &Point| motion.as_ref().map_or(*p, |m| m.seen_from_sensor(p));
    let base: Vec<Point> = stored.iter().map(seen).collect();
    let ring_by_turn = still.source == lidar_ood::rings::RingSource::PointOrder;
    let sensor = match &motion {
        Some(_) => {
            lidar_ood::rings::estimate_on_rings(&base, still.ring_of.clone(), still.source).unwrap()
        }
        None => still,
    };
    let (stored_out, labels) = read_labeled_scan(out.0, out.1).unwrap();
    let points: Vec<Point> = stored_out.iter().map(seen).collect();
    let range = |p: &Point| {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        (x * x + y * y + z * z).sqrt()
    };
    let az = |p: &Point| (p[1] as f64).atan2(p[0] as f64).to_degrees();
    let cell = |ring: usize, p: &Point| {
        let r = &sensor.rings[ring];
        (
            ring,
            ((az(p) - r.azimuth_offset_deg) / r.azimuth_step_deg).round() as i64,
        )
    };
    let (base_turns, out_turns) = (turns_of(&stored), turns_of(&stored_out));
    if ring_by_turn {
        assert_eq!(
            out_turns.last(),
            base_turns.last(),
            "{}: the output does not unfold into its base's turns",
            out.0.display()
        );
    }
    // Real returns lie up to half a step off their cell's centre (a tenth of KITTI's gaps are
    // half steps), and a ray follows its cell's return: rounding an object point's azimuth
    // names its cell only where the sensor is exact. Elsewhere the turn invariant below
    // stands in for the cell checks.
    let exact = sensor
        .rings
        .iter()
        .all(|r| r.median_residual_deg < FLOAT32_FLOOR_DEG);
    let mut objects = 0;
    let mut object_cells: BTreeMap<(usize, i64), f64> = BTreeMap::new();
    // Object points by turn: (azimuth, range, point), seen from the sensor.
    let mut by_turn: BTreeMap<usize, Vec<(f64, f64, [f64; 3])>> = BTreeMap::new();
    for (k, (p, l)) in points.iter().zip(&labels).enumerate() {
        if l.semantic() != anomaly {
            continue;
        }
        let ring = if ring_by_turn {
            out_turns[k]
        } else {
            sensor.nearest_ring(p)
        };
        // On its ring's beam. Where the sensor is known exactly (the synthetic ones: every
        // return on its ring's model), on the model to float32 rounding. Real returns scatter
        // about the static models by up to 0.4° with azimuth (the sweep's motion), and a ray
        // goes through its cell's return, so there the dataset-wide residuals (`fidelity`)
        // and the invariant below judge it.
        let model = &sensor.rings[ring];
        if exact {
            let el = (p[2] as f64)
                .atan2((p[0] as f64).hypot(p[1] as f64))
                .to_degrees();
            let residual = (el - model.elevation_at(range(p))).abs();
            assert!(
                residual < FLOAT32_FLOOR_DEG,
                "{}: object point {p:?} is {residual}° off the beam of its ring {ring}",
                out.0.display()
            );
        }
        let xyz = [p[0] as f64, p[1] as f64, p[2] as f64];
        by_turn
            .entry(ring)
            .or_default()
            .push((az(p), range(p), xyz));
        let c = cell(ring, p);
        objects += 1;
        assert!(
            object_cells.insert(c, range(p)).is_none() || !exact,
            "{}: two object points in native cell {c:?}",
            out.0.display()
        );
    }
    // The kept base points are the base points in order, so a merge finds the removed ones.
    let kept: BTreeSet<[u32; 4]> = stored_out
        .iter()
        .zip(&labels)
        .filter(|(_, l)| l.semantic() != anomaly)
        .map(|(p, _)| p.map(f32::to_bits))
        .collect();
    let mut removed = 0;
    for (i, p) in base.iter().enumerate() {
        if range(&stored[i]) < 0.01 {
            continue; // no return: in no cell
        }
        let c = cell(sensor.ring_of[i] as usize, p);
        let is_kept = kept.contains(&stored[i].map(f32::to_bits));
        removed += !is_kept as usize;
        if exact {
            match (is_kept, object_cells.get(&c)) {
                (true, Some(_)) => panic!("base point {i} kept in object cell {c:?}"),
                (false, Some(&r)) => assert!(
                    range(p) + 1e-3 >= r,
                    "base point {i} removed but in front of the object ({} < {r})",
                    range(p)
                ),
                (false, None) => panic!("base point {i} removed outside every object cell"),
                (true, None) => {}
            }
        }
        if ring_by_turn && !is_kept {
            let step = sensor.rings[sensor.ring_of[i] as usize].azimuth_step_deg;
            let gap = |a: f64| {
                let d = (a - az(p)).rem_euclid(360.0);
                d.min(360.0 - d)
            };
            // On the beam through p: a laser within 25 cm of the sensor's origin puts a point
            // t along its beam through p at most 0.25 (1 - t / |p|) m off the line from the
            // origin through p, vertically (1 cm slack for float32 and the ring's jitter).
            let r_p = range(p);
            let u = [p[0] as f64 / r_p, p[1] as f64 / r_p, p[2] as f64 / r_p];
            let up = {
                let v = [-u[2] * u[0], -u[2] * u[1], 1.0 - u[2] * u[2]];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                [v[0] / l, v[1] / l, v[2] / l]
            };
            let on_beam = |q: &[f64; 3], r: f64| {
                let off = q[0] * up[0] + q[1] * up[1] + q[2] * up[2];
                off.abs() <= 0.25 * (1.0 - r / r_p) + 0.01
            };
            let covered = by_turn.get(&base_turns[i]).is_some_and(|objs| {
                objs.iter()
                    .any(|(a, r, q)| gap(*a) <= 0.3 * step && *r < r_p && on_beam(q, *r))
            });
            assert!(
                covered,
                "{}: base point {i} (turn {}, azimuth {:.2}°, {:.2} m) removed, but no object \
                 point of its turn lies at its firing (0.3 steps), nearer: a hole in the ring",
                out.0.display(),
                base_turns[i],
                az(p),
                range(p)
            );
        }
    }
    assert_eq!(points.len(), base.len() - removed + objects);
    objects
}

/// Every scan of a raycast dataset, checked against its base scan (`raycast-moving`: as its
/// sensor saw them, by its `sampling`).
fn check_native_dataset(base_root: &Path, out: &Path, anomaly: u16) -> usize {
    let ds = lidar_ood::dataset::DatasetJson::read(out).unwrap();
    let moving = ds.identity.sampling.as_str() == "raycast-moving";
    let mut total = 0;
    for line in read_insertions(out).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let b = base_root.join("sequences").join(seq);
        let b = if b.is_dir() { b } else { base_root.join(seq) }; // scene folders
        let o = out.join("sequences").join(seq);
        let n = check_native_scan(
            &b.join(format!("velodyne/{id}.bin")),
            (
                &o.join(format!("velodyne/{id}.bin")),
                &o.join(format!("labels/{id}.label")),
            ),
            anomaly,
            moving,
        );
        let recorded: usize = line.objects.iter().map(|o| o.points).sum();
        assert_eq!(n, recorded, "scan {}", line.scan);
        total += n;
    }
    total
}

/// Of the gaps between file-order neighbours of one object on one turn (the output's own
/// unfolding), the shares that are half a native step (0.3-0.7) and a step and a half
/// (1.3-1.7), the native step the median gap between neighbours of a turn of the base scan;
/// and how many gaps were read.
fn object_ring_steps(base_root: &Path, out: &Path, anomaly: u16) -> (f64, f64, usize) {
    let az = |p: &Point| (p[1] as f64).atan2(p[0] as f64).to_degrees();
    let gap = |a: &Point, b: &Point| {
        let d = (az(a) - az(b)).abs();
        d.min(360.0 - d)
    };
    let (mut half, mut wide, mut n) = (0, 0, 0);
    for (scan, label) in
        lidar_ood::layout::list_scans(out, lidar_ood::manifest::BaseLayout::Semantickitti, None)
            .unwrap()
            .iter()
            .map(|s| (s.scan.clone(), s.labels.clone()))
    {
        let rel = scan.strip_prefix(out).unwrap();
        let base = read_scan(&base_root.join(rel)).unwrap();
        let base_turns = turns_of(&base);
        let mut steps: Vec<f64> = (1..base.len())
            .filter(|&i| base_turns[i] == base_turns[i - 1])
            .map(|i| gap(&base[i], &base[i - 1]))
            .collect();
        steps.sort_by(f64::total_cmp);
        let step = steps[steps.len() / 2];
        let (points, labels) = read_labeled_scan(&scan, &label).unwrap();
        let turns = turns_of(&points);
        for i in 1..points.len() {
            let (a, b) = (&labels[i - 1], &labels[i]);
            if a.semantic() != anomaly || a != b || turns[i] != turns[i - 1] {
                continue;
            }
            let g = gap(&points[i], &points[i - 1]) / step;
            n += 1;
            half += usize::from((0.3..=0.7).contains(&g));
            wide += usize::from((1.3..=1.7).contains(&g));
        }
    }
    (half as f64 / n as f64, wide as f64 / n as f64, n)
}

#[test]
fn raycast_objects_follow_the_beams_of_the_real_kitti_scans() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let mut by_mode = BTreeMap::new();
    for mode in ["range-image", "raycast", "raycast-moving"] {
        let out = dir.path().join(mode);
        generate_real(&manifest, &real, "multi", &out, &["--sampling", mode]);
        by_mode.insert(mode, measure(&real.join("semantickitti"), &out).unwrap());
    }
    let raycast = &by_mode["raycast"];
    assert_follows_the_beams(raycast, "real KITTI, raycast");
    // The car moved 0.81 m during each sweep: seen from where the sensor was, the real rings
    // are 10x tighter, and only the moving mode's objects are on them.
    let moving = &by_mode["raycast-moving"];
    eprintln!("real KITTI, raycast-moving: {moving}");
    assert_follows_the_moving_beams(moving, "real KITTI, raycast-moving");
    let out = dir.path().join("raycast-moving");
    assert_eq!(
        check_native_dataset(&real.join("semantickitti"), &out, 2),
        moving.object_points
    );
    // Plain raycast casts from the still sensor, but through each cell's return where it has
    // one (the beam went through it): there its objects bend with the moving rings too.
    let [real_still, object_still] = raycast.moving_residual_deg.unwrap();
    assert!(
        object_still <= 1.1 * real_still + FLOAT32_FLOOR_DEG,
        "{raycast}"
    );
    // The premise: the range image's rows are not the scan's rings.
    let range_image = &by_mode["range-image"];
    eprintln!("real KITTI, range-image: {range_image}");
    assert!(
        range_image.residual_ratio > 1.5,
        "range-image objects only {:.2}x off the rings",
        range_image.residual_ratio
    );
    // A ring fires half a step after the last for a seventh of its gaps, and its cell then
    // holds two returns: both cast their rays, so the objects' rings step as the real ones do
    // (with one ray a cell: 9 % half steps, and 8 % steps and a half where real rings have
    // well under 1 %).
    for mode in ["raycast", "raycast-moving"] {
        let out = dir.path().join(mode);
        let (half, wide, n) = object_ring_steps(&real.join("semantickitti"), &out, 2);
        eprintln!("{mode}: object ring neighbours {half:.3} half steps, {wide:.3} a step and a half, of {n}");
        assert!(n > 200, "{mode}: only {n} gaps");
        assert!(half > 0.11, "{mode}: {half} half steps");
        assert!(wide < 0.03, "{mode}: {wide} steps and a half");
    }
    // The native-grid invariants, and verify regenerates the same bytes.
    let out = dir.path().join("raycast");
    let points = check_native_dataset(&real.join("semantickitti"), &out, 2);
    assert_eq!(points, raycast.object_points);
    let base = real.join("semantickitti");
    let modelnet = real.join("modelnet");
    let v = run_ok(&[
        "verify",
        "--dataset",
        s(&out),
        "--base",
        s(&base),
        "--modelnet",
        s(&modelnet),
    ]);
    assert!(v.contains("2 scans re-generated"), "{v}");
    let moving_out = dir.path().join("raycast-moving");
    let v = run_ok(&[
        "verify",
        "--dataset",
        s(&moving_out),
        "--base",
        s(&base),
        "--modelnet",
        s(&modelnet),
    ]);
    assert!(v.contains("2 scans re-generated"), "{v}");
}

/// The raycast hole: on the real KITTI scans, with objects near the sensor, a ring's
/// returns were removed where the object emitted none on that ring (the lowest rings' beams,
/// modelled with the upper block's laser height, passed half a ring spacing off their returns
/// at 5 m). Over many draws, in both raycast modes, `check_native_scan`'s independent invariant
/// (from the files' own ring order) holds on every scan.
#[test]
fn no_ring_loses_returns_where_the_object_emits_none_on_the_real_kitti_scans() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let base = real.join("semantickitti");
    let mut scans = 0;
    for mode in ["raycast", "raycast-moving"] {
        for seed in 1..=8 {
            let out = dir.path().join(format!("{mode}-{seed}"));
            let seed = seed.to_string();
            generate_real(
                &manifest,
                &real,
                "multi",
                &out,
                &["--sampling", mode, "--seed", &seed],
            );
            check_native_dataset(&base, &out, 2);
            scans += read_insertions(&out).unwrap().len();
        }
    }
    assert_eq!(scans, 32);
}

#[test]
fn raycast_objects_follow_the_beams_of_synthetic_64_40_and_32_beam_scans() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    for (sensor, manifest, sequence, anomaly) in [
        ("semantickitti", "semantickitti-ood", "08", 2),
        ("semanticposs", "semanticposs-ood", "02", 2),
        ("nuscenes", "nuscenes-ood", "0003", 100),
    ] {
        let base = synthetic_base(dir.path(), sensor, 20);
        let mut by_mode = BTreeMap::new();
        for mode in ["range-image", "raycast"] {
            let out = dir.path().join(format!("{sensor}-{mode}"));
            let mut args = generate_cmd(manifest, "multi", &base, &modelnet, &out);
            args.extend(["--sequences", sequence, "--sampling", mode]);
            run_ok(&args);
            by_mode.insert(mode, (out.clone(), measure(&base, &out).unwrap()));
        }
        let (out, raycast) = &by_mode["raycast"];
        assert_follows_the_beams(raycast, &format!("synthetic {sensor}, raycast"));
        let points = check_native_dataset(&base, out, anomaly);
        assert_eq!(points, raycast.object_points, "{sensor}");
        let range_image = &by_mode["range-image"].1;
        eprintln!("synthetic {sensor}, range-image: {range_image}");
        // W = 2048 against the 32-beam sensor's 1084 steps: twice as dense as its scene.
        if sensor == "nuscenes" {
            assert!(range_image.density_ratio.unwrap() > 1.5, "{range_image}");
        }
    }
}

/// A nuScenes sweep as it is stored (and as nuscenes2kitti keeps it): one firing of all 32
/// lasers after another, a beam without a return kept as a point at the origin. The synthetic
/// 32-beam scans, rewritten so, go through the firing-order path end to end.
#[test]
fn raycast_follows_the_beams_of_scans_stored_firing_by_firing() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    let profile = SensorProfile::builtin("nuscenes").unwrap();
    let base = dir.path().join("base-firing");
    let scene = base.join("0003");
    let (steps, lasers) = (profile.azimuth_steps, profile.lasers().len());
    for i in 0..20 {
        let (points, labels, tag) = lidar_ood::synth::synthetic_scan_grid(&profile, 11, i).unwrap();
        let mut by_cell = vec![None; tag.len()];
        let set = (0..tag.len()).filter(|&c| tag[c] == 1);
        for (k, c) in set.enumerate() {
            by_cell[c] = Some((points[k], labels[k]));
        }
        let (mut p, mut l) = (Vec::new(), Vec::new());
        for col in 0..steps {
            for row in 0..lasers {
                let (q, m) = by_cell[row * steps + col]
                    .unwrap_or(([0.0; 4], lidar_ood::io::Label::new(0, 0)));
                p.push(q);
                l.push(m);
            }
        }
        let id = format!("{i:06}");
        lidar_ood::io::write_scan(&scene.join(format!("velodyne/{id}.bin")), &p).unwrap();
        lidar_ood::io::write_labels(&scene.join(format!("labels/{id}.label")), &l).unwrap();
    }
    let first = read_scan(&scene.join("velodyne/000000.bin")).unwrap();
    let sensor = estimate(&first).unwrap();
    assert_eq!(sensor.source, lidar_ood::rings::RingSource::FiringOrder);
    assert_eq!(sensor.rings.len(), 32);
    let out = dir.path().join("out");
    let mut a = generate_cmd("nuscenes-ood", "multi", &base, &modelnet, &out);
    a.extend(["--sequences", "0003", "--sampling", "raycast"]);
    run_ok(&a);
    let f = measure(&base, &out).unwrap();
    assert_follows_the_beams(&f, "synthetic nuScenes stored firing by firing, raycast");
    assert_eq!(check_native_dataset(&base, &out, 100), f.object_points);
}

#[test]
fn raycast_bytes_do_not_depend_on_threads_shards_or_resuming() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 10);
    let args = |out: &Path, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, out)
            .into_iter()
            .map(String::from)
            .collect();
        a.extend(["--seed", "7", "--sampling", "raycast"].map(String::from));
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let go = |out: &Path, extra: &[&str]| {
        let a = args(out, extra);
        run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let one = dir.path().join("one");
    go(&one, &["--jobs", "1"]);
    let sums = std::fs::read_to_string(one.join("SHA256SUMS")).unwrap();
    let two = dir.path().join("two");
    go(&two, &["--jobs", "2"]);
    assert_eq!(
        sums,
        std::fs::read_to_string(two.join("SHA256SUMS")).unwrap()
    );
    let sharded = dir.path().join("sharded");
    go(&sharded, &["--shard", "1/2"]);
    go(&sharded, &["--shard", "0/2"]);
    assert_eq!(
        sums,
        std::fs::read_to_string(sharded.join("SHA256SUMS")).unwrap()
    );
    std::fs::remove_file(one.join(".lidar-ood/records/08/000004.json")).unwrap();
    let again = go(&one, &[]);
    assert!(again.contains("1 generated, 9 resumed"), "{again}");
    assert_eq!(
        sums,
        std::fs::read_to_string(one.join("SHA256SUMS")).unwrap()
    );
    // The mode is part of the run: a range-image run does not resume this folder.
    let mut a = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &one);
    a.extend(["--seed", "7", "--sampling", "range-image"]);
    let e = run_err(&a);
    assert!(e.contains("sampling"), "{e}");
    // It is what dataset.json records, and the manifest's mode does the same as the flag.
    let ds = lidar_ood::dataset::DatasetJson::read(&one).unwrap();
    assert_eq!(ds.identity.sampling.as_str(), "raycast");
    let manifest = builtin_manifest_with(
        dir.path(),
        "semantickitti-ood",
        "mode = \"range-image\"",
        "mode = \"raycast\"",
        "raycast.toml",
    );
    let from_manifest = dir.path().join("from-manifest");
    let mut a = generate_cmd(s(&manifest), "multi", &base, &modelnet, &from_manifest);
    a.extend(["--seed", "7"]);
    run_ok(&a);
    assert_eq!(scan_sums(&one), scan_sums(&from_manifest));
    // Pinned: a change to the raycast bytes must be deliberate.
    assert_golden("generate-synthetic-multi-raycast.sha256sums", &sums);
}

/// Every mesh of `from` written to `to` from its parsed triangles, reversed when `invert`.
fn rewrite_tree(from: &Path, to: &Path, invert: bool) {
    for class in std::fs::read_dir(from).unwrap() {
        let class = class.unwrap().path();
        for file in std::fs::read_dir(class.join("train")).unwrap() {
            let file = file.unwrap().path();
            let mesh = lidar_ood::mesh::parse_off(&std::fs::read(&file).unwrap())
                .unwrap()
                .mesh;
            let mut off = format!("OFF\n{} {} 0\n", mesh.vertices.len(), mesh.triangles.len());
            for v in &mesh.vertices {
                off += &format!("{:?} {:?} {:?}\n", v[0], v[1], v[2]);
            }
            for t in &mesh.triangles {
                let [a, b, c] = if invert { [t[2], t[1], t[0]] } else { *t };
                off += &format!("3 {a} {b} {c}\n");
            }
            let dest = to.join(file.strip_prefix(from).unwrap());
            std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
            std::fs::write(dest, off).unwrap();
        }
    }
}

/// The same meshes with every face's winding reversed (which also renumbers the vertices: the
/// reader numbers them in the order faces first use them) give the same scans to the bit in the
/// raycast mode. (The range image's dense surface sampling starts each triangle at its first
/// corner, so there an inverted mesh is sampled a little differently.)
#[test]
fn inverted_face_winding_is_shaded_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 8);
    let (plain, inverted) = (dir.path().join("plain"), dir.path().join("inverted"));
    rewrite_tree(&modelnet, &plain, false);
    rewrite_tree(&modelnet, &inverted, true);
    let outs: Vec<PathBuf> = [&plain, &inverted]
        .iter()
        .map(|tree| {
            let out = dir.path().join(format!(
                "out-{}",
                tree.file_name().unwrap().to_str().unwrap()
            ));
            let mut a = generate_cmd("semantickitti-ood", "multi", &base, tree, &out);
            a.extend(["--seed", "3", "--sampling", "raycast"]);
            run_ok(&a);
            out
        })
        .collect();
    let lines = read_insertions(&outs[0]).unwrap();
    let objects: usize = lines.iter().map(|l| l.objects.len()).sum();
    assert!(objects >= 3, "{objects} objects");
    for line in &lines {
        let (seq, id) = line.sequence_and_id();
        for f in [format!("velodyne/{id}.bin"), format!("labels/{id}.label")] {
            let p = |o: &Path| o.join("sequences").join(seq).join(&f);
            assert!(
                std::fs::read(p(&outs[0])).unwrap() == std::fs::read(p(&outs[1])).unwrap(),
                "{seq}/{f} differs with the faces inverted"
            );
        }
    }
}

/// Along each turn of a scan taken by a sensor moving from `start` by `per_turn` over its turn
/// from the back (`move_sensor`), every step from or to an object point, in the order the file
/// stores them, goes forward in the azimuth the sensor fired at (worked out here from the
/// motion the test gave it, not from the generator's fit): the sensor writes its returns as it
/// fires them, and seen from the frame's origin a near object point can lie a step or more
/// behind the far return fired after it. The number of such steps.
fn assert_written_in_firing_order(out: &Path, start: [f64; 2], per_turn: [f64; 2]) -> usize {
    let firing_deg = |p: &Point| fired_azimuth_deg(p, start, per_turn);
    let step = 360.0 / 2048.0;
    let mut steps = 0;
    for bin in walk_bins(out) {
        let label = bin
            .to_string_lossy()
            .replace("velodyne", "labels")
            .replace(".bin", ".label");
        let (points, labels) = read_labeled_scan(&bin, Path::new(&label)).unwrap();
        let turns = turns_of(&points);
        for i in 1..points.len() {
            let objects = [i - 1, i].map(|k| labels[k].semantic() == 2);
            if turns[i] != turns[i - 1] || !objects.contains(&true) {
                continue;
            }
            let d = (firing_deg(&points[i]) - firing_deg(&points[i - 1]) + 180.0).rem_euclid(360.0)
                - 180.0;
            assert!(
                d > -0.25 * step,
                "{}: points {} and {i} (objects: {objects:?}) step back {:.3}° in firing \
                 azimuth along turn {}",
                bin.display(),
                i - 1,
                -d,
                turns[i]
            );
            steps += 1;
        }
    }
    steps
}

/// A synthetic base taken by a moving sensor (0.61 m over each turn; the real SemanticKITTI
/// sweeps move 0.81 m): `raycast-moving` casts from where the sensor was, so its objects lie on
/// the moving sensor's beams as the real points do, on any thread count; `raycast` casts from
/// the still sensor and misses them. A still sensor's scans are the plain mode's to the byte.
#[test]
fn raycast_moving_objects_follow_the_beams_of_a_moving_sensor() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    let still = synthetic_base(dir.path(), "semantickitti", 10);
    let base = dir.path().join("moving");
    write_synthetic_base(&base, "semantickitti", 10);
    for bin in walk_bins(&base) {
        move_sensor(&bin, [-0.3, 0.05], [0.6, -0.1]);
    }
    let mut by_mode = BTreeMap::new();
    for (mode, jobs) in [
        ("raycast", "1"),
        ("raycast-moving", "1"),
        ("raycast-moving", "2"),
    ] {
        let out = dir.path().join(format!("{mode}-{jobs}"));
        let mut a = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
        a.extend(["--sampling", mode, "--jobs", jobs]);
        run_ok(&a);
        let sums = std::fs::read_to_string(out.join("SHA256SUMS")).unwrap();
        by_mode.insert((mode, jobs), (measure(&base, &out).unwrap(), sums));
    }
    let (moving, sums) = &by_mode[&("raycast-moving", "1")];
    eprintln!("synthetic moving sensor, raycast-moving: {moving}");
    assert_follows_the_moving_beams(moving, "synthetic moving sensor, raycast-moving");
    let out = dir.path().join("raycast-moving-1");
    assert_eq!(check_native_dataset(&base, &out, 2), moving.object_points);
    assert!(assert_written_in_firing_order(&out, [-0.3, 0.05], [0.6, -0.1]) > 1000);
    assert_eq!(sums, &by_mode[&("raycast-moving", "2")].1, "threads");
    // Pinned: a change to the moving mode's bytes must be deliberate.
    assert_golden("generate-synthetic-multi-raycast-moving.sha256sums", sums);
    let (plain, _) = &by_mode[&("raycast", "1")];
    eprintln!("synthetic moving sensor, raycast: {plain}");
    let [real, object] = plain.moving_residual_deg.unwrap();
    assert!(object > 10.0 * real.max(FLOAT32_FLOOR_DEG), "{plain}");
    // A still sensor's sweep explains nothing: the moving mode is the plain one there.
    for mode in ["raycast", "raycast-moving"] {
        let out = dir.path().join(format!("still-{mode}"));
        let mut a = generate_cmd("semantickitti-ood", "multi", &still, &modelnet, &out);
        a.extend(["--sampling", mode]);
        run_ok(&a);
    }
    assert_eq!(
        scan_sums(&dir.path().join("still-raycast")),
        scan_sums(&dir.path().join("still-raycast-moving"))
    );
}

/// The SHA256SUMS lines of a dataset's scans and labels (not of dataset.json, which names
/// the run's options).
fn scan_sums(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("SHA256SUMS"))
        .unwrap()
        .lines()
        .filter(|l| l.contains("  sequences/"))
        .map(String::from)
        .collect()
}

/// Rewrite a scan (and its labels with it) in an order that is neither ring by ring nor firing
/// by firing, as a tool that reorders points leaves it.
fn shuffle_scan(bin: &Path, label: &Path) {
    let (points, labels) = read_labeled_scan(bin, label).unwrap();
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(
        points.len() as u64
    ));
    let p: Vec<Point> = order.iter().map(|&i| points[i]).collect();
    let l: Vec<_> = order.iter().map(|&i| labels[i]).collect();
    lidar_ood::io::write_scan(bin, &p).unwrap();
    lidar_ood::io::write_labels(label, &l).unwrap();
}

/// A base whose points were reordered: the rings come from clustering the elevations, and the
/// objects follow the beams as they do in a scan stored ring by ring.
#[test]
fn raycast_follows_the_beams_of_scans_in_no_known_order() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    for (sensor, manifest, sequence, anomaly) in [
        ("semantickitti", "semantickitti-ood", "08", 2),
        ("nuscenes", "nuscenes-ood", "0003", 100),
    ] {
        let base = synthetic_base(dir.path(), sensor, 10);
        let scans: Vec<PathBuf> = walk_bins(&base);
        assert_eq!(scans.len(), 10, "{sensor}");
        for bin in &scans {
            let label = bin
                .parent()
                .unwrap()
                .with_file_name("labels")
                .join(bin.file_name().unwrap())
                .with_extension("label");
            shuffle_scan(bin, &label);
        }
        let sensor_est = estimate(&read_scan(&scans[0]).unwrap()).unwrap();
        assert_eq!(
            sensor_est.source,
            lidar_ood::rings::RingSource::ElevationClusters,
            "{sensor}"
        );
        let out = dir.path().join(format!("{sensor}-shuffled"));
        let mut a = generate_cmd(manifest, "multi", &base, &modelnet, &out);
        a.extend(["--sequences", sequence, "--sampling", "raycast"]);
        run_ok(&a);
        let f = measure(&base, &out).unwrap();
        assert_follows_the_beams(
            &f,
            &format!("synthetic {sensor} in no known order, raycast"),
        );
        assert_eq!(check_native_dataset(&base, &out, anomaly), f.object_points);
    }
}

/// Clusters are a guess the sensor's beam count confirms: a 32-beam scan in no known order in a
/// 64-beam dataset is refused by name, and nothing is finalized.
#[test]
fn a_base_scan_whose_rings_cannot_be_recovered_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 3);
    let bin = base.join("sequences/08/velodyne/000001.bin");
    let label = base.join("sequences/08/labels/000001.label");
    let profile = SensorProfile::builtin("nuscenes").unwrap();
    let (points, labels) = lidar_ood::synth::synthetic_scan(&profile, 3, 0).unwrap();
    lidar_ood::io::write_scan(&bin, &points).unwrap();
    lidar_ood::io::write_labels(&label, &labels).unwrap();
    shuffle_scan(&bin, &label);
    let out = dir.path().join("out");
    let mut a = generate_cmd("semantickitti-ood", "single", &base, &modelnet, &out);
    a.extend(["--sampling", "raycast", "--seed", "1"]);
    // Every scan gets an object, so the shuffled one is reached.
    let manifest = builtin_manifest_with(
        dir.path(),
        "semantickitti-ood",
        "anomalous_fraction = 0.4",
        "anomalous_fraction = 1.0",
        "all-anomalous.toml",
    );
    a[2] = s(&manifest);
    let e = run_err(&a);
    assert!(
        e.contains("000001.bin") && e.contains("found 32 rings where the sensor has 64"),
        "{e}"
    );
    assert!(
        !out.join("SHA256SUMS").exists() && !out.join("sequences/08/velodyne/000001.bin").exists()
    );
}

/// SemanticPOSS's rings come from its tag files: one that does not describe its scan is an
/// error naming it, in the raycast mode (the range image does not read it).
#[test]
fn a_poss_tag_file_that_does_not_fit_its_scan_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    let base = synthetic_base(dir.path(), "semanticposs", 3);
    let tag = base.join("sequences/02/tag/000001.tag");
    let bytes = std::fs::read(&tag).unwrap();
    assert_eq!(bytes.len(), 40 * 1800);
    std::fs::write(&tag, &bytes[..bytes.len() - 7]).unwrap();
    let manifest = builtin_manifest_with(
        dir.path(),
        "semanticposs-ood",
        "anomalous_fraction = 0.4",
        "anomalous_fraction = 1.0",
        "poss-all.toml",
    );
    let out = dir.path().join("out");
    let mut a = generate_cmd(s(&manifest), "single", &base, &modelnet, &out);
    a.extend(["--sequences", "02", "--sampling", "raycast"]);
    let e = run_err(&a);
    assert!(
        e.contains("000001.tag") && e.contains("not a grid of 40 rows"),
        "{e}"
    );
    assert!(!out.join("SHA256SUMS").exists());
    let out = dir.path().join("range-image");
    let mut a = generate_cmd(s(&manifest), "single", &base, &modelnet, &out);
    a.extend(["--sequences", "02"]);
    run_ok(&a);
}
