//! Formats, layouts, meshes and `inspect`, on the real sample data and on bad input.

mod common;

use std::path::Path;

use common::*;
use lidar_ood::io::{
    read_labeled_scan, read_labels, read_nuscenes_sweep, read_scan, write_labels, write_scan, Label,
};
use lidar_ood::manifest::{BaseLayout, ClassTable};
use lidar_ood::mesh::load_mesh;
use lidar_ood::modelnet::ModelIndex;

#[test]
fn real_scans_match_sources_md() {
    let Some(real) = real_data() else { return };
    let kitti = real.join("semantickitti/sequences/00");
    for (id, n) in [("000000", 124668), ("000001", 124605), ("000003", 124167)] {
        assert_eq!(
            read_scan(&kitti.join(format!("velodyne/{id}.bin")))
                .unwrap()
                .len(),
            n
        );
    }
    assert_eq!(
        read_scan(&real.join("kitti_object/training/velodyne/004139.bin"))
            .unwrap()
            .len(),
        123266
    );
    assert_eq!(
        read_scan(&real.join("kitti_object/training/velodyne_reduced/000000.bin"))
            .unwrap()
            .len(),
        20285
    );
    let sweep = read_nuscenes_sweep(&real.join("nuscenes/samples/LIDAR_TOP/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin")).unwrap();
    assert_eq!(sweep.len(), 34688);
    let mut rings: Vec<i32> = sweep.iter().map(|p| p[4] as i32).collect();
    rings.sort();
    rings.dedup();
    assert_eq!(rings, (0..32).collect::<Vec<_>>());

    let (pts, labels) = read_labeled_scan(
        &kitti.join("velodyne/000000.bin"),
        &kitti.join("labels/000000.label"),
    )
    .unwrap();
    assert_eq!(pts.len(), labels.len());
    let h = lidar_ood::inspect::histogram(&labels);
    for (id, n) in [
        (0u16, 2184u64),
        (10, 4234),
        (40, 34228),
        (44, 3268),
        (48, 26360),
        (50, 18268),
        (70, 27123),
        (255, 88),
    ] {
        assert_eq!(h[&id], n, "class {id}");
    }
    assert!(!h.contains_key(&49));
    let mut inst: Vec<u16> = labels
        .iter()
        .map(|l| l.instance())
        .filter(|&i| i != 0)
        .collect();
    inst.sort();
    inst.dedup();
    assert_eq!(inst.len(), 14);
}

#[test]
fn real_meshes_parse_with_their_quirks() {
    let Some(real) = real_data() else { return };
    let m = |p: &str| load_mesh(&real.join("modelnet").join(p)).unwrap();
    let b1 = m("bathtub/bathtub_0001.off");
    assert!(b1.repairs.fused_header);
    assert_eq!((b1.file_vertices, b1.file_faces), (3514, 3546));
    assert_eq!(b1.repairs.unreferenced_vertices, 28);
    // Its degenerate faces are dropped too, which frees the vertices only they used.
    assert!(
        b1.repairs.degenerate_faces_dropped > 0 && b1.repairs.unreferenced_vertices_removed >= 28
    );
    let (lo, hi) = b1.mesh.bounds();
    // SOURCES.md's box spans every vertex of the file; ours only the used ones, so it lies inside.
    let file_box = ([-18.5143, -30.0315, -23.2882], [18.5143, 30.0315, 23.2882]);
    assert!((0..3).all(|k| lo[k] >= file_box.0[k] - 1e-4
        && hi[k] <= file_box.1[k] + 1e-4
        && hi[k] - lo[k] > 10.0));
    let b2 = m("bathtub/bathtub_0002.off");
    assert!(b2.repairs.fused_header && (b2.file_vertices, b2.file_faces) == (700, 664));
    let chair = m("chair/chair_0890.off");
    assert!(chair.repairs.crlf_line_endings && !chair.repairs.fused_header);
    assert_eq!((chair.file_vertices, chair.file_faces), (1658, 2996));
    let stool = m("stool/stool_0002.off");
    assert_eq!(
        (
            stool.file_vertices,
            stool.file_faces,
            stool.repairs.unreferenced_vertices_removed
        ),
        (547, 344, 11)
    );
    let lamp = m("lamp/lamp_0001.off");
    assert_eq!(lamp.repairs.unreferenced_vertices, 10762);
    assert_eq!(
        lamp.mesh.vertices.len(),
        18962 - lamp.repairs.unreferenced_vertices_removed
    );
    let pot = m("flower_pot/flower_pot_0002.off");
    assert_eq!((pot.file_vertices, pot.file_faces), (55109, 18985));
    let toilet = m("toilet/toilet_0001.off");
    assert_eq!((toilet.file_vertices, toilet.file_faces), (3739, 6341));
    let bed = m("bed/bed_0003.off");
    assert_eq!((bed.file_vertices, bed.file_faces), (2644, 2440));
    for l in [b1, b2, chair, stool, lamp, pot, toilet, bed] {
        assert!(l.mesh.triangles.len() <= l.file_faces && !l.mesh.triangles.is_empty());
    }
}

#[test]
fn round_trip_is_byte_identical() {
    let Some(real) = real_data() else { return };
    let kitti = real.join("semantickitti/sequences/00");
    let (bin, lab) = (
        kitti.join("velodyne/000001.bin"),
        kitti.join("labels/000001.label"),
    );
    let (pts, labels) = read_labeled_scan(&bin, &lab).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (b2, l2) = (
        dir.path().join("a/velodyne/x.bin"),
        dir.path().join("a/labels/x.label"),
    );
    write_scan(&b2, &pts).unwrap();
    write_labels(&l2, &labels).unwrap();
    assert_eq!(std::fs::read(&bin).unwrap(), std::fs::read(&b2).unwrap());
    assert_eq!(std::fs::read(&lab).unwrap(), std::fs::read(&l2).unwrap());
}

fn write_bytes(p: &Path, b: &[u8]) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, b).unwrap();
}

fn point_bytes(pts: &[[f32; 4]]) -> Vec<u8> {
    pts.iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
}

#[test]
fn bad_scans_and_labels_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let seq = d.join("sequences/08");
    // Truncated: 2.5 points.
    let trunc = seq.join("velodyne/000000.bin");
    write_bytes(&trunc, &point_bytes(&[[1.0, 2.0, 3.0, 0.5]; 3])[..40]);
    let e = read_scan(&trunc).unwrap_err().to_string();
    assert!(
        e.contains("000000.bin") && e.contains("not a multiple of the 16-byte"),
        "{e}"
    );
    // NaN coordinate.
    let nan = seq.join("velodyne/000001.bin");
    write_bytes(
        &nan,
        &point_bytes(&[[1.0, 2.0, 3.0, 0.5], [f32::NAN, 0.0, 0.0, 0.0]]),
    );
    let e = read_scan(&nan).unwrap_err().to_string();
    assert!(
        e.contains("000001.bin") && e.contains("point 1") && e.contains("non-finite"),
        "{e}"
    );
    // Empty.
    let empty = seq.join("velodyne/000002.bin");
    write_bytes(&empty, b"");
    let e = read_scan(&empty).unwrap_err().to_string();
    assert!(e.contains("000002.bin") && e.contains("empty"), "{e}");
    // Missing.
    let e = read_scan(&seq.join("velodyne/999999.bin"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("999999.bin") && e.to_lowercase().contains("no such file"),
        "{e}"
    );
    // Label count mismatch.
    let good = seq.join("velodyne/000003.bin");
    write_bytes(&good, &point_bytes(&[[1.0, 2.0, 3.0, 0.5]; 3]));
    let lab = seq.join("labels/000003.label");
    write_bytes(&lab, &[0u8; 8]);
    let e = read_labeled_scan(&good, &lab).unwrap_err().to_string();
    assert!(
        e.contains("000003.label") && e.contains("2 labels") && e.contains("3 points"),
        "{e}"
    );
    let odd = seq.join("labels/000004.label");
    write_bytes(&odd, &[0u8; 7]);
    assert!(read_labels(&odd)
        .unwrap_err()
        .to_string()
        .contains("not a multiple of 4"));
    // The binary: non-zero exit, message on stderr naming the file.
    let e = run_err(&["inspect", s(&trunc)]);
    assert!(e.contains("000000.bin") && e.contains("truncated"), "{e}");
    let e = run_err(&["inspect", s(&good)]);
    assert!(e.contains("000003.label") && e.contains("3 points"), "{e}");
}

#[test]
fn failed_write_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("velodyne/000000.bin");
    let e = write_scan(
        &out,
        &[[0.0, 0.0, 0.0, 0.0], [f32::INFINITY, 0.0, 0.0, 0.0]],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("000000.bin") && e.contains("non-finite"), "{e}");
    assert!(!out.exists());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .flat_map(|e| std::fs::read_dir(e.path()).into_iter().flatten())
        .collect();
    assert!(leftovers.is_empty(), "temp files left: {leftovers:?}");
    write_labels(&dir.path().join("ok.label"), &[Label::new(40, 1)]).unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("ok.label")).unwrap(),
        ((1u32 << 16) | 40).to_le_bytes()
    );
}

#[test]
fn bad_meshes_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &str); 5] = [
        (
            "index.off",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n",
            "refers to vertex 9",
        ),
        (
            "token.off",
            "OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n",
            "not a number",
        ),
        (
            "nan.off",
            "OFF\n3 1 0\n0 0 0\n1 NaN 0\n0 1 0\n3 0 1 2\n",
            "non-finite",
        ),
        (
            "flat.off",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n",
            "no non-degenerate faces",
        ),
        ("liar.off", "OFF\n999999999 5 0\n0 0 0\n", "more than"),
    ];
    for (name, text, fault) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let e = load_mesh(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(fault), "{name}: {e}");
        let e = run_err(&["inspect", s(&p)]);
        assert!(e.contains(name) && e.contains(fault), "{e}");
    }
    let p = dir.path().join("quad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
    let m = load_mesh(&p).unwrap();
    assert_eq!(m.mesh.triangles.len(), 2);
}

#[test]
fn modelnet_index_keeps_only_the_table_classes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for f in [
        "airplane/train/airplane_0001.off",
        "car/test/car_0001.off",
        "person/person_0001.off",
        "chair/train/chair_0002.off",
        "chair/test/chair_0001.off",
        "lamp/lamp_0001.off",
        "lamp/notes.txt",
    ] {
        write_bytes(&root.join(f), b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    }
    let table = ClassTable::builtin();
    let idx = ModelIndex::scan(root, &table).unwrap();
    let all: Vec<String> = idx
        .by_class
        .values()
        .flatten()
        .map(|p| p.strip_prefix(root).unwrap().display().to_string())
        .collect();
    assert_eq!(
        all,
        [
            "chair/test/chair_0001.off",
            "chair/train/chair_0002.off",
            "lamp/lamp_0001.off"
        ]
    );
    for ex in &table.excluded {
        assert!(!idx.by_class.contains_key(ex), "{ex}");
    }
    let e = idx.require_complete().unwrap_err().to_string();
    assert!(
        e.contains("bathtub") && e.contains("xbox") && !e.contains("chair,"),
        "{e}"
    );
}

#[test]
fn layouts_enumerate_in_sorted_order() {
    let dir = tempfile::tempdir().unwrap();
    let p = point_bytes(&[[1.0, 0.0, 0.0, 0.0]]);
    for f in [
        "kitti/sequences/08/velodyne/000010.bin",
        "kitti/sequences/08/velodyne/000002.bin",
        "kitti/sequences/09/velodyne/000000.bin",
        "nusc/0012/velodyne/000001.bin",
        "nusc/0003/velodyne/000000.bin",
        "nusc-seq/sequences/0003/velodyne/000000.bin",
        "poss/dataset/sequences/02/velodyne/000000.bin",
    ] {
        write_bytes(&dir.path().join(f), &p);
    }
    std::fs::create_dir_all(dir.path().join("poss/dataset/sequences/02/tag")).unwrap();
    let keys = |root: &str, layout| {
        lidar_ood::layout::list_scans(&dir.path().join(root), layout, None)
            .unwrap()
            .iter()
            .map(|s| s.key())
            .collect::<Vec<_>>()
    };
    assert_eq!(
        keys("kitti", BaseLayout::Semantickitti),
        ["08/000002", "08/000010", "09/000000"]
    );
    assert_eq!(
        keys("nusc", BaseLayout::SceneFolders),
        ["0003/000000", "0012/000001"]
    );
    // nuscenes2kitti's scene folders directly in the base folder, or under sequences/; POSS
    // (like SemanticKITTI) as downloaded, with its dataset/ folder.
    assert_eq!(keys("nusc-seq", BaseLayout::SceneFolders), ["0003/000000"]);
    assert_eq!(keys("poss", BaseLayout::Semanticposs), ["02/000000"]);
    assert_eq!(
        lidar_ood::layout::detect_layout(&dir.path().join("nusc-seq")),
        BaseLayout::SceneFolders
    );
    assert_eq!(
        lidar_ood::layout::detect_layout(&dir.path().join("poss")),
        BaseLayout::Semanticposs
    );
    assert_eq!(
        lidar_ood::layout::detect_layout(&dir.path().join("nusc")),
        BaseLayout::SceneFolders
    );
    let e = lidar_ood::layout::list_scans(
        &dir.path().join("kitti"),
        BaseLayout::Semantickitti,
        Some(&["07".to_string()]),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("07"), "{e}");
    // Missing listed sequences: how many, which (the first few), and how to take a subset.
    let listed: Vec<String> = [
        "0003", "0012", "0013", "0014", "0015", "0016", "0017", "0018",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let e = lidar_ood::layout::require_sequences(
        &dir.path().join("nusc"),
        BaseLayout::SceneFolders,
        &listed,
        Some("0103,0916"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("6 of the 8 listed sequences"), "{e}");
    assert!(
        e.contains("0013, 0014, 0015, 0016, 0017, ... (1 more)"),
        "{e}"
    );
    assert!(e.contains("present: 0003, 0012"), "{e}");
    assert!(e.contains("--sequences 0103,0916"), "{e}");
}

#[test]
fn inspect_prints_scan_mesh_and_dataset_summaries() {
    let Some(real) = real_data() else { return };
    let scan = real.join("semantickitti/sequences/00/velodyne/000000.bin");
    let out = run_ok(&["inspect", s(&scan)]);
    assert!(
        out.contains("points      124668") && out.contains("road") && out.contains("34228"),
        "{out}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&run_ok(&["inspect", "--json", s(&scan)])).unwrap();
    assert_eq!(json["kind"], "scan");
    assert_eq!(json["labels"]["distinct_instances"], 14);
    assert!(json["azimuth_wraps"].as_u64().unwrap() >= 60);
    let mesh: serde_json::Value = serde_json::from_str(&run_ok(&[
        "inspect",
        "--json",
        s(&real.join("modelnet/bathtub/bathtub_0001.off")),
    ]))
    .unwrap();
    assert_eq!(mesh["repairs"]["fused_header"], true);
    let ds: serde_json::Value = serde_json::from_str(&run_ok(&[
        "inspect",
        "--json",
        s(&real.join("semantickitti")),
    ]))
    .unwrap();
    assert_eq!(ds["sequences"][0]["scans"], 3);
    assert_eq!(ds["sequences"][0]["missing_labels"], 1);
    let nus: serde_json::Value = serde_json::from_str(&run_ok(&["inspect", "--json", s(&real.join("nuscenes/samples/LIDAR_TOP/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin"))])).unwrap();
    assert_eq!(nus["rings"], 32);
    // The intensity grid objects are written on: KITTI's hundredths of its 8-bit codes,
    // nuScenes' whole numbers.
    assert!(out.contains("on 1/100 of 1/256"), "{out}");
    assert_eq!(json["intensity_resolution"], "1/100 of 1/256");
    assert_eq!(nus["intensity_resolution"], "1");
    // The sensor as the raycast mode sees it: KITTI's 64 turns, nuScenes's 32 firing slots.
    assert_eq!(json["sensor"]["rings"], 64);
    assert_eq!(json["sensor"]["source"], "point-order");
    let step = json["sensor"]["azimuth_step_deg"].as_f64().unwrap();
    assert!((step - 360.0 / 2011.0).abs() < 0.002, "{step}");
    assert_eq!(nus["sensor"]["rings"], 32);
    assert_eq!(nus["sensor"]["source"], "firing-order");
    assert!(out.contains("sensor      64 rings (point-order)"), "{out}");
    // The car moved 0.81 m during the sweep, and that is most of the rings' scatter.
    let m = &json["sensor"]["motion"];
    let (dx, dy) = (
        m["per_turn_m"][0].as_f64().unwrap(),
        m["per_turn_m"][1].as_f64().unwrap(),
    );
    assert!((0.6..1.1).contains(&dx.hypot(dy)), "{m}");
    assert!(m["residual_deg"].as_f64().unwrap() < 0.2 * m["static_residual_deg"].as_f64().unwrap());
    assert!(out.contains("motion      0.8"), "{out}");
    // A scan in no ring order says why.
    let dir = tempfile::tempdir().unwrap();
    let mut pts = lidar_ood::io::read_scan(&scan).unwrap();
    let n = pts.len();
    pts = (0..n).map(|i| pts[(i * 7919) % n]).collect();
    let shuffled = dir.path().join("shuffled.bin");
    write_scan(&shuffled, &pts).unwrap();
    let out = run_ok(&["inspect", s(&shuffled)]);
    assert!(
        out.contains("sensor      not recovered:") && out.contains("rings cannot be recovered"),
        "{out}"
    );
    // A synthetic 32-beam scan in no known order: its rings are clustered from its elevations,
    // and inspect (which knows no manifest) holds them to no beam count.
    let profile = lidar_ood::synth::SensorProfile::builtin("nuscenes").unwrap();
    let (pts, _) = lidar_ood::synth::synthetic_scan(&profile, 3, 0).unwrap();
    let mut order: Vec<usize> = (0..pts.len()).collect();
    {
        use rand::seq::SliceRandom;
        use rand::SeedableRng;
        order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    }
    let mixed: Vec<_> = order.iter().map(|&i| pts[i]).collect();
    write_scan(&shuffled, &mixed).unwrap();
    let out = run_ok(&["inspect", s(&shuffled)]);
    assert!(
        out.contains("sensor      32 rings (elevation-clusters)"),
        "{out}"
    );
}

#[test]
fn synthetic_scans_look_like_real_ones() {
    let Some(real) = real_data() else { return };
    let profile = lidar_ood::synth::SensorProfile::builtin("semantickitti").unwrap();
    let (pts, labels) = lidar_ood::synth::synthetic_scan(&profile, 3, 0).unwrap();
    let (again, _) = lidar_ood::synth::synthetic_scan(&profile, 3, 0).unwrap();
    assert_eq!(pts, again, "same seed, same scene");
    assert!(
        (100_000..=130_000).contains(&pts.len()),
        "{} points",
        pts.len()
    );
    let dir = tempfile::tempdir().unwrap();
    let syn = dir.path().join("sequences/08/velodyne/000000.bin");
    write_scan(&syn, &pts).unwrap();
    write_labels(
        &dir.path().join("sequences/08/labels/000000.label"),
        &labels,
    )
    .unwrap();
    let j = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&run_ok(&["inspect", "--json", s(p)])).unwrap()
    };
    let (a, b) = (
        j(&syn),
        j(&real.join("semantickitti/sequences/00/velodyne/000000.bin")),
    );
    let overlap = |k: &str| {
        let (a0, a1, b0, b1) = (
            a[k][0].as_f64().unwrap(),
            a[k][1].as_f64().unwrap(),
            b[k][0].as_f64().unwrap(),
            b[k][1].as_f64().unwrap(),
        );
        assert!(
            a0 < b1 && b0 < a1,
            "{k}: synthetic {a0}..{a1} vs real {b0}..{b1}"
        );
        (a0, a1, b0, b1)
    };
    let (e0, e1, r0, r1) = overlap("elevation_deg");
    assert!(
        (e0 - r0).abs() < 2.0 && (e1 - r1).abs() < 2.0,
        "elevation span {e0}..{e1} vs {r0}..{r1}"
    );
    overlap("range_m");
    overlap("intensity");
    overlap("z_m");
    // Ring structure: one azimuth wrap per beam, like the real scan's ~64-72.
    let wraps = a["azimuth_wraps"].as_u64().unwrap();
    assert!((60..=72).contains(&wraps), "{wraps}");
    let classes: Vec<u64> = a["labels"]["histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    for id in [40, 48, 60, 50, 70, 72] {
        assert!(
            classes.contains(&id),
            "synthetic scan lacks class {id}: {classes:?}"
        );
    }
}
