//! `lidar-ood stats`: its numbers against an independent count from the label files and
//! `insertions.jsonl`, and its figures decoded.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use common::*;
use lidar_ood::dataset::read_insertions;
use serde_json::Value;

/// A multi-split dataset of 30 synthetic scans with the given seed, under `root`.
fn dataset(root: &Path, base: &Path, modelnet: &Path, seed: &str) -> std::path::PathBuf {
    let out = root.join(format!("multi-{seed}"));
    let mut args = generate_cmd("semantickitti-ood", "multi", base, modelnet, &out);
    args.extend(["--seed", seed]);
    run_ok(&args);
    out
}

/// RGB pixels of a PNG.
fn decode(p: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", p.display());
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Pixels in columns [x0, x1) that are clearly coloured (not white, black or grey): the data,
/// since axes, text, the circle and the legend are drawn in greys.
fn coloured_pixels(img: &(u32, u32, Vec<u8>), x0: u32, x1: u32) -> usize {
    let (w, h, rgb) = img;
    (0..*h)
        .flat_map(|y| (x0..x1).map(move |x| ((y * w + x) * 3) as usize))
        .filter(|&i| {
            let px = &rgb[i..i + 3];
            px.iter().max().unwrap() - px.iter().min().unwrap() > 60
        })
        .count()
}

#[test]
fn the_table_agrees_with_an_independent_count_from_the_label_files() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 30);
    let out = dataset(dir.path(), &base, &modelnet, "3");
    let json = dir.path().join("stats.json");
    let text = run_ok(&[
        "stats",
        "--dataset",
        s(&out),
        "--json",
        s(&json),
        "--jobs",
        "2",
    ]);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let st = &report["datasets"][0];

    // The independent count: every anomaly-labelled point's instance, per label file, named
    // by the insertions.jsonl line of its scan.
    let lines: BTreeMap<String, _> = read_insertions(&out)
        .unwrap()
        .into_iter()
        .map(|l| (l.scan.clone(), l))
        .collect();
    let mut per_class: BTreeMap<String, u64> = BTreeMap::new();
    let mut per_scan: BTreeMap<u64, u64> = BTreeMap::new();
    let mut anomaly_points = 0u64;
    let mut points_of: Vec<(f64, u64)> = Vec::new();
    let mut label_files = 0;
    for seq in std::fs::read_dir(out.join("sequences")).unwrap() {
        let seq = seq.unwrap().path();
        for f in std::fs::read_dir(seq.join("labels")).unwrap() {
            let f = f.unwrap().path();
            label_files += 1;
            let key = format!(
                "{}/{}",
                seq.file_name().unwrap().to_str().unwrap(),
                f.file_stem().unwrap().to_str().unwrap()
            );
            let line = &lines[&key];
            let mut count: BTreeMap<u32, u64> = BTreeMap::new();
            for w in std::fs::read(&f).unwrap().chunks_exact(4) {
                let v = u32::from_le_bytes(w.try_into().unwrap());
                if v & 0xffff == 2 {
                    *count.entry(v >> 16).or_insert(0) += 1;
                    anomaly_points += 1;
                }
            }
            if !count.is_empty() {
                *per_scan.entry(count.len() as u64).or_insert(0) += 1;
            }
            for (instance, n) in count {
                let o = line
                    .objects
                    .iter()
                    .find(|o| o.instance as u32 == instance)
                    .unwrap_or_else(|| panic!("{key}: instance {instance} has no record"));
                *per_class.entry(o.class.clone()).or_insert(0) += 1;
                points_of.push((o.pose.x.hypot(o.pose.y), n));
            }
        }
    }
    assert_eq!(label_files, 30);
    let objects: u64 = per_class.values().sum();
    assert!(objects >= 10, "only {objects} objects in 30 multi scans");

    assert_eq!(st["scans"], 30);
    assert_eq!(st["objects"], objects);
    assert_eq!(st["anomaly_points"], anomaly_points);
    assert_eq!(st["scans_with_objects"], per_scan.values().sum::<u64>());
    let json_per_class = st["objects_per_class"].as_object().unwrap();
    assert_eq!(
        json_per_class.len(),
        29,
        "every class listed, zeros included"
    );
    for (class, n) in json_per_class {
        assert_eq!(
            n.as_u64().unwrap(),
            per_class.get(class).copied().unwrap_or(0),
            "{class}"
        );
    }
    let json_per_scan: BTreeMap<u64, u64> = st["objects_per_anomalous_scan"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.parse().unwrap(), v.as_u64().unwrap()))
        .collect();
    assert_eq!(json_per_scan, per_scan);
    let mut failures: BTreeMap<String, u64> = BTreeMap::new();
    for l in lines.values() {
        for f in &l.failures {
            *failures.entry(f.reason.as_str().to_string()).or_insert(0) += 1;
        }
    }
    for (reason, n) in st["failures_by_reason"].as_object().unwrap() {
        assert_eq!(
            n.as_u64().unwrap(),
            failures.get(reason).copied().unwrap_or(0),
            "{reason}"
        );
    }
    // Points per object by distance: numpy's linear median of the label counts per 10 m.
    for bin in st["points_per_object"].as_array().unwrap() {
        let (from, to) = (
            bin["from_m"].as_f64().unwrap(),
            bin["to_m"].as_f64().unwrap(),
        );
        let mut v: Vec<f64> = points_of
            .iter()
            .filter(|(d, _)| *d >= from && (*d < to || (to == 50.0 && *d <= to)))
            .map(|(_, n)| *n as f64)
            .collect();
        v.sort_by(f64::total_cmp);
        assert_eq!(bin["objects"].as_u64().unwrap() as usize, v.len());
        if v.is_empty() {
            assert!(bin["median"].is_null());
            continue;
        }
        let pos = 0.5 * (v.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        let median = v[lo] + (v[hi] - v[lo]) * (pos - lo as f64);
        assert_eq!(bin["median"].as_f64().unwrap(), median, "{from}-{to} m");
    }
    let distances: u64 = st["object_distance"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["objects"].as_u64().unwrap())
        .sum();
    assert_eq!(distances, objects, "every object in one distance bin");
    // The table shows the same counts.
    for (class, n) in &per_class {
        let want = [class.clone(), n.to_string()];
        assert!(
            text.lines().any(|l| l
                .split_whitespace()
                .map(str::to_string)
                .eq(want.iter().cloned())),
            "no row {want:?}:\n{text}"
        );
    }
    let intensity = &st["intensity"];
    assert_eq!(intensity["object_points"]["count"], anomaly_points);
    assert!(intensity["scan_points"]["median"].as_f64().unwrap() > 0.0);

    // Same numbers on one thread.
    let json1 = dir.path().join("stats1.json");
    run_ok(&[
        "stats",
        "--dataset",
        s(&out),
        "--json",
        s(&json1),
        "--jobs",
        "1",
    ]);
    assert_eq!(
        std::fs::read(&json).unwrap(),
        std::fs::read(&json1).unwrap()
    );
}

#[test]
fn figures_are_written_non_blank_and_differ_between_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 30);
    let a = dataset(dir.path(), &base, &modelnet, "3");
    let b = dataset(dir.path(), &base, &modelnet, "4");
    let (pa, pb, pc) = (
        dir.path().join("png-a"),
        dir.path().join("png-b"),
        dir.path().join("png-ab"),
    );
    run_ok(&["stats", "--dataset", s(&a), "--png-dir", s(&pa)]);
    run_ok(&["stats", "--dataset", s(&b), "--png-dir", s(&pb)]);
    let text = run_ok(&[
        "stats",
        "--dataset",
        s(&a),
        "--compare",
        s(&b),
        "--png-dir",
        s(&pc),
    ]);
    assert!(text.contains("multi, seed 3") && text.contains("multi, seed 4"));

    let names = [
        "anomaly-density",
        "points-per-object",
        "object-distance",
        "range-image",
    ];
    let listed: BTreeSet<String> = std::fs::read_dir(&pa)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    let want: BTreeSet<String> = names.iter().map(|n| format!("{n}.png")).collect();
    assert_eq!(listed, want, "exactly the figures, no temporary files");

    // The density map (its panel: left of the colour bar) has data, and another seed's
    // objects are elsewhere.
    let (da, db) = (
        decode(&pa.join("anomaly-density.png")),
        decode(&pb.join("anomaly-density.png")),
    );
    assert_eq!((da.0, da.1), (db.0, db.1));
    let panel = 620;
    assert!(
        coloured_pixels(&da, 0, panel) > 200,
        "{} coloured pixels in the density panel",
        coloured_pixels(&da, 0, panel)
    );
    assert!(coloured_pixels(&db, 0, panel) > 200);
    assert_ne!(da.2, db.2, "two seeds, the same density map");
    // Compared: two panels, each with data.
    let dc = decode(&pc.join("anomaly-density.png"));
    assert_eq!(dc.0, 2 * panel + (da.0 - panel));
    assert!(coloured_pixels(&dc, 0, panel) > 200);
    assert!(coloured_pixels(&dc, panel, 2 * panel) > 200);

    // The other plots have their series drawn (blue; orange too when compared).
    for n in ["points-per-object", "object-distance"] {
        let one = decode(&pa.join(format!("{n}.png")));
        assert!(coloured_pixels(&one, 0, one.0) > 100, "{n} looks empty");
        let two = decode(&pc.join(format!("{n}.png")));
        let orange = two
            .2
            .chunks_exact(3)
            .filter(|p| p[0] > 200 && p[1] > 90 && p[1] < 170 && p[2] < 80)
            .count();
        assert!(
            orange > 30,
            "{n}: the second dataset is not drawn ({orange} px)"
        );
    }
    // The range image: a strip per panel with many colours, taller when compared.
    let ra = decode(&pa.join("range-image.png"));
    let rc = decode(&pc.join("range-image.png"));
    assert!(ra.0 > 2048 && rc.0 == ra.0 && rc.1 > ra.1);
    let colours: BTreeSet<&[u8]> = ra.2.chunks_exact(3).collect();
    assert!(
        colours.len() > 50,
        "{} colours in the range image",
        colours.len()
    );
}

#[test]
fn a_dataset_that_disagrees_with_itself_is_an_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let e = run_err(&["stats", "--dataset", s(dir.path())]);
    assert!(e.contains("dataset.json"), "{e}");

    let (base, modelnet) = synthetic_inputs(dir.path(), 12);
    let out = dataset(dir.path(), &base, &modelnet, "3");
    // Relabel one anomaly point as road: its object now has fewer points than its record.
    let lines = read_insertions(&out).unwrap();
    let line = lines.iter().find(|l| !l.objects.is_empty()).unwrap();
    let (seq, id) = line.sequence_and_id();
    let label = out.join(format!("sequences/{seq}/labels/{id}.label"));
    let mut bytes = std::fs::read(&label).unwrap();
    let at = bytes
        .chunks_exact(4)
        .position(|w| u32::from_le_bytes(w.try_into().unwrap()) & 0xffff == 2)
        .unwrap();
    bytes[at * 4..at * 4 + 4].copy_from_slice(&40u32.to_le_bytes());
    std::fs::write(&label, bytes).unwrap();
    let png = dir.path().join("png");
    let json = dir.path().join("s.json");
    let e = run_err(&[
        "stats",
        "--dataset",
        s(&out),
        "--png-dir",
        s(&png),
        "--json",
        s(&json),
    ]);
    assert!(
        e.contains(&format!("{id}.label")) && e.contains("insertions.jsonl says"),
        "{e}"
    );
    assert!(!png.exists() && !json.exists());
}
