//! `lidar-ood generate`: the protocol's fidelity invariants, statistics, determinism, bad input.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::generate::place::Footprint;
use lidar_ood::generate::project::Projection;
use lidar_ood::io::{read_labeled_scan, Label};
use lidar_ood::manifest::Manifest;

/// Check every protocol invariant of one generated scan against its base scan.
fn check_scan(
    m: &Manifest,
    split: &str,
    base: (&Path, &Path),
    out: (&Path, &Path),
    line: &serde_json::Value,
) -> usize {
    let (bp, bl) = read_labeled_scan(base.0, base.1).unwrap();
    let (op, ol) = read_labeled_scan(out.0, out.1).unwrap();
    let anomaly = m.file.anomaly_label;
    let proj = Projection::new(&m.file.sensor);
    let objects = line["objects"].as_array().unwrap();
    let n_obj: usize = objects
        .iter()
        .map(|o| o["points"].as_u64().unwrap() as usize)
        .sum();
    let n_keep = op.len() - n_obj;
    // Object points come last and carry the anomaly label; nothing before them does.
    assert!(ol[..n_keep].iter().all(|l| l.semantic() != anomaly));
    assert!(ol[n_keep..].iter().all(|l| l.semantic() == anomaly));
    // Surviving scan points: the base points in order, byte for byte, with their labels.
    let mut removed = vec![true; bp.len()];
    let mut j = 0;
    for (p, l) in op[..n_keep].iter().zip(&ol[..n_keep]) {
        while j < bp.len() && (bp[j].map(f32::to_bits) != p.map(f32::to_bits) || bl[j] != *l) {
            j += 1;
        }
        assert!(
            j < bp.len(),
            "output point {p:?} is not a base point in order"
        );
        removed[j] = false;
        j += 1;
    }
    // Fresh instance ids, one per object, above every base instance.
    let max_inst = bl.iter().map(|l| l.instance()).max().unwrap_or(0);
    let mut start = n_keep;
    let mut object_cells: BTreeMap<usize, f64> = BTreeMap::new();
    let (imin, imax) = bp
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
            (a.min(p[3]), b.max(p[3]))
        });
    let mut seen_inst = BTreeSet::new();
    for o in objects {
        let n = o["points"].as_u64().unwrap() as usize;
        assert!(
            n >= m.file.placement.min_visible_points
                || n + 2 >= m.file.placement.min_visible_points
        );
        let inst = o["instance"].as_u64().unwrap() as u16;
        assert!(inst > max_inst && seen_inst.insert(inst));
        let class = m
            .classes
            .get(o["class"].as_str().unwrap())
            .expect("a table class");
        let size = o["size_m"].as_f64().unwrap();
        assert!(
            size >= class.size_m[0] && size <= class.size_m[1],
            "{} size {size}",
            class.name
        );
        let mut last_cell = None;
        for k in start..start + n {
            assert_eq!(ol[k], Label::new(anomaly, inst));
            let p = op[k];
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            assert!(
                x.hypot(y) <= m.file.placement.radius_m,
                "object point beyond the radius"
            );
            assert!(
                p[3] >= imin.max(0.0) && p[3] <= imax,
                "intensity {} outside the scan's {imin}..{imax}",
                p[3]
            );
            let (cell, r) = proj.cell(x, y, z);
            // On the beam of its cell: re-projecting the cell at the point's range gives the point.
            let q = proj.reproject(cell, r);
            assert!(
                (q[0] - x).abs() + (q[1] - y).abs() + (q[2] - z).abs() < 1e-5 * r.max(1.0),
                "off-beam point {p:?}"
            );
            assert!(
                object_cells.insert(cell, r).is_none(),
                "two object points in one cell"
            );
            assert!(
                last_cell.is_none_or(|c| c < cell),
                "object points not in row-major cell order"
            );
            last_cell = Some(cell);
        }
        // Stands on allowed surface, clear of everything else.
        let fp = Footprint {
            cx: o["pose"]["x"].as_f64().unwrap(),
            cy: o["pose"]["y"].as_f64().unwrap(),
            yaw: o["pose"]["yaw"].as_f64().unwrap(),
            hx: o["half_extent_m"][0].as_f64().unwrap(),
            hy: o["half_extent_m"][1].as_f64().unwrap(),
            height: o["height_m"].as_f64().unwrap(),
        };
        let g: Vec<f64> = o["ground"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let surfaces = &m.split(split).unwrap().surfaces;
        let allowed_learning: Vec<usize> = surfaces.iter().map(|&s| m.labels.learning(s)).collect();
        let mut under = 0;
        for (p, l) in bp.iter().zip(&bl) {
            let (lx, ly) = fp.local(p[0] as f64, p[1] as f64);
            if lx.abs() > fp.hx || ly.abs() > fp.hy {
                continue;
            }
            let h = p[2] as f64 - (g[0] * p[0] as f64 + g[1] * p[1] as f64 + g[2]);
            if h >= -0.1 && h <= fp.height {
                let ok = surfaces.contains(&l.semantic())
                    || allowed_learning.contains(&m.labels.learning(l.semantic()));
                assert!(
                    ok,
                    "scan point of class {} inside the object's box",
                    l.semantic()
                );
                under += (h < 0.1) as usize;
            }
        }
        let _ = under;
        start += n;
    }
    for (a, oa) in objects.iter().enumerate() {
        for ob in &objects[a + 1..] {
            let f = |o: &serde_json::Value| Footprint {
                cx: o["pose"]["x"].as_f64().unwrap(),
                cy: o["pose"]["y"].as_f64().unwrap(),
                yaw: o["pose"]["yaw"].as_f64().unwrap(),
                hx: o["half_extent_m"][0].as_f64().unwrap(),
                hy: o["half_extent_m"][1].as_f64().unwrap(),
                height: 0.0,
            };
            assert!(!f(oa).overlaps(&f(ob), 0.0), "object footprints overlap");
        }
    }
    // Occlusion: a base point is removed exactly when an object won its cell, and then it
    // lies behind the object point.
    for (k, p) in bp.iter().enumerate() {
        let (cell, r) = proj.cell_of_point(p);
        match object_cells.get(&cell) {
            Some(&obj_r) => {
                assert!(removed[k], "scan point kept in an object-won cell");
                assert!(
                    r + 1e-4 >= obj_r,
                    "removed scan point at {r} was in front of the object at {obj_r}"
                );
            }
            None => assert!(!removed[k], "scan point removed outside the object's cells"),
        }
    }
    objects.len()
}

fn check_dataset(m: &Manifest, split: &str, base_root: &Path, out: &Path) -> usize {
    let lines = lidar_ood::generate::read_insertions(out).unwrap();
    let mut total = 0;
    for line in &lines {
        let key = line["scan"].as_str().unwrap();
        let (seq, id) = key.split_once('/').unwrap();
        let b = base_root.join("sequences").join(seq);
        let o = out.join("sequences").join(seq);
        total += check_scan(
            m,
            split,
            (
                &b.join(format!("velodyne/{id}.bin")),
                &b.join(format!("labels/{id}.label")),
            ),
            (
                &o.join(format!("velodyne/{id}.bin")),
                &o.join(format!("labels/{id}.label")),
            ),
            line,
        );
    }
    total
}

#[test]
fn real_scans_get_objects_on_the_real_road() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let m = Manifest::load(s(&manifest)).unwrap();
    let base = real.join("semantickitti");
    let mut placed = 0;
    for (split, seed) in [
        ("single", "1"),
        ("multi", "2"),
        ("multi", "3"),
        ("multi", "4"),
    ] {
        let out = dir.path().join(format!("out-{split}-{seed}"));
        let summary = run_ok(&[
            "generate",
            "--manifest",
            s(&manifest),
            "--split",
            split,
            "--base",
            s(&base),
            "--modelnet",
            s(&real.join("modelnet")),
            "--out",
            s(&out),
            "--sequences",
            "00",
            "--limit",
            "2",
            "--seed",
            seed,
        ]);
        assert!(summary.contains("2 scans"), "{summary}");
        placed += check_dataset(&m, split, &base, &out);
        let ds: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).unwrap())
                .unwrap();
        assert_eq!(ds["anomaly_label"], 2);
        let sums = std::fs::read_to_string(out.join("SHA256SUMS")).unwrap();
        assert_eq!(sums.lines().count(), 6, "{sums}");
        assert!(!out.join("sequences/00/velodyne/000003.bin").exists());
    }
    assert!(
        placed >= 5,
        "only {placed} objects placed on the real scans"
    );
}

fn synthetic_inputs(root: &Path, scans: usize) -> (PathBuf, PathBuf) {
    let profile = lidar_ood::synth::SensorProfile::builtin("semantickitti").unwrap();
    let base = root.join("base");
    lidar_ood::synth::write_base_dataset(&base, &profile, scans, 11).unwrap();
    let classes: Vec<String> = lidar_ood::manifest::ClassTable::builtin()
        .classes
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let modelnet = root.join("modelnet");
    lidar_ood::synth::meshes::write_modelnet_tree(&modelnet, &classes, 2).unwrap();
    (base, modelnet)
}

fn generate_args<'a>(
    base: &'a Path,
    modelnet: &'a Path,
    out: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut a = vec![
        "generate",
        "--manifest",
        "semantickitti-ood",
        "--split",
        "multi",
        "--base",
        s(base),
        "--modelnet",
        s(modelnet),
        "--out",
        s(out),
        "--seed",
        "7",
    ];
    a.extend_from_slice(extra);
    a
}

#[test]
fn synthetic_run_is_deterministic_resumable_and_pinned() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 10);
    let one = dir.path().join("one");
    run_ok(&generate_args(&base, &modelnet, &one, &["--jobs", "1"]));
    let sums = std::fs::read_to_string(one.join("SHA256SUMS")).unwrap();
    let two = dir.path().join("two");
    run_ok(&generate_args(&base, &modelnet, &two, &["--jobs", "2"]));
    assert_eq!(
        sums,
        std::fs::read_to_string(two.join("SHA256SUMS")).unwrap(),
        "1 vs 2 threads"
    );
    let sharded = dir.path().join("sharded");
    let first = run_ok(&generate_args(
        &base,
        &modelnet,
        &sharded,
        &["--shard", "1/2"],
    ));
    assert!(
        first.contains("not finalized") && !sharded.join("SHA256SUMS").exists(),
        "{first}"
    );
    run_ok(&generate_args(
        &base,
        &modelnet,
        &sharded,
        &["--shard", "0/2"],
    ));
    assert_eq!(
        sums,
        std::fs::read_to_string(sharded.join("SHA256SUMS")).unwrap(),
        "2 shards"
    );
    // Every listed file has the listed hash.
    for line in sums.lines() {
        let (h, p) = line.split_once("  ").unwrap();
        let bytes = std::fs::read(one.join(p)).unwrap();
        assert_eq!(
            lidar_ood::manifest::hex(&<sha2::Sha256 as sha2::Digest>::digest(&bytes)),
            h,
            "{p}"
        );
    }
    // Resume: only the scan whose record is gone is redone, with the same bytes.
    std::fs::remove_file(one.join(".lidar-ood/records/08/000004.json")).unwrap();
    std::fs::remove_file(one.join("sequences/08/velodyne/000004.bin")).unwrap();
    let again = run_ok(&generate_args(&base, &modelnet, &one, &[]));
    assert!(again.contains("1 generated, 9 resumed"), "{again}");
    assert_eq!(
        sums,
        std::fs::read_to_string(one.join("SHA256SUMS")).unwrap()
    );
    // The invariants hold on the synthetic run too.
    let m = Manifest::load("semantickitti-ood").unwrap();
    let placed = check_dataset(&m, "multi", &base, &one);
    assert!(placed >= 3, "{placed} objects");
    // Golden: a change to the output bytes must be deliberate (LIDAR_OOD_BLESS=1 rewrites it).
    let golden =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("golden/generate-synthetic-multi.sha256sums");
    if std::env::var("LIDAR_OOD_BLESS").as_deref() == Ok("1") {
        std::fs::write(&golden, &sums).unwrap();
    }
    assert_eq!(
        sums,
        std::fs::read_to_string(&golden).expect("golden file present"),
        "output differs from golden/"
    );
}

#[test]
fn draws_follow_the_split_probabilities() {
    use lidar_ood::generate::models::MeshCache;
    use lidar_ood::generate::rng::scan_stream;
    use lidar_ood::generate::sample::draw_objects;
    let dir = tempfile::tempdir().unwrap();
    let classes: Vec<String> = lidar_ood::manifest::ClassTable::builtin()
        .classes
        .iter()
        .map(|c| c.name.clone())
        .collect();
    lidar_ood::synth::meshes::write_modelnet_tree(dir.path(), &classes, 3).unwrap();
    let m = Manifest::load("semantickitti-ood").unwrap();
    let cache =
        MeshCache::new(lidar_ood::modelnet::ModelIndex::scan(dir.path(), &m.classes).unwrap());
    let n = 20_000usize;
    for (split, frac) in [("single", 0.4), ("multi", 0.6)] {
        let rules = m.split(split).unwrap();
        let mut anomalous = 0usize;
        let mut counts = [0usize; 4];
        let mut per_class: BTreeMap<String, usize> = BTreeMap::new();
        let mut yaw_quadrants = [0usize; 4];
        for i in 0..n {
            let mut rng = scan_stream(1, &m.file.name, split, "08", &format!("{i:06}"));
            let d = draw_objects(rules, &m.classes, &cache, &mut rng);
            if d.is_empty() {
                continue;
            }
            anomalous += 1;
            counts[d.len() - 1] += 1;
            for o in &d {
                *per_class.entry(o.class.clone()).or_default() += 1;
                let c = m.classes.get(&o.class).unwrap();
                assert!(o.size_m >= c.size_m[0] && o.size_m <= c.size_m[1]);
                assert!(o.model < 3);
                yaw_quadrants[(o.yaw / std::f64::consts::FRAC_PI_2) as usize] += 1;
            }
        }
        // 5 sigma of a binomial proportion.
        let tol = |p: f64, k: usize| 5.0 * (p * (1.0 - p) / k as f64).sqrt();
        let f = anomalous as f64 / n as f64;
        assert!(
            (f - frac).abs() < tol(frac, n),
            "{split}: anomalous fraction {f}"
        );
        for (k, p) in rules.object_count_probs.iter().enumerate() {
            let q = counts[k] as f64 / anomalous as f64;
            assert!(
                (q - p).abs() < tol(*p, anomalous) + 1e-12,
                "{split}: P({} objects) = {q}, want {p}",
                k + 1
            );
        }
        // Uniform over the 29 classes: chi-square with 28 dof stays well under 70 (p ~ 1e-5).
        let total: usize = per_class.values().sum();
        assert_eq!(per_class.len(), 29);
        let e = total as f64 / 29.0;
        let chi2: f64 = per_class
            .values()
            .map(|&o| (o as f64 - e).powi(2) / e)
            .sum();
        assert!(chi2 < 70.0, "{split}: class chi2 {chi2}");
        let eq = total as f64 / 4.0;
        assert!(
            yaw_quadrants
                .iter()
                .all(|&q| (q as f64 - eq).abs() < 5.0 * (eq * 0.75).sqrt()),
            "{yaw_quadrants:?}"
        );
    }
}

#[test]
fn generate_rejects_bad_input_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 2);
    // A class with no model.
    std::fs::remove_dir_all(modelnet.join("xbox")).unwrap();
    let out = dir.path().join("out");
    let e = run_err(&generate_args(&base, &modelnet, &out, &[]));
    assert!(e.contains("xbox") && e.contains("no model"), "{e}");
    assert!(!out.join("SHA256SUMS").exists());
    let classes = vec!["xbox".to_string()];
    lidar_ood::synth::meshes::write_modelnet_tree(&modelnet, &classes, 2).unwrap();
    // A missing label file.
    let lab = base.join("sequences/08/labels/000001.label");
    let saved = std::fs::read(&lab).unwrap();
    std::fs::remove_file(&lab).unwrap();
    let e = run_err(&generate_args(&base, &modelnet, &out, &[]));
    assert!(e.contains("000001.label"), "{e}");
    // A label file of the wrong length.
    std::fs::write(&lab, &saved[..saved.len() - 4]).unwrap();
    let e = run_err(&generate_args(&base, &modelnet, &out, &[]));
    assert!(e.contains("000001.label") && e.contains("points"), "{e}");
    std::fs::write(&lab, &saved).unwrap();
    // Every model malformed: whichever is selected, the run names it.
    for class in std::fs::read_dir(&modelnet).unwrap().flatten() {
        for f in std::fs::read_dir(class.path().join("train"))
            .unwrap()
            .flatten()
        {
            std::fs::write(f.path(), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
        }
    }
    let mut failed = 0;
    for seed in ["1", "2", "3", "4", "5", "6"] {
        let out2 = dir.path().join(format!("out-{seed}"));
        let args = [
            "generate",
            "--manifest",
            "semantickitti-ood",
            "--split",
            "multi",
            "--base",
            s(&base),
            "--modelnet",
            s(&modelnet),
            "--out",
            s(&out2),
            "--seed",
            seed,
        ];
        let o = run(&args);
        if !o.status.success() {
            let e = String::from_utf8_lossy(&o.stderr);
            assert!(
                e.contains(".off") && e.contains("refers to vertex 7"),
                "{e}"
            );
            assert!(!out2.join("SHA256SUMS").exists());
            failed += 1;
        }
    }
    assert!(failed > 0, "no seed selected a (malformed) model");
    // An unknown split.
    let e = run_err(&[
        "generate",
        "--manifest",
        "semantickitti-ood",
        "--split",
        "triple",
        "--base",
        s(&base),
        "--modelnet",
        s(&modelnet),
        "--out",
        s(&out),
    ]);
    assert!(e.contains("triple"), "{e}");
}
