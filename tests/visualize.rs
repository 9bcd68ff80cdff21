//! `lidar-ood visualize` / `generate --rrd`: recordings decoded with Rerun's own reader.
#![cfg(feature = "rerun")]

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::*;
use rerun::external::arrow::array::Array;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

/// (entity path, component) -> number of instances over the whole recording.
fn decode(rrd: &Path) -> BTreeMap<(String, String), usize> {
    let bytes = std::fs::read(rrd).unwrap();
    let mut out = BTreeMap::new();
    for msg in DecoderApp::decode_lazy(bytes.as_slice()) {
        if let LogMsg::ArrowMsg(_, arrow) = msg.expect("valid rrd") {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let entity = chunk.entity_path().to_string();
            for (id, column) in chunk.components().iter() {
                *out.entry((entity.clone(), id.as_str().to_string()))
                    .or_default() += column.list_array.values().len();
            }
        }
    }
    out
}

#[test]
fn recording_of_a_real_scan_with_an_object_decodes_with_rerun() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let out = dir.path().join("out");
    let rrd = dir.path().join("gen.rrd");
    let text = generate_real(
        &manifest,
        &real,
        "multi",
        &out,
        &["--seed", "2", "--rrd", s(&rrd), "--rrd-every", "1"],
    );
    assert!(text.contains("recorded 2 scans"), "{text}");
    check_recording(dir.path(), &out, &rrd, true);
}

#[test]
fn recording_of_synthetic_scans_decodes_with_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 5);
    let out = dir.path().join("out");
    let rrd = dir.path().join("gen.rrd");
    let mut args = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
    args.extend(["--seed", "7", "--rrd", s(&rrd), "--rrd-every", "1"]);
    let text = run_ok(&args);
    assert!(text.contains("recorded 5 scans"), "{text}");
    check_recording(dir.path(), &out, &rrd, false);
}

/// A recording of every scan of `out` (made by generate --rrd): one point per file point,
/// one box per object, the range images; then a recording with a method's scores.
fn check_recording(dir: &Path, out: &Path, rrd: &Path, meshes: bool) {
    let counts = decode(rrd);
    let get = |e: &str, c: &str| {
        counts
            .get(&(e.to_string(), c.to_string()))
            .copied()
            .unwrap_or(0)
    };
    let lines = lidar_ood::dataset::read_insertions(out).unwrap();
    let points: usize = lines.iter().map(|l| l.points).sum();
    let objects: usize = lines.iter().map(|l| l.objects.len()).sum();
    assert!(objects >= 1);
    let scan_file = |l: &lidar_ood::dataset::InsertionLine| {
        let (seq, id) = l.sequence_and_id();
        out.join(format!("sequences/{seq}/velodyne/{id}.bin"))
    };
    let file_points: usize = lines.iter().map(|l| read_f32x4(&scan_file(l)).len()).sum();
    assert_eq!(points, file_points);
    // Scan points + object points = the file's points; one box per inserted object.
    assert_eq!(
        get("/world/scan", "Points3D:positions"),
        file_points,
        "{counts:?}"
    );
    assert_eq!(get("/world/scan", "Points3D:class_ids"), file_points);
    assert_eq!(get("/world/objects", "Boxes3D:half_sizes"), objects);
    assert_eq!(get("/world/objects", "Boxes3D:labels"), objects);
    if meshes {
        assert!(counts
            .keys()
            .any(|(e, c)| e.starts_with("/world/objects/mesh_") && c == "Mesh3D:vertex_positions"));
    }
    assert_eq!(get("/scan_id", "TextDocument:text"), lines.len());
    for image in [
        "/range_image/range",
        "/range_image/intensity",
        "/range_image/labels",
    ] {
        assert!(
            counts.keys().any(|(e, _)| e == image),
            "{image} missing: {counts:?}"
        );
    }
    assert_eq!(get("/", "AnnotationContext:context"), 1);
    assert_eq!(get("/world", "ViewCoordinates:xyz"), 1);

    // With predictions: a score layer with one colour per point.
    let pred = dir.join("pred");
    lidar_ood::baselines::write_predictions(
        out,
        &pred,
        lidar_ood::baselines::Baseline::HeightAboveGround,
    )
    .unwrap();
    let rrd2 = dir.join("pred.rrd");
    let last = lines.last().unwrap();
    run_ok(&[
        "visualize",
        "--dataset",
        s(out),
        "--scans",
        &last.scan,
        "--predictions",
        s(&pred),
        "--rrd",
        s(&rrd2),
    ]);
    let c2 = decode(&rrd2);
    let n1 = read_f32x4(&scan_file(last)).len();
    assert_eq!(
        c2[&("/world/scores".to_string(), "Points3D:colors".to_string())],
        n1
    );
    assert_eq!(
        c2[&("/world/scan".to_string(), "Points3D:positions".to_string())],
        n1
    );
}

#[test]
fn bad_input_leaves_no_recording() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 2);
    let out = dir.path().join("out");
    let mut args = generate_cmd("semantickitti-ood", "single", &base, &modelnet, &out);
    args.extend(["--seed", "1"]);
    run_ok(&args);
    let rrd = dir.path().join("x.rrd");
    let e = run_err(&[
        "visualize",
        "--dataset",
        s(&out),
        "--scans",
        "08/000500..08/000600",
        "--rrd",
        s(&rrd),
    ]);
    assert!(e.contains("no scan in 08/000500..08/000600"), "{e}");
    assert!(!rrd.exists());
    // Scores for the wrong number of points.
    let pred = dir.path().join("pred/sequences/08/scores");
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(pred.join("000000.txt"), "0.1\n0.2\n").unwrap();
    let e = run_err(&[
        "visualize",
        "--dataset",
        s(&out),
        "--scans",
        "08/000000",
        "--predictions",
        s(&dir.path().join("pred")),
        "--rrd",
        s(&rrd),
    ]);
    assert!(e.contains("000000.txt") && e.contains("2 scores"), "{e}");
    assert!(!rrd.exists());
    // A corrupt insertions.jsonl line is an error naming the file and line, not an object
    // drawn at the origin.
    let ins = out.join("insertions.jsonl");
    let text = std::fs::read_to_string(&ins).unwrap();
    let corrupt = text.replacen("\"objects\":[", "\"objects\":[{\"class\":1},", 1);
    std::fs::write(&ins, corrupt).unwrap();
    let e = run_err(&["visualize", "--dataset", s(&out), "--rrd", s(&rrd)]);
    assert!(
        e.contains("insertions.jsonl") && e.contains("line 1"),
        "{e}"
    );
    assert!(!rrd.exists());
    assert_eq!(
        std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
            .count(),
        0
    );
}
