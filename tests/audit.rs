//! `lidar-ood audit` (issue "No shortcuts"): rules of one line that look only at what the
//! sensor writes, scored as methods. On the generator's output of real KITTI scans they must
//! not find the objects by intensity value or file position; on a dataset with the old
//! shortcuts planted back (objects appended last, intensities off the 0.01 grid) they must.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::io::{read_labeled_scan, write_labels, write_scan};
use serde_json::Value;

/// A base of `n` scans cycling the two real SemanticKITTI scans (each copy its own id, so its
/// own draws).
fn real_base(real: &Path, root: &Path, n: usize) -> PathBuf {
    let from = real.join("semantickitti/sequences/00");
    let base = root.join("base");
    for sub in ["velodyne", "labels"] {
        std::fs::create_dir_all(base.join("sequences/00").join(sub)).unwrap();
    }
    for i in 0..n {
        for (sub, ext) in [("velodyne", "bin"), ("labels", "label")] {
            std::fs::copy(
                from.join(sub).join(format!("{:06}.{ext}", i % 2)),
                base.join(format!("sequences/00/{sub}/{i:06}.{ext}")),
            )
            .unwrap();
        }
    }
    base
}

fn audit_json(dataset: &Path, extra: &[&str]) -> Value {
    let json = dataset.with_extension("audit.json");
    let mut a = vec!["audit", "--dataset", s(dataset), "--json", s(&json)];
    a.extend_from_slice(extra);
    let out = run_ok(&a);
    assert!(out.contains("intensity-rarity"), "{out}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

fn detector<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["detectors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["name"] == name)
        .unwrap_or_else(|| panic!("no detector {name}"))
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} of {v}"))
}

/// Move every anomaly point of each scan to the end of its file, object by object, and put its
/// intensity off the 0.01 grid: the dataset as the generator wrote it before this issue.
fn plant_shortcuts(dataset: &Path) {
    for line in lidar_ood::dataset::read_insertions(dataset).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let dir = dataset.join("sequences").join(seq);
        let (bin, label) = (
            dir.join(format!("velodyne/{id}.bin")),
            dir.join(format!("labels/{id}.label")),
        );
        let (points, labels) = read_labeled_scan(&bin, &label).unwrap();
        let (mut p, mut l) = (Vec::new(), Vec::new());
        let (mut op, mut ol) = (Vec::new(), Vec::new());
        for (q, m) in points.into_iter().zip(labels) {
            if m.semantic() == 2 {
                op.push([q[0], q[1], q[2], q[3] + 0.001_234_5]);
                ol.push(m);
            } else {
                p.push(q);
                l.push(m);
            }
        }
        p.extend(op);
        l.extend(ol);
        write_scan(&bin, &p).unwrap();
        write_labels(&label, &l).unwrap();
    }
}

#[test]
fn no_trivial_rule_finds_the_objects_of_real_kitti_scans_by_value_or_order_but_planted_ones_do() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let base = real_base(&real, dir.path(), 12);
    let manifest = real_class_manifest(dir.path(), 1.0);
    let modelnet = real.join("modelnet");
    for mode in ["range-image", "raycast", "raycast-moving"] {
        let out = dir.path().join(mode);
        let mut a = generate_cmd(s(&manifest), "multi", &base, &modelnet, &out);
        a.extend(["--sequences", "00", "--sampling", mode]);
        run_ok(&a);
        // Read back by ring unfolding, an output scan has its base's rings.
        let base_sensor = lidar_ood::rings::estimate(
            &lidar_ood::io::read_scan(&base.join("sequences/00/velodyne/000000.bin")).unwrap(),
        )
        .unwrap();
        let scan = lidar_ood::io::read_scan(&out.join("sequences/00/velodyne/000000.bin")).unwrap();
        let sensor = lidar_ood::rings::estimate(&scan).unwrap();
        assert_eq!(sensor.rings.len(), 64, "{mode}");
        for (a, b) in sensor.rings.iter().zip(&base_sensor.rings) {
            assert!(
                (a.elevation_deg - b.elevation_deg).abs() < 0.02,
                "{mode}: ring at {} read back at {}",
                b.elevation_deg,
                a.elevation_deg
            );
        }
        let report = audit_json(&out, &[]);
        let chance = num(&report, "chance_ap");
        eprintln!("{mode}: chance AP {chance:.2} %");
        for d in report["detectors"].as_array().unwrap() {
            eprintln!(
                "  {:<24} AUROC {:>6.2} AP {:>6.2}",
                d["name"].as_str().unwrap(),
                num(d, "auroc"),
                num(d, "ap")
            );
        }
        assert!(chance < 1.0, "{mode}: anomaly share {chance} %");
        // The two detectors: at most 2 % AP (chance is well under 1 %), and no longer
        // near-perfect. (Their AUROC is not yet at the 60: the object intensities'
        // distribution and the objects standing on the lower rings still tell, see README.)
        for name in ["intensity-rarity", "file-position"] {
            let d = detector(&report, name);
            assert!(num(d, "ap") <= 2.0, "{mode}: {name} {d}");
            assert!(num(d, "auroc") <= 75.0, "{mode}: {name} {d}");
        }
        if mode == "raycast" {
            // The shortcuts planted back are found at once.
            plant_shortcuts(&out);
            let planted = audit_json(&out, &[]);
            let rare = detector(&planted, "intensity-rarity");
            assert!(
                num(rare, "auroc") > 95.0 && num(rare, "ap") > 20.0,
                "{rare}"
            );
            let last = detector(&planted, "file-position");
            assert!(num(last, "auroc") > 95.0, "{last}");
            let step = detector(&planted, "intensity-step");
            assert!(num(step, "auroc") > 95.0, "{step}");
        }
    }
}

/// Each detector is a method like any other: written with --write-predictions, `lidar-ood
/// score` gives the audit's numbers.
#[test]
fn the_detectors_are_scored_as_methods_are() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 8);
    let out = dir.path().join("out");
    run_ok(&generate_cmd(
        "semantickitti-ood",
        "multi",
        &base,
        &modelnet,
        &out,
    ));
    let preds = dir.path().join("preds");
    let report = audit_json(&out, &["--write-predictions", s(&preds)]);
    for name in ["file-position", "smoothness"] {
        let d = detector(&report, name);
        let json = dir.path().join(format!("{name}.json"));
        run_ok(&[
            "score",
            "--dataset",
            s(&out),
            "--predictions",
            s(&preds.join(name)),
            "--json",
            s(&json),
        ]);
        let scored: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let m = &scored["methods"][0];
        if d["direction"] == 1 {
            for key in ["auroc", "ap", "fpr95"] {
                assert_eq!(m[key], d[key], "{name} {key}: score {m}, audit {d}");
            }
        } else {
            // Scored the other way round: the ROC flips.
            let (a, b) = (num(m, "auroc"), num(d, "auroc"));
            assert!((a + b - 100.0).abs() < 1e-6, "{name}: {a} and {b}");
        }
    }
}
