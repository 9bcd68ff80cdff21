//! `Inserter` (issue "Anomalies inserted while training"): the generator one scan at a time in
//! memory. Keyed by a scan of the run it writes what `generate` wrote for that scan, byte for
//! byte, in every sampling mode and with sensor effects; keyed by the caller's integer it
//! draws one reproducible insertion per key; it refuses what is not a scan.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::dataset::read_insertions;
use lidar_ood::effects::SensorEffects;
use lidar_ood::generate::{
    DrawKey, Inserter, InserterOptions, Insertion, MeshSource, ObjectSampling,
};
use lidar_ood::io::{label_bytes, read_labeled_scan, scan_bytes};
use lidar_ood::manifest::{Manifest, SamplingMode};

fn inserter(manifest: &str, split: &str, meshes: MeshSource, opts: InserterOptions) -> Inserter {
    Inserter::new(Manifest::load(manifest).unwrap(), split, &meshes, opts).unwrap()
}

/// An inserter of SemanticKITTI-OoD's multi split from the meshes of the tree at `modelnet`.
fn kitti_multi(modelnet: &Path, opts: InserterOptions) -> Inserter {
    inserter(
        "semantickitti-ood",
        "multi",
        MeshSource::Tree(modelnet.to_path_buf()),
        opts,
    )
}

/// Why `Inserter::new` refuses these meshes and options (the multi split).
fn refusal(meshes: MeshSource, opts: InserterOptions) -> String {
    let m = Manifest::load("semantickitti-ood").unwrap();
    Inserter::new(m, "multi", &meshes, opts)
        .err()
        .unwrap()
        .to_string()
}

fn sampling(mode: SamplingMode, effects: SensorEffects) -> Option<ObjectSampling> {
    Some(ObjectSampling { mode, effects })
}

/// Every scan of `out` (a run of `generate` on `base`) inserted again by `ins`, against the
/// files and records `generate` wrote; returns the objects seen.
fn assert_equals_generate(ins: &Inserter, base: &Path, out: &Path) -> usize {
    let mut objects = 0;
    for line in read_insertions(out).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let (points, labels) = labelled_scan(base, seq, id);
        let before = (points.clone(), labels.clone());
        let got = ins
            .insert(&points, &labels, DrawKey::Scan { sequence: seq, id }, None)
            .unwrap();
        assert_eq!((points, labels), before, "the input is not changed");
        let o = out.join("sequences").join(seq);
        let want_bin = std::fs::read(o.join(format!("velodyne/{id}.bin"))).unwrap();
        let want_label = std::fs::read(o.join(format!("labels/{id}.label"))).unwrap();
        assert!(
            scan_bytes(&got.points) == want_bin,
            "{seq}/{id}: scan bytes"
        );
        assert!(label_bytes(&got.labels) == want_label, "{seq}/{id}: labels");
        assert_eq!(got.objects, line.objects, "{seq}/{id}: records");
        assert_eq!(got.failures, line.failures, "{seq}/{id}: failures");
        assert_eq!(
            line.base_points - got.removed.len()
                + got.objects.iter().map(|o| o.points).sum::<usize>(),
            line.points,
            "{seq}/{id}: removed points"
        );
        assert!(got.removed.windows(2).all(|w| w[0] < w[1]));
        objects += got.objects.len();
    }
    objects
}

#[test]
fn a_scan_key_gives_generates_bytes_in_every_mode() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 6);
    for (mode, name, effects) in [
        (SamplingMode::RangeImage, "range-image", "none"),
        (SamplingMode::Raycast, "raycast", "none"),
        (SamplingMode::RaycastMoving, "raycast-moving", "none"),
        (SamplingMode::RaycastMoving, "raycast-moving", "scan"),
        (
            SamplingMode::RaycastMoving,
            "raycast-moving",
            "scan-objects",
        ),
    ] {
        let out = dir.path().join(format!("{name}-{effects}"));
        let mut args = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
        args.extend([
            "--seed",
            "5",
            "--sampling",
            name,
            "--sensor-effects",
            effects,
        ]);
        args.extend(["--jobs", "2"]);
        run_ok(&args);
        let effects: SensorEffects = effects.parse().unwrap();
        let opts = InserterOptions {
            seed: Some(5),
            sampling: sampling(mode, effects),
            ..Default::default()
        };
        let ins = kitti_multi(&modelnet, opts);
        let objects = assert_equals_generate(&ins, &base, &out);
        assert!(objects >= 2, "{name}: only {objects} objects");
    }
}

#[test]
fn a_list_of_the_trees_mesh_files_is_the_tree() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 4);
    let out = dir.path().join("out");
    let mut args = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
    args.extend(["--seed", "2"]);
    run_ok(&args);
    // Every mesh file of the tree, listed in reverse order.
    let mut files: Vec<PathBuf> = snapshot(&modelnet)
        .into_keys()
        .map(|p| modelnet.join(p))
        .collect();
    files.reverse();
    let opts = InserterOptions {
        seed: Some(2),
        ..Default::default()
    };
    let ins = inserter("semantickitti-ood", "multi", MeshSource::Files(files), opts);
    assert!(assert_equals_generate(&ins, &base, &out) > 0);
    // A file that is no mesh, or is missing, is named.
    for bad in [
        base.join("sequences/08/velodyne/000000.bin"),
        dir.path().join("gone.off"),
    ] {
        let e = refusal(
            MeshSource::Files(vec![bad.clone()]),
            InserterOptions::default(),
        );
        assert!(e.contains(bad.to_str().unwrap()), "{e}");
    }
}

fn first_scan(base: &Path) -> (Vec<[f32; 4]>, Vec<lidar_ood::io::Label>) {
    let b = base.join("sequences/08");
    read_labeled_scan(
        &b.join("velodyne/000000.bin"),
        &b.join("labels/000000.label"),
    )
    .unwrap()
}

#[test]
fn a_callers_key_draws_one_reproducible_insertion_per_key() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 1);
    let (points, labels) = first_scan(&base);
    let opts = InserterOptions {
        anomalous_fraction: Some(1.0),
        ..Default::default()
    };
    let ins = kitti_multi(&modelnet, opts);
    let draw = |k| ins.insert(&points, &labels, DrawKey::Key(k), None).unwrap();
    let bytes = |i: &Insertion| {
        (
            scan_bytes(&i.points).to_vec(),
            label_bytes(&i.labels).to_vec(),
        )
    };
    // The same key, again and from another thread, gives the same bytes.
    let a = draw(7);
    assert_eq!(bytes(&a), bytes(&draw(7)));
    let other_thread = std::thread::scope(|s| s.spawn(|| draw(7)).join().unwrap());
    assert_eq!(bytes(&a), bytes(&other_thread));
    // Every scan gets objects at anomalous_fraction 1, and the keys draw different ones.
    let draws: Vec<Insertion> = (0..8).map(draw).collect();
    assert!(draws
        .iter()
        .all(|d| !d.objects.is_empty() || !d.failures.is_empty()));
    let distinct: std::collections::BTreeSet<_> = draws.iter().map(bytes).collect();
    assert_eq!(distinct.len(), 8, "eight keys, eight draws");
    // The anomaly label and instance ids above the scan's own.
    let max_instance = labels.iter().map(|l| l.instance()).max().unwrap();
    for d in &draws {
        for (o, l) in d
            .labels
            .iter()
            .enumerate()
            .filter(|(_, l)| l.semantic() == 2)
        {
            assert!(l.instance() > max_instance, "point {o}: {l:?}");
        }
    }
    // No key gives a scan's stream: key 0 is not scan 08/000000's draw.
    let scan = ins
        .insert(
            &points,
            &labels,
            DrawKey::Scan {
                sequence: "08",
                id: "000000",
            },
            None,
        )
        .unwrap();
    assert_ne!(bytes(&scan), bytes(&draw(0)));
}

#[test]
fn a_class_subset_draws_only_those_classes() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 1);
    let (points, labels) = first_scan(&base);
    let keep = vec!["chair".to_string(), "lamp".to_string()];
    let opts = InserterOptions {
        classes: Some(keep.clone()),
        anomalous_fraction: Some(1.0),
        ..Default::default()
    };
    let ins = kitti_multi(&modelnet, opts);
    assert_eq!(
        ins.models().by_class.keys().cloned().collect::<Vec<_>>(),
        keep
    );
    let mut seen = 0;
    for k in 0..12 {
        let d = ins.insert(&points, &labels, DrawKey::Key(k), None).unwrap();
        for o in &d.objects {
            assert!(keep.contains(&o.class), "{}", o.class);
            seen += 1;
        }
    }
    assert!(seen > 0);
    for (names, says) in [
        (vec!["car".to_string()], "excluded from insertion"),
        (vec!["spaceship".to_string()], "not in the class table"),
        (vec![], "the class list is empty"),
    ] {
        let opts = InserterOptions {
            classes: Some(names),
            ..Default::default()
        };
        let e = refusal(MeshSource::Tree(modelnet.clone()), opts);
        assert!(e.contains("classes:") && e.contains(says), "{e}");
    }
}

#[test]
fn what_is_not_a_scan_is_refused_and_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 1);
    let (points, labels) = first_scan(&base);
    let ins = kitti_multi(&modelnet, InserterOptions::default());
    let err = |p: &[[f32; 4]], l: &[lidar_ood::io::Label]| {
        ins.insert(p, l, DrawKey::Key(1), None)
            .err()
            .unwrap()
            .to_string()
    };
    assert!(err(&points, &labels[1..]).contains(&format!(
        "{} labels for {} points",
        labels.len() - 1,
        points.len()
    )));
    let mut nan = points.clone();
    nan[17][1] = f32::NAN;
    assert!(err(&nan, &labels).contains("point 17 has a non-finite value"));
    assert!(err(&[], &[]).contains("no point"));
    // In a raycast mode a scan must show its rings: one shuffled, its heights smeared, does not.
    let opts = InserterOptions {
        sampling: sampling(SamplingMode::Raycast, SensorEffects::None),
        anomalous_fraction: Some(1.0),
        ..Default::default()
    };
    let rc = kitti_multi(&modelnet, opts);
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by_key(|&i| (i * 7919) % points.len());
    let shuffled: Vec<[f32; 4]> = (order.iter())
        .map(|&i| {
            let [x, y, z, r] = points[i];
            [x, y, z + 0.3 * ((i * 2654435761) % 1000) as f32 / 1000.0, r]
        })
        .collect();
    let shuffled_labels: Vec<_> = order.iter().map(|&i| labels[i]).collect();
    let e = rc
        .insert(&shuffled, &shuffled_labels, DrawKey::Key(1), None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("ring"), "{e}");
}

#[test]
fn on_the_real_kitti_scans_a_scan_key_gives_generates_bytes() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let (base, modelnet) = (real.join("semantickitti"), real.join("modelnet"));
    for (mode, name) in [
        (SamplingMode::RangeImage, "range-image"),
        (SamplingMode::RaycastMoving, "raycast-moving"),
    ] {
        let out = dir.path().join(name);
        generate_real(&manifest, &real, "multi", &out, &["--sampling", name]);
        let opts = InserterOptions {
            sampling: sampling(mode, SensorEffects::None),
            ..Default::default()
        };
        let ins = inserter(
            s(&manifest),
            "multi",
            MeshSource::Tree(modelnet.clone()),
            opts,
        );
        assert!(assert_equals_generate(&ins, &base, &out) > 0, "{name}");
    }
}

/// SemanticPOSS's and nuScenes's layouts: the scans as `generate` lists them (POSS with its
/// `.tag` grids, which the raycast mode reads), each inserted again with its tag.
#[test]
fn other_layouts_and_their_tags_give_generates_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    for (sensor, manifest, sequence) in [
        ("semanticposs", "semanticposs-ood", "02"),
        ("nuscenes", "nuscenes-ood", "0003"),
    ] {
        let base = dir.path().join(format!("{sensor}-base"));
        write_synthetic_base(&base, sensor, 8);
        let out = dir.path().join(sensor);
        let mut args = generate_cmd(manifest, "multi", &base, &modelnet, &out);
        args.extend([
            "--sequences",
            sequence,
            "--sampling",
            "raycast",
            "--seed",
            "3",
        ]);
        run_ok(&args);
        let m = Manifest::load(manifest).unwrap();
        let layout = m.file.base.layout;
        let opts = InserterOptions {
            seed: Some(3),
            sampling: sampling(SamplingMode::Raycast, SensorEffects::None),
            ..Default::default()
        };
        let ins = Inserter::new(m, "multi", &MeshSource::Tree(modelnet.clone()), opts).unwrap();
        let lines = read_insertions(&out).unwrap();
        let scans = lidar_ood::layout::list_scans(&base, layout, None).unwrap();
        assert_eq!(scans.len(), lines.len());
        let mut objects = 0;
        for (s, line) in scans.iter().zip(&lines) {
            assert_eq!(s.key(), line.scan);
            assert_eq!(s.tag.is_some(), sensor == "semanticposs", "{sensor}");
            let (points, labels) = read_labeled_scan(&s.scan, &s.labels).unwrap();
            let key = DrawKey::Scan {
                sequence: &s.sequence,
                id: &s.id,
            };
            let got = ins.insert(&points, &labels, key, s.tag.as_deref()).unwrap();
            let o = out.join("sequences").join(&s.sequence);
            let want = std::fs::read(o.join(format!("velodyne/{}.bin", s.id))).unwrap();
            assert!(scan_bytes(&got.points) == want, "{sensor} {}", s.key());
            assert_eq!(got.objects, line.objects);
            objects += got.objects.len();
        }
        assert!(objects > 0, "{sensor}: no object");
    }
}
