//! `lidar-ood generate`: the protocol's fidelity invariants, statistics, determinism, bad input.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::*;
use lidar_ood::manifest::Manifest;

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
        let summary = generate_real(&manifest, &real, split, &out, &["--seed", seed]);
        assert!(summary.contains("2 scans"), "{summary}");
        placed += check_dataset(&m, split, &base, &out);
        let ds = lidar_ood::dataset::DatasetJson::read(&out).unwrap();
        assert_eq!(ds.anomaly_label, 2);
        assert_eq!(
            (ds.identity.split.as_str(), ds.identity.seed),
            (split, seed.parse().unwrap())
        );
        let sums = std::fs::read_to_string(out.join("SHA256SUMS")).unwrap();
        assert_eq!(sums.lines().count(), 6, "{sums}");
        assert!(!out.join("sequences/00/velodyne/000003.bin").exists());
    }
    assert!(
        placed >= 5,
        "only {placed} objects placed on the real scans"
    );
}

fn generate_args<'a>(
    base: &'a Path,
    modelnet: &'a Path,
    out: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    seeded_args(base, modelnet, out, "7", extra)
}

fn seeded_args<'a>(
    base: &'a Path,
    modelnet: &'a Path,
    out: &'a Path,
    seed: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut a = generate_cmd("semantickitti-ood", "multi", base, modelnet, out);
    a.extend(["--seed", seed]);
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
    // Golden: a change to the output bytes must be deliberate.
    assert_golden("generate-synthetic-multi.sha256sums", &sums);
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
        let o = run(&seeded_args(&base, &modelnet, &out2, seed, &[]));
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
    let e = run_err(&generate_cmd(
        "semantickitti-ood",
        "triple",
        &base,
        &modelnet,
        &out,
    ));
    assert!(e.contains("triple"), "{e}");
    // An output that is a file: named, said to be no folder, and left as it was.
    let file = dir.path().join("out.txt");
    std::fs::write(&file, "notes").unwrap();
    let e = run_err(&generate_args(&base, &modelnet, &file, &[]));
    assert!(e.contains("out.txt") && e.contains("not a folder"), "{e}");
    assert_eq!(std::fs::read(&file).unwrap(), b"notes");
    // No scans at all asked for: refused as an argument, before anything is read.
    let e = run_err(&generate_args(&base, &modelnet, &out, &["--limit", "0"]));
    assert!(e.contains("--limit") && e.contains('0'), "{e}");
}

#[test]
fn only_selected_models_are_parsed() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 6);
    let first = dir.path().join("first");
    run_ok(&generate_args(&base, &modelnet, &first, &[]));
    let used: std::collections::BTreeSet<String> = lidar_ood::dataset::read_insertions(&first)
        .unwrap()
        .iter()
        .flat_map(|l| l.objects.iter().map(|o| o.model.clone()))
        .collect();
    assert!(!used.is_empty());
    // Break every model no scan selected: the run must not notice, byte for byte.
    let mut broken = 0;
    for class in std::fs::read_dir(&modelnet).unwrap().flatten() {
        for f in std::fs::read_dir(class.path().join("train"))
            .unwrap()
            .flatten()
        {
            let rel = f
                .path()
                .strip_prefix(&modelnet)
                .unwrap()
                .display()
                .to_string();
            if !used.contains(&rel) {
                std::fs::write(f.path(), "OFF\nnot a mesh\n").unwrap();
                broken += 1;
            }
        }
    }
    assert!(broken > 40, "{broken}");
    let second = dir.path().join("second");
    run_ok(&generate_args(&base, &modelnet, &second, &[]));
    assert_eq!(
        std::fs::read(first.join("SHA256SUMS")).unwrap(),
        std::fs::read(second.join("SHA256SUMS")).unwrap()
    );
}

#[test]
fn a_run_without_effects_says_how_to_audit_it() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 2);
    let generate = |out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        let o = run(&generate_args(&base, &modelnet, &out, extra));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // The paper's objects are perfect: the user is told how to see what that gives away, on
    // stderr, so that a --json summary stays one document.
    let (stdout, stderr) = generate("paper", &["--json"]);
    let audit = format!(
        "lidar-ood audit --dataset {}",
        dir.path().join("paper").display()
    );
    assert!(
        stderr.contains("--sensor-effects scan") && stderr.contains(&audit),
        "{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON document");
    assert!(summary.is_object(), "{stdout}");
    let (_, stderr) = generate("effects", &["--sensor-effects", "scan"]);
    assert!(!stderr.contains("lidar-ood audit"), "{stderr}");
}
