//! The built-in synthetic world end to end: `demo`, and the three synthetic sensors through
//! `generate` with the real manifests.

mod common;

use common::*;
use lidar_ood::manifest::Manifest;
use lidar_ood::synth::{meshes::write_modelnet_tree, write_base_dataset, SensorProfile};

#[test]
fn demo_outputs_pass_the_generator_and_scorer_checks() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let text = run_ok(&["demo", "--out", s(&out), "--scans", "15"]);
    for needle in [
        "SemanticKITTI-OoD single",
        "SemanticKITTI-OoD multi",
        "random",
        "height",
        "objects per scan",
        "figures (single against multi)",
        "trivial detector",
        "intensity-rarity",
        "AUROC",
        "Rerun recording",
    ] {
        assert!(
            text.contains(needle),
            "demo output lacks {needle:?}:\n{text}"
        );
    }
    let m = Manifest::load("semantickitti-ood").unwrap();
    let mut placed = 0;
    for split in ["single", "multi"] {
        placed += check_dataset(
            &m,
            split,
            &out.join("base"),
            &out.join(format!("semantickitti-ood-{split}")),
        );
    }
    assert!(placed >= 3, "{placed} objects in the demo");
    assert!(out.join("demo.rrd").metadata().unwrap().len() > 1000);
    for f in [
        "anomaly-density",
        "points-per-object",
        "object-distance",
        "range-image",
    ] {
        let p = out.join("figures").join(format!("{f}.png"));
        assert!(p.metadata().unwrap().len() > 5000, "{}", p.display());
    }
}

#[test]
fn synthetic_poss_and_nuscenes_run_through_their_manifests() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = dir.path().join("modelnet");
    let classes: Vec<String> = lidar_ood::manifest::ClassTable::builtin()
        .classes
        .iter()
        .map(|c| c.name.clone())
        .collect();
    write_modelnet_tree(&modelnet, &classes, 1).unwrap();
    for (sensor, manifest, extra, beams) in [
        ("semanticposs", "semanticposs-ood", None, 40usize),
        ("nuscenes", "nuscenes-ood", Some("0003"), 32),
    ] {
        let profile = SensorProfile::builtin(sensor).unwrap();
        assert_eq!(profile.elevations_deg().len(), beams);
        let base = dir.path().join(sensor);
        write_base_dataset(&base, &profile, 6, 4).unwrap();
        let out = dir.path().join(format!("{sensor}-out"));
        let mut args = generate_cmd(manifest, "multi", &base, &modelnet, &out);
        args.extend(["--seed", "5"]);
        if let Some(seq) = extra {
            args.extend(["--sequences", seq]);
        }
        let summary = run_ok(&args);
        assert!(summary.contains("6 scans"), "{summary}");
        let m = Manifest::load(manifest).unwrap();
        let placed = check_dataset(&m, "multi", &base, &out);
        assert!(placed >= 1, "{sensor}: no object placed in 6 multi scans");
        let ds = lidar_ood::dataset::DatasetJson::read(&out).unwrap();
        assert_eq!(ds.anomaly_label, m.file.anomaly_label);
    }
    // The nuScenes anomaly is 100, not 2 (which is human.pedestrian.adult there).
    assert_eq!(
        Manifest::load("nuscenes-ood").unwrap().file.anomaly_label,
        100
    );
    // The POSS base carries its tag folder, so the layout is recognised.
    assert_eq!(
        lidar_ood::layout::detect_layout(&dir.path().join("semanticposs")),
        lidar_ood::manifest::BaseLayout::Semanticposs
    );
}
