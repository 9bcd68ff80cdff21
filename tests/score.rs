//! `lidar-ood score` against scikit-learn / STU reference values (golden/make_reference.py),
//! plus bad prediction input.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::io::{write_labels, write_scan, Label};
use serde_json::Value;

fn golden(name: &str) -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("golden")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn labels_of(v: &Value) -> Vec<Label> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|l| Label(l.as_u64().unwrap() as u32))
        .collect()
}

/// Build the dataset, predictions and (if present) instance folders of one golden case.
fn build_case(root: &Path, case: &Value) -> (PathBuf, PathBuf, Option<PathBuf>) {
    let (ds, pred, inst) = (root.join("dataset"), root.join("pred"), root.join("inst"));
    let mut has_inst = false;
    for scan in case.as_array().unwrap() {
        let id = scan["id"].as_str().unwrap();
        let pts: Vec<[f32; 4]> = scan["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let c: Vec<f32> = p
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap() as f32)
                    .collect();
                [c[0], c[1], c[2], 0.0]
            })
            .collect();
        write_scan(&ds.join(format!("sequences/08/velodyne/{id}.bin")), &pts).unwrap();
        write_labels(
            &ds.join(format!("sequences/08/labels/{id}.label")),
            &labels_of(&scan["labels"]),
        )
        .unwrap();
        let txt: String = scan["scores"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| format!("{}\n", s.as_str().unwrap()))
            .collect();
        let p = pred.join(format!("sequences/08/scores/{id}.txt"));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, txt).unwrap();
        if scan.get("instances").is_some() {
            write_labels(
                &inst.join(format!("08/{id}.label")),
                &labels_of(&scan["instances"]),
            )
            .unwrap();
            has_inst = true;
        }
        if scan.get("semantic").is_some() {
            write_labels(
                &pred.join(format!("sequences/08/predictions/{id}.label")),
                &labels_of(&scan["semantic"]),
            )
            .unwrap();
        }
    }
    (ds, pred, has_inst.then_some(inst))
}

fn close(a: &Value, b: &Value, what: &str) {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-9, "{what}: ours {x} vs reference {y}"),
        _ => assert!(
            a.is_null() && b.is_null(),
            "{what}: ours {a} vs reference {b}"
        ),
    }
}

/// `score --dataset DS --predictions PRED --anomaly-label 2`, for more arguments to follow.
fn score_args<'a>(ds: &'a Path, pred: &'a Path) -> Vec<&'a str> {
    vec![
        "score",
        "--dataset",
        s(ds),
        "--predictions",
        s(pred),
        "--anomaly-label",
        "2",
    ]
}

#[test]
fn matches_scikit_learn_and_stu_to_1e9() {
    let cases = golden("score_cases.json");
    let reference = golden("score_reference.json");
    for (name, case) in cases.as_object().unwrap() {
        let dir = tempfile::tempdir().unwrap();
        let (ds, pred, inst) = build_case(dir.path(), case);
        for protocol in ["stu", "all-scans"] {
            let r = &reference[format!("{name}/{protocol}")];
            let json = dir.path().join(format!("{protocol}.json"));
            let mut args = score_args(&ds, &pred);
            args.extend(["--protocol", protocol, "--json", s(&json)]);
            if let Some(i) = &inst {
                args.extend(["--instances", s(i)]);
            }
            let table = run_ok(&args);
            assert!(table.contains("AUROC"), "{table}");
            let ours: Value =
                serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
            let m = &ours["methods"][0];
            let tag = format!("{name}/{protocol}");
            for k in ["auroc", "fpr95", "ap", "threshold"] {
                close(&m[k], &r[k], &format!("{tag} {k}"));
            }
            assert_eq!(m["scans_scored"], r["scans_scored"], "{tag}");
            for b in 0..5 {
                close(
                    &m["range_ap"][b]["ap"],
                    &r["range_ap"][b],
                    &format!("{tag} range bin {b}"),
                );
            }
            if let Some(o) = r.get("object") {
                for k in ["tp", "fp", "fn"] {
                    assert_eq!(m["object"][k], o[k], "{tag} {k}");
                }
                for k in ["sq", "rq", "pq", "recall_q", "uq"] {
                    close(&m["object"][k], &o[k], &format!("{tag} {k}"));
                }
            }
            if let Some(miou) = r.get("miou") {
                close(&m["semantic"]["miou"], miou, &format!("{tag} mIoU"));
            }
        }
    }
}

#[test]
fn the_report_is_the_same_bytes_at_any_thread_count() {
    // Workers pool points as they take scans; a report must not show which worker took which.
    let cases = golden("score_cases.json");
    for (name, case) in cases.as_object().unwrap() {
        let dir = tempfile::tempdir().unwrap();
        let (ds, pred, inst) = build_case(dir.path(), case);
        let report = |jobs: &str| {
            let json = dir.path().join(format!("jobs-{jobs}.json"));
            let mut args = score_args(&ds, &pred);
            args.extend(["--jobs", jobs, "--json", s(&json)]);
            if let Some(i) = &inst {
                args.extend(["--instances", s(i)]);
            }
            run_ok(&args);
            std::fs::read(&json).unwrap()
        };
        let one = report("1");
        for jobs in ["2", "3"] {
            assert!(
                one == report(jobs),
                "{name}: --jobs {jobs} differs from --jobs 1"
            );
        }
    }
}

#[test]
fn several_methods_give_one_row_each() {
    let cases = golden("score_cases.json");
    let dir = tempfile::tempdir().unwrap();
    let (ds, pred, _) = build_case(dir.path(), &cases["ties"]);
    let copy = dir.path().join("second");
    let copy_pred = copy.join("sequences/08/scores");
    std::fs::create_dir_all(&copy_pred).unwrap();
    for f in std::fs::read_dir(pred.join("sequences/08/scores"))
        .unwrap()
        .flatten()
    {
        // Raw float32 .bin scores: the same numbers, 4 bytes a point.
        let text = std::fs::read_to_string(f.path()).unwrap();
        let bytes: Vec<u8> = text
            .lines()
            .flat_map(|l| (l.parse::<f64>().unwrap() as f32).to_le_bytes())
            .collect();
        std::fs::write(
            copy_pred
                .join(f.path().file_stem().unwrap())
                .with_extension("bin"),
            bytes,
        )
        .unwrap();
    }
    let json = dir.path().join("r.json");
    let mut args = score_args(&ds, &pred);
    args.extend(["--predictions", s(&copy), "--json", s(&json)]);
    let out = run_ok(&args);
    assert!(out.contains("pred") && out.contains("second"), "{out}");
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["methods"].as_array().unwrap().len(), 2);
    assert_eq!(
        r["methods"][0]["ap"], r["methods"][1]["ap"],
        "txt and bin scores agree"
    );
}

#[test]
fn bad_predictions_are_named_errors_and_print_no_metric() {
    let cases = golden("score_cases.json");
    let dir = tempfile::tempdir().unwrap();
    let (ds, pred, _) = build_case(dir.path(), &cases["equal"]);
    let scores = pred.join("sequences/08/scores");
    let f = scores.join("000002.txt");
    let good = std::fs::read_to_string(&f).unwrap();
    let score = |extra: &[&str]| {
        let mut a = score_args(&ds, &pred);
        a.extend_from_slice(extra);
        let o = run(&a);
        assert!(!o.status.success(), "score succeeded on bad input");
        assert!(
            !String::from_utf8_lossy(&o.stdout).contains("AUROC"),
            "a metric was printed"
        );
        String::from_utf8(o.stderr).unwrap()
    };
    // Wrong count.
    let short: String = good.lines().skip(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(&f, short).unwrap();
    let e = score(&[]);
    assert!(
        e.contains("000002.txt") && e.contains("599 scores") && e.contains("600 points"),
        "{e}"
    );
    // Unparsable line and NaN.
    std::fs::write(&f, good.replacen("0.500000", "zero", 1)).unwrap();
    let e = score(&[]);
    assert!(
        e.contains("000002.txt") && e.contains("line 1") && e.contains("not a number"),
        "{e}"
    );
    let mut lines: Vec<&str> = good.lines().collect();
    lines[9] = "nan";
    std::fs::write(&f, lines.join("\n")).unwrap();
    let e = score(&[]);
    assert!(
        e.contains("000002.txt") && e.contains("line 10") && e.contains("not finite"),
        "{e}"
    );
    // Missing and extra files.
    std::fs::remove_file(&f).unwrap();
    let e = score(&[]);
    assert!(e.contains("000002") && e.contains("missing"), "{e}");
    std::fs::write(&f, &good).unwrap();
    std::fs::write(scores.join("000099.txt"), "0.5\n").unwrap();
    let e = score(&[]);
    assert!(e.contains("000099.txt") && e.contains("extra"), "{e}");
    std::fs::remove_file(scores.join("000099.txt")).unwrap();
    // Two score files for one scan (a stale .txt beside a new .bin): neither is guessed.
    let bin = scores.join("000002.bin");
    let values: Vec<f32> = good.lines().map(|l| l.parse().unwrap()).collect();
    std::fs::write(&bin, bytemuck::cast_slice(&values)).unwrap();
    let e = score(&[]);
    assert!(
        e.contains("000002.bin") && e.contains("000002.txt") && e.contains("two score files"),
        "{e}"
    );
    std::fs::remove_file(&bin).unwrap();
    // Empty predictions folder.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = run(&score_args(&ds, &empty));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("empty predictions folder"));
    // No anomaly label and no dataset.json.
    let e = run_err(&["score", "--dataset", s(&ds), "--predictions", s(&pred)]);
    assert!(e.contains("--anomaly-label"), "{e}");
    // Restored, it scores.
    run_ok(&score_args(&ds, &pred));
}

#[test]
fn a_generated_dataset_scores_with_its_own_anomaly_label() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let text = run_ok(&["demo", "--out", s(&out), "--scans", "12"]);
    assert!(text.contains("random") && text.contains("height"), "{text}");
    let json = dir.path().join("r.json");
    run_ok(&[
        "score",
        "--dataset",
        s(&out.join("semantickitti-ood-multi")),
        "--predictions",
        s(&out.join("predictions/multi/random")),
        "--predictions",
        s(&out.join("predictions/multi/height")),
        "--json",
        s(&json),
    ]);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["anomaly_label"], 2);
    let (rand, height) = (&r["methods"][0], &r["methods"][1]);
    let auroc = |m: &Value| m["auroc"].as_f64().unwrap();
    assert!(
        (auroc(rand) - 50.0).abs() < 10.0,
        "random AUROC {}",
        auroc(rand)
    );
    assert!(
        auroc(height) > auroc(rand) + 10.0,
        "geometry should beat chance: {} vs {}",
        auroc(height),
        auroc(rand)
    );
}

/// A scan the STU protocol skips (fewer than 5 anomaly points) still has its score file read
/// and checked: a NaN, an infinity or a line that is no number there is an error naming the
/// file, in every score format, as it is in a scored scan's.
#[test]
fn a_skipped_scans_score_file_is_checked_as_a_scored_ones() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("dataset");
    let points: Vec<[f32; 4]> = (0..100)
        .map(|i| [5.0 + 0.1 * i as f32, 1.0, 0.0, 0.0])
        .collect();
    // 000000 holds 10 anomaly points in range (scored), 000001 none (skipped).
    for (id, anomalies) in [("000000", 10), ("000001", 0)] {
        let labels: Vec<Label> = (0..100)
            .map(|i| Label(if i < anomalies { 2 } else { 40 }))
            .collect();
        write_scan(&ds.join(format!("sequences/08/velodyne/{id}.bin")), &points).unwrap();
        write_labels(&ds.join(format!("sequences/08/labels/{id}.label")), &labels).unwrap();
    }
    let scores: Vec<f32> = (0..100).map(|i| i as f32 / 100.0).collect();
    for ext in ["bin", "txt", "npy"] {
        let pred = dir.path().join(ext);
        let file = |id: &str| pred.join(format!("sequences/08/scores/{id}.{ext}"));
        let write = |id: &str, v: &[f32]| {
            let f = file(id);
            std::fs::create_dir_all(f.parent().unwrap()).unwrap();
            match ext {
                "bin" => std::fs::write(&f, bytemuck::cast_slice(v)).unwrap(),
                "txt" => {
                    let t: String = v.iter().map(|x| format!("{x}\n")).collect();
                    std::fs::write(&f, t).unwrap()
                }
                _ => npyz::to_file_1d(&f, v.iter().copied()).unwrap(),
            }
        };
        write("000000", &scores);
        write("000001", &scores);
        let json = dir.path().join(format!("{ext}.json"));
        let mut args = score_args(&ds, &pred);
        args.extend(["--json", s(&json)]);
        run_ok(&args);
        let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(report["methods"][0]["scans_scored"], 1, "{ext}");
        for bad in [f32::NAN, f32::INFINITY] {
            let mut v = scores.clone();
            v[40] = bad;
            write("000001", &v);
            let e = run_err(&score_args(&ds, &pred));
            assert!(
                e.contains(&format!("000001.{ext}")) && e.contains("finite"),
                "{ext} {bad}: {e}"
            );
        }
        if ext == "txt" {
            // A line that is no number, and one finite in float64 but not in float32 (the
            // scores are read as float32, as .bin ones are), in the skipped scan and the scored.
            for (line, why) in [("4O", "not a number"), ("1e39", "not finite as float32")] {
                for id in ["000001", "000000"] {
                    let t: String = (0..100)
                        .map(|i| match i {
                            40 => format!("{line}\n"),
                            _ => format!("{}\n", scores[i]),
                        })
                        .collect();
                    std::fs::write(file(id), t).unwrap();
                    let e = run_err(&score_args(&ds, &pred));
                    assert!(
                        e.contains(&format!("{id}.txt"))
                            && e.contains("line 41")
                            && e.contains(why),
                        "{e}"
                    );
                    write(id, &scores);
                }
            }
        }
        write("000001", &scores);
    }
}
