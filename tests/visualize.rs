//! `lidar-ood visualize` / `generate --rrd`: recordings decoded with Rerun's own reader.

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
    let counts = decode(&rrd);
    let get = |e: &str, c: &str| {
        counts
            .get(&(e.to_string(), c.to_string()))
            .copied()
            .unwrap_or(0)
    };
    let lines = lidar_ood::dataset::read_insertions(&out).unwrap();
    let points: usize = lines.iter().map(|l| l.points).sum();
    let objects: usize = lines.iter().map(|l| l.objects.len()).sum();
    assert!(objects >= 1);
    let file_points: usize = ["000000", "000001"]
        .iter()
        .map(|id| read_f32x4(&out.join(format!("sequences/00/velodyne/{id}.bin"))).len())
        .sum();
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
    assert!(counts
        .keys()
        .any(|(e, c)| e.starts_with("/world/objects/mesh_") && c == "Mesh3D:vertex_positions"));
    assert_eq!(get("/scan_id", "TextDocument:text"), 2);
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
    let pred = dir.path().join("pred");
    lidar_ood::baselines::write_predictions(
        &out,
        &pred,
        lidar_ood::baselines::Baseline::HeightAboveGround,
    )
    .unwrap();
    let rrd2 = dir.path().join("pred.rrd");
    run_ok(&[
        "visualize",
        "--dataset",
        s(&out),
        "--scans",
        "00/000001",
        "--predictions",
        s(&pred),
        "--rrd",
        s(&rrd2),
    ]);
    let c2 = decode(&rrd2);
    let n1 = read_f32x4(&out.join("sequences/00/velodyne/000001.bin")).len();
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
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let out = dir.path().join("out");
    generate_real(&manifest, &real, "single", &out, &[]);
    let rrd = dir.path().join("x.rrd");
    let e = run_err(&[
        "visualize",
        "--dataset",
        s(&out),
        "--scans",
        "00/000500..00/000600",
        "--rrd",
        s(&rrd),
    ]);
    assert!(e.contains("no scan in 00/000500..00/000600"), "{e}");
    assert!(!rrd.exists());
    // Scores for the wrong number of points.
    let pred = dir.path().join("pred/sequences/00/scores");
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(pred.join("000000.txt"), "0.1\n0.2\n").unwrap();
    let e = run_err(&[
        "visualize",
        "--dataset",
        s(&out),
        "--scans",
        "00/000000",
        "--predictions",
        s(&dir.path().join("pred")),
        "--rrd",
        s(&rrd),
    ]);
    assert!(e.contains("000000.txt") && e.contains("2 scores"), "{e}");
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
