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
        if let LogMsg::ArrowMsg(store, arrow) = msg.expect("valid rrd") {
            if store.kind() != rerun::StoreKind::Recording {
                continue;
            }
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

/// What the viewer is told about layout and naming: the blueprint store's views and
/// containers, the panels, whether it is activated, and the recording's name.
#[derive(Default, Debug)]
struct Layout {
    /// "/view/<id>" -> (class, origin, display name, contents queries)
    views: BTreeMap<String, (String, String, String, Vec<String>)>,
    /// "/container/<id>" -> (kind: 1 tabs, 2 horizontal, 3 vertical, contents, row shares)
    containers: BTreeMap<String, (u8, Vec<String>, Vec<f32>)>,
    /// panel entity -> state (2 = collapsed), and the time panel's timeline.
    panels: BTreeMap<String, u8>,
    timeline: Option<String>,
    activated: bool,
    name: Option<String>,
}

impl Layout {
    fn read(rrd: &Path) -> Layout {
        use rerun::external::arrow::array::{Float32Array, StringArray, UInt8Array};
        let bytes = std::fs::read(rrd).unwrap();
        let mut l = Layout::default();
        let mut views: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
        for msg in DecoderApp::decode_lazy(bytes.as_slice()) {
            let (store, arrow) = match msg.expect("valid rrd") {
                LogMsg::ArrowMsg(store, arrow) => (store, arrow),
                LogMsg::BlueprintActivationCommand(c) => {
                    l.activated |= c.make_active;
                    continue;
                }
                LogMsg::SetStoreInfo(_) => continue,
            };
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let entity = chunk.entity_path().to_string();
            for (id, column) in chunk.components().iter() {
                let values = column.list_array.values();
                let strings = || -> Vec<String> {
                    let a = values.as_any().downcast_ref::<StringArray>().unwrap();
                    (0..a.len()).map(|i| a.value(i).to_string()).collect()
                };
                let byte = || {
                    values
                        .as_any()
                        .downcast_ref::<UInt8Array>()
                        .unwrap()
                        .value(0)
                };
                match (store.kind(), id.as_str()) {
                    (rerun::StoreKind::Recording, "RecordingInfo:name") => l.name = strings().pop(),
                    (rerun::StoreKind::Blueprint, c)
                        if c.starts_with("ViewBlueprint:") || c == "ViewContents:query" =>
                    {
                        let view = entity.trim_end_matches("/ViewContents").to_string();
                        views
                            .entry(view)
                            .or_default()
                            .insert(c.to_string(), strings());
                    }
                    (rerun::StoreKind::Blueprint, "ContainerBlueprint:container_kind") => {
                        l.containers.entry(entity.clone()).or_default().0 = byte()
                    }
                    (rerun::StoreKind::Blueprint, "ContainerBlueprint:contents") => {
                        l.containers.entry(entity.clone()).or_default().1 = strings()
                    }
                    (rerun::StoreKind::Blueprint, "ContainerBlueprint:row_shares") => {
                        let a = values.as_any().downcast_ref::<Float32Array>().unwrap();
                        l.containers.entry(entity.clone()).or_default().2 = a.values().to_vec()
                    }
                    (rerun::StoreKind::Blueprint, c) if c.ends_with(":state") => {
                        l.panels.insert(entity.clone(), byte());
                    }
                    (rerun::StoreKind::Blueprint, "TimePanelBlueprint:timeline") => {
                        l.timeline = strings().pop()
                    }
                    _ => {}
                }
            }
        }
        for (path, c) in views {
            let one = |k: &str| {
                c.get(k)
                    .and_then(|v| v.first().cloned())
                    .unwrap_or_default()
            };
            l.views.insert(
                path,
                (
                    one("ViewBlueprint:class_identifier"),
                    one("ViewBlueprint:space_origin"),
                    one("ViewBlueprint:display_name"),
                    c.get("ViewContents:query").cloned().unwrap_or_default(),
                ),
            );
        }
        l
    }

    /// The container no other container holds.
    fn root(&self) -> &(u8, Vec<String>, Vec<f32>) {
        let held: Vec<&String> = self.containers.values().flat_map(|c| &c.1).collect();
        let roots: Vec<_> = self
            .containers
            .iter()
            .filter(|(p, _)| !held.contains(p))
            .collect();
        assert_eq!(roots.len(), 1, "{self:?}");
        roots[0].1
    }

    fn views_of(&self, class: &str) -> Vec<&(String, String, String, Vec<String>)> {
        self.views.values().filter(|v| v.0 == class).collect()
    }
}

/// The layout every recording opens on: the 3D scene over most of the window above the range
/// images stacked full width, the time panel collapsed on the `scan` timeline, the recording
/// named after its dataset, split and seed; with predictions, truth and scores side by side.
fn check_layout(rrd: &Path, name: &str, predictions: bool) {
    let l = Layout::read(rrd);
    assert_eq!(l.name.as_deref(), Some(name), "recording name");
    assert!(l.activated, "the blueprint is activated");
    assert_eq!(l.timeline.as_deref(), Some("scan"));
    assert_eq!(
        l.panels.get("/time_panel"),
        Some(&2),
        "time panel collapsed: {l:?}"
    );
    assert_eq!(l.panels.get("/blueprint_panel"), Some(&2));
    let (kind, contents, shares) = l.root();
    assert_eq!(*kind, 3, "the root stacks vertically");
    assert_eq!(contents.len(), 2);
    assert!(shares[0] / shares.iter().sum::<f32>() >= 0.6, "{shares:?}");
    // Below: the range images, one 2D view each, full width.
    let images = &l.containers[&contents[1]];
    assert_eq!(images.0, 3);
    let mut origins: Vec<&str> = images.1.iter().map(|v| l.views[v].1.as_str()).collect();
    origins.sort();
    let mut want = vec![
        "/range_image/intensity",
        "/range_image/labels",
        "/range_image/range",
    ];
    if predictions {
        want.push("/range_image/scores");
    }
    want.sort();
    assert_eq!(origins, want);
    // Above: the 3D scene(s), over the world, each with its own point layer.
    let scenes = l.views_of("3D");
    assert_eq!(scenes.len(), if predictions { 2 } else { 1 }, "{l:?}");
    let shared = ["/world/objects/**", "/world/sensor", "/world/radius"];
    for (_, origin, title, queries) in &scenes {
        assert_eq!(origin, "/world");
        for q in shared {
            assert!(queries.iter().any(|x| x == q), "{title}: {queries:?}");
        }
    }
    let truth = scenes
        .iter()
        .find(|v| v.2.starts_with("Ground truth"))
        .unwrap();
    assert!(
        truth.3.iter().any(|q| q == "/world/scan") && truth.3.iter().any(|q| q == "/world/anomaly")
    );
    assert!(!truth.3.iter().any(|q| q.contains("scores")));
    if predictions {
        assert_eq!(
            l.containers[&contents[0]].0, 2,
            "truth and scores side by side"
        );
        let scores = scenes.iter().find(|v| v.2.starts_with("Scores")).unwrap();
        assert!(scores.3.iter().any(|q| q == "/world/scores"));
        assert!(!scores.3.iter().any(|q| q == "/world/scan"));
    } else {
        assert!(l.views.contains_key(&contents[0]), "the 3D view directly");
    }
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
    check_layout(&rrd, "SemanticKITTI-OoD multi, seed 2", false);
    check_layout(
        &dir.path().join("pred.rrd"),
        "SemanticKITTI-OoD multi, seed 2",
        true,
    );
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
    check_layout(&rrd, "SemanticKITTI-OoD multi, seed 7", false);
    check_layout(
        &dir.path().join("pred.rrd"),
        "SemanticKITTI-OoD multi, seed 7",
        true,
    );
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
    // Scan points + anomaly points = the file's points, the anomaly ones exactly the
    // labelled anomalies; one box per inserted object, each its own entity.
    let anomaly_points: usize = lines
        .iter()
        .map(|l| l.objects.iter().map(|o| o.points).sum::<usize>())
        .sum();
    assert_eq!(
        get("/world/scan", "Points3D:positions") + get("/world/anomaly", "Points3D:positions"),
        file_points,
        "{counts:?}"
    );
    assert_eq!(get("/world/anomaly", "Points3D:positions"), anomaly_points);
    assert_eq!(
        get("/world/scan", "Points3D:class_ids") + get("/world/anomaly", "Points3D:class_ids"),
        file_points
    );
    let per_object = |c: &str| -> usize {
        counts
            .iter()
            .filter(|((e, comp), _)| {
                comp == c
                    && e.strip_prefix("/world/objects/")
                        .is_some_and(|k| k.parse::<usize>().is_ok())
            })
            .map(|(_, n)| n)
            .sum()
    };
    assert_eq!(per_object("Boxes3D:half_sizes"), objects);
    assert_eq!(per_object("Boxes3D:labels"), objects);
    assert_eq!(per_object("insertion.points"), objects);
    assert_eq!(per_object("insertion.removed_scan_points"), objects);
    if meshes {
        assert!(counts.keys().any(|(e, c)| e.starts_with("/world/objects/")
            && e.ends_with("/mesh")
            && c == "Mesh3D:vertex_positions"));
    }
    assert!(
        !counts.keys().any(|(e, _)| e == "/scan_id"),
        "the scan id is on the timeline, not in a text pane"
    );
    assert_eq!(get("/world/radius", "LineStrips3D:strips"), lines.len());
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
    let positions = |e: &str| {
        c2.get(&(e.to_string(), "Points3D:positions".to_string()))
            .copied()
            .unwrap_or(0)
    };
    assert_eq!(positions("/world/scan") + positions("/world/anomaly"), n1);
    assert_eq!(positions("/world/scores"), n1);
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
