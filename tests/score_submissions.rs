//! Scoring what submitters have: object metrics from point scores alone, `.npy` scores, and
//! the table formats for papers.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use lidar_ood::dataset::read_insertions;
use lidar_ood::io::{read_labels, read_scan};

/// A generated synthetic multi split with objects, and its scan list (seq, id, points).
fn dataset(dir: &Path) -> (PathBuf, Vec<(String, String, usize)>) {
    let (base, modelnet) = synthetic_inputs(dir, 8);
    let out = dir.join("ood");
    let mut a = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
    a.extend(["--seed", "4"]);
    run_ok(&a);
    let scans = read_insertions(&out)
        .unwrap()
        .iter()
        .map(|l| {
            let (seq, id) = l.sequence_and_id();
            (seq.to_string(), id.to_string(), l.points)
        })
        .collect();
    (out, scans)
}

/// Write one method's scores, `f(seq, id) -> scores`, as `<id>.<ext>` via `encode`.
fn write_method(
    root: &Path,
    scans: &[(String, String, usize)],
    ext: &str,
    f: impl Fn(&str, &str) -> Vec<f32>,
    encode: impl Fn(&[f32]) -> Vec<u8>,
) -> PathBuf {
    for (seq, id, _) in scans {
        let d = root.join("sequences").join(seq).join("scores");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(format!("{id}.{ext}")), encode(&f(seq, id))).unwrap();
    }
    root.to_path_buf()
}

fn txt(v: &[f32]) -> Vec<u8> {
    // Shortest round-trip decimals: the text parses back to the same float32.
    v.iter()
        .map(|x| format!("{x}\n"))
        .collect::<String>()
        .into_bytes()
}

/// A `.npy` file as `np.save` writes it (format 1.0), with the given header fields and data.
fn npy(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header = format!("{dict}{}\n", " ".repeat(pad));
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

fn npy_f32(v: &[f32]) -> Vec<u8> {
    let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    npy("<f4", false, &format!("({},)", v.len()), &data)
}

fn npy_f64(v: &[f32]) -> Vec<u8> {
    let data: Vec<u8> = v.iter().flat_map(|x| (*x as f64).to_le_bytes()).collect();
    npy("<f8", false, &format!("({},)", v.len()), &data)
}

fn npy_f16(v: &[f32]) -> Vec<u8> {
    let data: Vec<u8> = v
        .iter()
        .flat_map(|x| half::f16::from_f32(*x).to_le_bytes())
        .collect();
    npy("<f2", false, &format!("({},)", v.len()), &data)
}

/// Deterministic, informative scores: anomaly points high, others spread.
fn informative(ood: &Path) -> impl Fn(&str, &str) -> Vec<f32> + '_ {
    move |seq, id| {
        let labels = read_labels(&ood.join(format!("sequences/{seq}/labels/{id}.label"))).unwrap();
        labels
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let jitter = ((k * 7919) % 1000) as f32 / 1000.0;
                if l.semantic() == 2 {
                    0.5 + 0.5 * jitter
                } else {
                    0.8 * jitter
                }
            })
            .collect()
    }
}

fn score_json(ood: &Path, methods: &[&Path], extra: &[&str], dir: &Path) -> serde_json::Value {
    let json = dir.join(format!("score-{}.json", methods.len() + extra.len()));
    let mut a = vec!["score", "--dataset", s(ood)];
    for m in methods {
        a.extend(["--predictions", s(m)]);
    }
    a.extend(extra);
    a.extend(["--json", s(&json)]);
    run_ok(&a);
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

#[test]
fn npy_scores_score_as_their_text_and_bad_arrays_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (ood, scans) = dataset(dir.path());
    let f = informative(&ood);
    // Scores exactly representable in float16, so all four files hold the same values.
    let f16_exact = |seq: &str, id: &str| -> Vec<f32> {
        f(seq, id)
            .iter()
            .map(|v| half::f16::from_f32(*v).to_f32())
            .collect()
    };
    let t = write_method(&dir.path().join("txt"), &scans, "txt", f16_exact, txt);
    let a = write_method(&dir.path().join("f32"), &scans, "npy", f16_exact, npy_f32);
    let b = write_method(&dir.path().join("f64"), &scans, "npy", f16_exact, npy_f64);
    let c = write_method(&dir.path().join("f16"), &scans, "npy", f16_exact, npy_f16);
    let r = score_json(&ood, &[&t, &a, &b, &c], &[], dir.path());
    let m = r["methods"].as_array().unwrap();
    for other in &m[1..] {
        for k in ["auroc", "fpr95", "ap", "threshold"] {
            assert_eq!(
                m[0][k], other[k],
                "{k}: {} vs {}",
                m[0]["name"], other["name"]
            );
        }
        assert_eq!(m[0]["range_ap"], other["range_ap"]);
    }
    assert!(m[0]["auroc"].as_f64().unwrap() > 80.0, "{}", m[0]);

    // Arrays a submitter may get wrong: each is refused naming the file and the fault.
    let (seq, id, n) = scans[0].clone();
    let n32: Vec<u8> = (0..n).flat_map(|_| 0.5f32.to_le_bytes()).collect();
    let shape = format!("({n},)");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "object dtype",
            npy("|O", false, &shape, &[]),
            "'|O' is not float16",
        ),
        ("2-D", npy("<f4", false, &format!("({n}, 1)"), &n32), "1-D"),
        ("Fortran order", npy("<f4", true, &shape, &n32), "Fortran"),
        ("big-endian", npy(">f4", false, &shape, &n32), "big-endian"),
        ("integers", npy("<i4", false, &shape, &n32), "not float16"),
        (
            "truncated",
            npy("<f4", false, &shape, &n32[..n32.len() - 4]),
            "truncated",
        ),
        ("not npy", b"0.5\n".to_vec(), "not a readable .npy"),
        (
            "wrong count",
            npy_f32(&vec![0.5; n - 1]),
            "scores but the scan has",
        ),
    ];
    for (what, bytes, why) in cases {
        let bad = dir.path().join(format!("bad-{}", what.replace(' ', "-")));
        write_method(&bad, &scans, "npy", |s, i| f(s, i), npy_f32);
        let file = bad.join(format!("sequences/{seq}/scores/{id}.npy"));
        std::fs::write(&file, bytes).unwrap();
        let e = run_err(&["score", "--dataset", s(&ood), "--predictions", s(&bad)]);
        assert!(
            e.contains(&file.display().to_string()) && e.contains(why),
            "{what}: {e}"
        );
    }
}

#[test]
fn instances_from_scores_find_the_inserted_objects() {
    let dir = tempfile::tempdir().unwrap();
    let (ood, scans) = dataset(dir.path());
    // A perfect detector: 1 on anomaly points, 0 elsewhere. Its clusters are the objects.
    let oracle = write_method(
        &dir.path().join("oracle"),
        &scans,
        "bin",
        |seq, id| {
            read_labels(&ood.join(format!("sequences/{seq}/labels/{id}.label")))
                .unwrap()
                .iter()
                .map(|l| (l.semantic() == 2) as u8 as f32)
                .collect()
        },
        |v| v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    );
    let r = score_json(&ood, &[&oracle], &["--instances-from-scores"], dir.path());
    let m = &r["methods"][0];
    let o = &m["object"];
    assert_eq!(m["instances"]["from"], "scores", "{m}");
    assert_eq!(m["instances"]["threshold"], 0.5);
    assert_eq!(m["instances"]["radius_m"], 1.0);
    // Every scored object (>= 5 evaluated points) is found, nothing else is predicted.
    let objects: usize = read_insertions(&ood)
        .unwrap()
        .iter()
        .map(|l| l.objects.len())
        .sum();
    assert!(o["tp"].as_u64().unwrap() >= 1, "{o}");
    assert_eq!(o["fp"], 0, "{o}");
    assert_eq!(o["fn"], 0, "{o}");
    assert!(o["tp"].as_u64().unwrap() as usize <= objects);
    assert!(o["sq"].as_f64().unwrap() > 99.0, "{o}");

    // At the method's own FPR@95 threshold: recorded, and the same objects.
    let r = score_json(
        &ood,
        &[&oracle],
        &["--instances-from-scores", "--at-fpr95"],
        dir.path(),
    );
    let m = &r["methods"][0];
    assert_eq!(m["instances"]["rule"], "at-fpr95", "{m}");
    assert_eq!(m["instances"]["threshold"], m["threshold"]);
    assert_eq!(m["object"]["tp"], o["tp"]);

    // A radius below the beam spacing splits objects apart: more clusters, worse PQ.
    let r = score_json(
        &ood,
        &[&oracle],
        &["--instances-from-scores", "--cluster-radius", "0.05"],
        dir.path(),
    );
    assert!(r["methods"][0]["object"]["pq"].as_f64().unwrap() < o["pq"].as_f64().unwrap());
}

#[test]
fn tables_for_papers() {
    let dir = tempfile::tempdir().unwrap();
    let (ood, scans) = dataset(dir.path());
    let f = informative(&ood);
    let good = write_method(&dir.path().join("good"), &scans, "txt", &f, txt);
    let flat = write_method(
        &dir.path().join("flat_method"),
        &scans,
        "txt",
        |seq, id| {
            let n = read_scan(&ood.join(format!("sequences/{seq}/velodyne/{id}.bin")))
                .unwrap()
                .len();
            vec![0.5; n]
        },
        txt,
    );
    let table = |format: &str| {
        run_ok(&[
            "score",
            "--dataset",
            s(&ood),
            "--predictions",
            s(&good),
            "--predictions",
            s(&flat),
            "--format",
            format,
        ])
    };
    let r = score_json(&ood, &[&good, &flat], &[], dir.path());
    let ap = format!("{:.2}", r["methods"][0]["ap"].as_f64().unwrap());
    let fpr = format!("{:.2}", r["methods"][0]["fpr95"].as_f64().unwrap());

    let md = table("markdown");
    let lines: Vec<&str> = md.lines().collect();
    assert!(
        lines[0].starts_with("| method | AUROC | FPR@95 | AP | AP 2.5-10 m"),
        "{md}"
    );
    assert_eq!(lines.len(), 4, "{md}");
    // The better method is bold in AP, and in FPR@95 (lower is better).
    assert!(lines[2].contains(&format!("**{ap}**")), "{md}");
    assert!(lines[2].contains(&format!("**{fpr}**")), "{md}");
    assert!(!lines[3].contains("**"), "{md}");

    let tex = table("latex");
    assert!(
        tex.contains("\\begin{tabular}") && tex.contains("\\end{tabular}"),
        "{tex}"
    );
    assert!(tex.contains(&format!("\\textbf{{{ap}}}")), "{tex}");
    assert!(tex.contains("flat\\_method"), "{tex}");

    let csv = table("csv");
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(rows.iter().all(|r| r.len() == rows[0].len()), "{csv}");
    assert_eq!(rows[1][0], "good");
    assert_eq!(rows[1][3], ap, "{csv}");
    assert!(!csv.contains("**"));
}
