//! `lidar-ood audit` (issue "No shortcuts"): rules of one line that look only at what the
//! sensor writes, scored as methods. On the generator's output of real KITTI scans they must
//! not find the objects by intensity value or file position; on a dataset with the old
//! shortcuts planted back (objects appended last, intensities off the 0.01 grid) they must.

mod common;

use std::path::Path;

use common::*;
use lidar_ood::io::{read_labeled_scan, write_labels, write_scan, Label, Point};
use serde_json::Value;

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

/// Added to an intensity on the 0.01 grid, it puts it off the grid.
const OFF_GRID: f32 = 0.001_234_5;

/// Rewrite each scan `insertions.jsonl` lists with `f`, its points and labels in file order.
fn rewrite_scans(dataset: &Path, f: impl Fn(&mut Vec<Point>, &mut Vec<Label>)) {
    for line in lidar_ood::dataset::read_insertions(dataset).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let dir = dataset.join("sequences").join(seq);
        let (bin, label) = (
            dir.join(format!("velodyne/{id}.bin")),
            dir.join(format!("labels/{id}.label")),
        );
        let (mut points, mut labels) = read_labeled_scan(&bin, &label).unwrap();
        f(&mut points, &mut labels);
        write_scan(&bin, &points).unwrap();
        write_labels(&label, &labels).unwrap();
    }
}

/// Move every anomaly point of each scan to the end of its file, object by object, and put its
/// intensity off the 0.01 grid: the dataset as the generator wrote it before this issue.
fn plant_shortcuts(dataset: &Path) {
    rewrite_scans(dataset, |points, labels| {
        let (mut p, mut l) = (Vec::new(), Vec::new());
        let (mut op, mut ol) = (Vec::new(), Vec::new());
        for (q, m) in points.drain(..).zip(labels.drain(..)) {
            if m.semantic() == 2 {
                op.push([q[0], q[1], q[2], q[3] + OFF_GRID]);
                ol.push(m);
            } else {
                p.push(q);
                l.push(m);
            }
        }
        p.extend(op);
        l.extend(ol);
        (*points, *labels) = (p, l);
    });
}

/// Write every run of consecutive object points of each scan backwards: a sensor never writes
/// its returns against the turn.
fn plant_backward_runs(dataset: &Path) {
    rewrite_scans(dataset, |points, labels| {
        let mut i = 0;
        while i < points.len() {
            let j = (i..points.len())
                .find(|&k| labels[k].semantic() != 2)
                .unwrap_or(points.len());
            points[i..j].reverse();
            labels[i..j].reverse();
            i = j + 1;
        }
    });
}

/// Turn the end points of every run of consecutive object points of each scan towards the
/// scan's return beside them by 0.7 of the scan's median step along its turns, about the
/// frame's axis (the sensor, moving less than a metre, sees nearly the same angle): the
/// object's edge then comes 0.3 of a step after the scan's last return where the sensor's
/// next firing comes a whole step on.
fn plant_close_edges(dataset: &Path) {
    rewrite_scans(dataset, |points, labels| {
        let az = |p: &Point| (p[1] as f64).atan2(p[0] as f64);
        let wrap = |d: f64| {
            (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        };
        let mut steps: Vec<f64> = (points.windows(2))
            .map(|w| wrap(az(&w[1]) - az(&w[0])))
            .filter(|d| d.abs() < 5f64.to_radians())
            .collect();
        steps.sort_by(f64::total_cmp);
        let turn = steps[steps.len() / 2];
        let turn_by = |p: &mut Point, angle: f64| {
            let (s, c) = angle.sin_cos();
            let (x, y) = (p[0] as f64, p[1] as f64);
            (p[0], p[1]) = ((c * x - s * y) as f32, (s * x + c * y) as f32);
        };
        let along_turn = |a: &Point, b: &Point| wrap(az(b) - az(a)).abs() < 5f64.to_radians();
        let object = |m: &Label| m.semantic() == 2;
        for i in 1..points.len() {
            if object(&labels[i])
                && !object(&labels[i - 1])
                && along_turn(&points[i - 1], &points[i])
            {
                turn_by(&mut points[i], -0.7 * turn);
            }
            if object(&labels[i - 1])
                && !object(&labels[i])
                && along_turn(&points[i - 1], &points[i])
            {
                turn_by(&mut points[i - 1], 0.7 * turn);
            }
        }
    });
}

/// Put the intensity of every point of `class`'s objects off the 0.01 grid, the other objects
/// left as they are.
fn plant_off_grid(dataset: &Path, class: &str) {
    for line in lidar_ood::dataset::read_insertions(dataset).unwrap() {
        let planted: Vec<u16> = (line.objects.iter())
            .filter(|o| o.class == class)
            .map(|o| o.instance)
            .collect();
        if planted.is_empty() {
            continue;
        }
        let (seq, id) = line.sequence_and_id();
        let (mut points, labels) = labelled_scan(dataset, seq, id);
        for (q, m) in points.iter_mut().zip(&labels) {
            if m.semantic() == 2 && planted.contains(&m.instance()) {
                q[3] += OFF_GRID;
            }
        }
        let bin = dataset.join(format!("sequences/{seq}/velodyne/{id}.bin"));
        write_scan(&bin, &points).unwrap();
    }
}

/// Each rule's AUROC by inserted class: the classes' points are the rule's positives, and
/// their AUROCs, weighted by points, are the rule's. The classes with their objects and points.
fn check_by_class(report: &Value) -> Vec<(String, (u64, u64))> {
    // Each class's ρ is the table's (the paper's, in `reflectivity.toml`), and so is ρ̄.
    let table: toml::Table =
        (std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("reflectivity.toml")))
            .unwrap()
            .parse()
            .unwrap();
    let rho = table["rho"].as_table().unwrap();
    let mean = rho.values().map(|v| v.as_float().unwrap()).sum::<f64>() / rho.len() as f64;
    assert!((num(report, "rho_mean") - mean).abs() < 1e-12, "{mean}");
    let mut classes = Vec::new();
    for d in report["detectors"].as_array().unwrap() {
        let rows = d["by_class"].as_array().unwrap_or_else(|| panic!("{d}"));
        let points: u64 = rows.iter().map(|r| r["points"].as_u64().unwrap()).sum();
        assert_eq!(points, d["positives"].as_u64().unwrap(), "{d}");
        let weighted: f64 = (rows.iter())
            .map(|r| num(r, "auroc") * r["points"].as_u64().unwrap() as f64)
            .sum();
        let mean = weighted / points as f64;
        assert!((mean - num(d, "auroc")).abs() < 1e-6, "{mean} against {d}");
        for r in rows {
            assert!(r["objects"].as_u64().unwrap() >= 1, "{r}");
            assert_ne!(r["class"], "(unlisted)", "every object is listed: {r}");
            let class = r["class"].as_str().unwrap();
            assert_eq!(num(r, "rho"), rho[class].as_float().unwrap(), "{r}");
        }
        let count = |r: &Value, key: &str| r[key].as_u64().unwrap();
        classes = (rows.iter())
            .map(|r| {
                let class = r["class"].as_str().unwrap().to_string();
                (class, (count(r, "objects"), count(r, "points")))
            })
            .collect();
    }
    classes
}

/// Each class's objects with an evaluated point and their evaluated points, counted from the
/// files: points 2.5-50 m out (float32 range, as the STU script computes it), in scans of 5 or
/// more such anomaly points.
fn evaluated_by_class(dataset: &Path) -> std::collections::BTreeMap<String, (u64, u64)> {
    let mut by_class = std::collections::BTreeMap::new();
    for line in lidar_ood::dataset::read_insertions(dataset).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let (points, labels) = labelled_scan(dataset, seq, id);
        let evaluated: Vec<u16> = (points.iter().zip(&labels))
            .filter(|(q, m)| {
                let r = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                m.semantic() == 2 && (2.5..=50.0).contains(&r)
            })
            .map(|(_, m)| m.instance())
            .collect();
        if evaluated.len() < 5 {
            continue;
        }
        for o in &line.objects {
            let n = evaluated.iter().filter(|&&i| i == o.instance).count() as u64;
            if n > 0 {
                let e = by_class.entry(o.class.clone()).or_insert((0, 0));
                *e = (e.0 + 1, e.1 + n);
            }
        }
    }
    by_class
}

fn class_auroc(d: &Value, class: &str) -> f64 {
    let rows = d["by_class"].as_array().unwrap();
    num(rows.iter().find(|r| r["class"] == class).unwrap(), "auroc")
}

#[test]
fn no_trivial_rule_finds_the_objects_of_real_kitti_scans_by_value_or_order_but_planted_ones_do() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, dir.path());
    let base = inputs.base.clone();
    for mode in ["range-image", "raycast", "raycast-moving"] {
        let out = dir.path().join(mode);
        inputs.generate(&out, mode, "none");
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
        // Each rule's AUROC comes with its interval over resamples of the 12 scans, read the
        // same way round, around it.
        for d in report["detectors"].as_array().unwrap() {
            let i = &d["auroc_interval"];
            let (low, high, auroc) = (num(i, "low"), num(i, "high"), num(d, "auroc"));
            assert!(low <= auroc && auroc <= high && low < high, "{mode}: {d}");
            assert!(low >= 0.0 && high <= 100.0, "{mode}: {d}");
        }
        // The two detectors: at most 2 % AP (chance is well under 1 %), and no longer
        // near-perfect. (Their AUROC is not yet at the 60: the object intensities'
        // distribution and the objects standing on the lower rings still tell, see README.)
        for name in ["intensity-rarity", "file-position"] {
            let d = detector(&report, name);
            assert!(num(d, "ap") <= 2.0, "{mode}: {name} {d}");
            assert!(num(d, "auroc") <= 75.0, "{mode}: {name} {d}");
        }
        // The paper's range image re-projects each object point at its row's centre, between
        // the sensor's rings: a rule that reads the rings off the file finds them. So does it
        // find `raycast`'s (cast from where the sweep started, off the moving sensor's rings),
        // and not `raycast-moving`'s, cast from where the sensor was (docs/audit.md, "The
        // ring-residual rule").
        let ring = detector(&report, "ring-residual");
        match mode {
            "range-image" => {
                assert!(
                    num(ring, "auroc") > 90.0 && num(ring, "ap") > 20.0,
                    "{ring}"
                )
            }
            "raycast" => assert!(num(ring, "ap") > 5.0, "{ring}"),
            // Reversed, a little: its rays go through the returns behind the objects, the
            // road's mostly, which lie nearer their rings than the scan's average return.
            _ => {
                assert!(num(ring, "ap") <= 2.0, "{mode}: {ring}");
                assert!(num(ring, "auroc") <= 70.0, "{mode}: {ring}");
            }
        }
        // At a depth edge an object's first and last returns along a ring come a step from the
        // scan's, as the sensor fires them; planted a third of a step away, they are found.
        if mode == "raycast-moving" {
            let edge = detector(&report, "depth-edge-gap");
            assert!(num(edge, "auroc") <= 55.0, "{edge}");
            assert!(num(edge, "ap") <= chance + 0.2, "{edge}");
            // Real rings fire half steps, so the scan has close depth edges of its own and the
            // rule is never strong; the objects' planted ones show at their runs' ends (50.3 to
            // 51.9 here).
            plant_close_edges(&out);
            let planted = audit_json(&out, &[]);
            let (before, after) = (edge, detector(&planted, "depth-edge-gap"));
            assert_eq!(num(after, "direction"), 1.0, "{after}");
            assert!(num(after, "auroc") > num(before, "auroc") + 1.0, "{after}");
            assert!(num(after, "ap") > num(before, "ap"), "{after}");
        }
        // Written as the sensor fired them: no object point steps back along its turn more
        // often than a real one, seen from where the sensor was; written backwards, run by
        // run, they all do.
        if mode == "raycast-moving" {
            let order = detector(&report, "firing-order");
            assert!(num(order, "auroc") <= 55.0, "{order}");
            assert!(num(order, "ap") <= chance + 0.2, "{order}");
            plant_backward_runs(&out);
            let planted = audit_json(&out, &[]);
            let order = detector(&planted, "firing-order");
            assert!(num(order, "auroc") > 90.0, "{order}");
        }
        if mode == "raycast" {
            // Class by class: an artifact planted on one class is found in that class alone.
            let classes = check_by_class(&report);
            let counted: Vec<_> = evaluated_by_class(&out).into_iter().collect();
            assert_eq!(classes, counted);
            let (planted_class, _) = (classes.iter())
                .max_by_key(|(_, (_, p))| *p)
                .unwrap()
                .clone();
            plant_off_grid(&out, &planted_class);
            let one = audit_json(&out, &[]);
            check_by_class(&one);
            for name in ["intensity-rarity", "intensity-step"] {
                let (before, after) = (detector(&report, name), detector(&one, name));
                assert!(class_auroc(after, &planted_class) > 95.0, "{after}");
                for (class, _) in classes.iter().filter(|(c, _)| *c != planted_class) {
                    let (b, a) = (class_auroc(before, class), class_auroc(after, class));
                    assert!((a - b).abs() < 2.0, "{name}, {class}: {b} to {a}");
                }
            }
            // The shortcuts planted back are found at once.
            plant_shortcuts(&out);
            let planted = audit_json(&out, &[]);
            let rare = detector(&planted, "intensity-rarity");
            assert!(
                num(rare, "auroc") > 95.0 && num(rare, "ap") > 20.0,
                "{rare}"
            );
            assert!(num(&rare["auroc_interval"], "low") > 90.0, "{rare}");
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

/// The instances of `classes` (raw SemanticKITTI ids) with at least 10 points in a label file,
/// counted here from the file itself.
fn instances_in(labels: &Path, classes: &[u16]) -> usize {
    let mut count = std::collections::BTreeMap::<(u16, u16), usize>::new();
    for l in lidar_ood::io::read_labels(labels).unwrap() {
        if l.instance() != 0 && classes.contains(&l.semantic()) {
            *count.entry((l.semantic(), l.instance())).or_default() += 1;
        }
    }
    count.values().filter(|&&n| n >= 10).count()
}

#[test]
fn audit_base_compares_each_inserted_object_with_the_real_cars_of_its_base_scans() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, dir.path());
    let base = inputs.base.clone();
    let out = dir.path().join("moving");
    inputs.generate(&out, "raycast-moving", "none");
    let png = dir.path().join("png");
    let report = audit_json(&out, &["--base", s(&base), "--png-dir", s(&png)]);
    let o = &report["objects"];
    eprintln!("{}", serde_json::to_string_pretty(&o["cues"]).unwrap());
    eprintln!("combined {}", o["combined"]);
    // The real objects are SemanticKITTI's panoptic things; in these scans 13 cars and a
    // moving motorcyclist of 10+ points each, counted from the label files.
    let things: Vec<u16> = vec![
        10, 11, 15, 18, 20, 30, 31, 32, 252, 253, 254, 255, 256, 257, 258, 259,
    ];
    let expected: usize = (0..12)
        .map(|i| {
            instances_in(
                &base.join(format!("sequences/00/labels/{i:06}.label")),
                &things,
            )
        })
        .sum();
    assert_eq!(o["real"].as_u64().unwrap() as usize, expected);
    assert_eq!(expected, 12 * 13);
    // Every inserted object of 10+ points is there, by its own instance.
    let inserted: usize = lidar_ood::dataset::read_insertions(&out)
        .unwrap()
        .iter()
        .map(|l| {
            let (seq, id) = l.sequence_and_id();
            instances_in(
                &out.join(format!("sequences/{seq}/labels/{id}.label")),
                &[2],
            )
        })
        .sum();
    assert!(inserted > 5, "{inserted}");
    assert_eq!(o["inserted"].as_u64().unwrap() as usize, inserted);
    let cue = |name: &str| {
        o["cues"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["cue"] == name)
            .unwrap_or_else(|| panic!("no cue {name}"))
            .clone()
    };
    // What the issue "Sensor effects from the scan" measured: the real cars return exact
    // zeros, the inserted objects never do, and their surfaces are smoother; the return rate
    // inside the silhouette is at parity.
    let zeros = cue("zero-share");
    assert_eq!(num(&zeros, "inserted_median"), 0.0, "{zeros}");
    assert!(num(&zeros, "real_median") > 0.1, "{zeros}");
    assert!(
        num(&zeros, "auroc") > 0.9 && zeros["inserted_are"] == "lower",
        "{zeros}"
    );
    let noise = cue("surface-noise");
    assert!(
        num(&noise, "inserted_median") < num(&noise, "real_median"),
        "{noise}"
    );
    let rate = cue("return-rate");
    assert!(
        num(&rate, "real_median") > 0.8 && num(&rate, "inserted_median") > 0.8,
        "{rate}"
    );
    let combined = num(&o["combined"], "auroc");
    assert!(
        combined > 0.9,
        "the cues together tell them apart today: {combined}"
    );
    // Each with its interval over resamples of the 12 scans, around it (to the rounding of
    // sums of fractional weights).
    for c in o["cues"].as_array().unwrap().iter().chain([&o["combined"]]) {
        let i = &c["auroc_interval"];
        let (low, high, auroc) = (num(i, "low"), num(i, "high"), num(c, "auroc"));
        let eps = 1e-9;
        assert!(
            low <= auroc + eps && auroc <= high + eps && high <= 1.0 + eps,
            "{c}"
        );
    }
    assert!(num(&zeros["auroc_interval"], "low") > 0.9, "{zeros}");
    // The trivial rules on the base scans, the real objects the positives: counted here from
    // the files (thing points, labelled, 2.5-50 m out, STU's float32 range), every rule's.
    let rules = &o["real_object_rules"];
    let mut positives = 0u64;
    for i in 0..12 {
        let (p, l) = labelled_scan(&base, "00", &format!("{i:06}"));
        let n = (p.iter().zip(&l))
            .filter(|(q, l)| {
                let r = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                things.contains(&l.semantic()) && (2.5..=50.0).contains(&r)
            })
            .count() as u64;
        if n >= 5 {
            positives += n;
        }
    }
    let detectors = rules["detectors"].as_array().unwrap();
    assert_eq!(
        detectors.len(),
        report["detectors"].as_array().unwrap().len()
    );
    for d in detectors {
        assert_eq!(d["positives"].as_u64().unwrap(), positives, "{}", d["name"]);
    }
    // The same as `audit` of a plain folder (no dataset.json: the manifest's anomaly label)
    // whose label files say so: the base with its thing points relabelled 2.
    let plain = dir.path().join("things-as-anomalies/sequences/00");
    for sub in ["velodyne", "labels"] {
        std::fs::create_dir_all(plain.join(sub)).unwrap();
    }
    for i in 0..12 {
        let b = base.join("sequences/00");
        std::fs::copy(
            b.join(format!("velodyne/{i:06}.bin")),
            plain.join(format!("velodyne/{i:06}.bin")),
        )
        .unwrap();
        let l = lidar_ood::io::read_labels(&b.join(format!("labels/{i:06}.label"))).unwrap();
        let l: Vec<_> = (l.into_iter())
            .map(|l| match things.contains(&l.semantic()) {
                true => lidar_ood::io::Label::new(2, l.instance()),
                false => l,
            })
            .collect();
        let path = plain.join(format!("labels/{i:06}.label"));
        std::fs::write(path, lidar_ood::io::label_bytes(&l)).unwrap();
    }
    let on_disk = audit_json(&dir.path().join("things-as-anomalies"), &[]);
    assert_eq!(&on_disk["detectors"], &rules["detectors"]);
    // Real cars are dark: many read exactly 0, which the zero rule finds in them and not in
    // the objects (the paper's mode never writes a 0).
    let real_rule = |name: &str| {
        let d = detectors.iter().find(|d| d["name"] == name).unwrap();
        num(d, "auroc")
    };
    assert!(real_rule("zero-intensity") > 60.0);
    assert!(num(detector(&report, "zero-intensity"), "auroc") < 56.0);
    // The histograms: one PNG of the six cues.
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(png.join("object-cues.png")).unwrap(),
    ));
    let info = decoder.read_info().unwrap();
    assert_eq!((info.info().width, info.info().height), (1500, 900));
    // The same numbers whatever the thread count.
    let again = audit_json(&out, &["--base", s(&base), "--jobs", "1"]);
    assert_eq!(again["objects"], report["objects"]);
    assert_eq!(again["detectors"], report["detectors"]);
    // A class the label table does not have is named; a base without the labels is named.
    let err = run_err(&[
        "audit",
        "--dataset",
        s(&out),
        "--base",
        s(&base),
        "--real-objects",
        "car,chair",
    ]);
    assert!(err.contains("\"chair\""), "{err}");
    let label = base.join("sequences/00/labels/000003.label");
    std::fs::remove_file(&label).unwrap();
    let err = run_err(&["audit", "--dataset", s(&out), "--base", s(&base)]);
    assert!(err.contains("000003.label"), "{err}");
}

/// Values per hundredth of a scan's nonzero intensities (KITTI's 0.01 grid).
fn hundredths(values: impl Iterator<Item = f32>) -> Vec<f64> {
    let mut n = vec![0.0; 101];
    for v in values.filter(|&v| v > 0.0) {
        n[((v as f64 * 100.0).round() as usize).min(100)] += 1.0;
    }
    n
}

/// Over the hundredths 10-60: the mean count on the steps the scan holds more of than its two
/// neighbours' mean (its comb's high teeth) over the mean on the others.
fn tooth_contrast(counts: &[f64], scan: &[f64]) -> f64 {
    let high = |k: usize| 2.0 * scan[k] > scan[k - 1] + scan[k + 1];
    let mean = |pick: bool| {
        let v: Vec<f64> = (10..60)
            .filter(|&k| high(k) == pick)
            .map(|k| counts[k])
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    mean(true) / mean(false)
}

/// KITTI stores its 8-bit intensity codes as hundredths, two or three codes to a hundredth,
/// and a real scan holds about 1.5x as many values on a hundredth of three as on its neighbours
/// (a comb in its histogram). The generator reads that off every real KITTI scan here, and
/// writes its objects' values through the codes: they fill the comb's teeth as the scan's own
/// returns do, judged by the teeth of the base scan's own histogram (values rounded straight
/// to hundredths fill high and low teeth alike, 0.97-1.03x).
#[test]
fn object_intensities_fill_the_teeth_of_kittis_codes_as_the_real_returns_do() {
    let Some(real) = real_data() else { return };
    for scan in [
        "semantickitti/sequences/00/velodyne/000000.bin",
        "semantickitti/sequences/00/velodyne/000003.bin",
        "kitti_object/training/velodyne/004139.bin",
    ] {
        let points = lidar_ood::io::read_scan(&real.join(scan)).unwrap();
        let g = lidar_ood::intensity::IntensityGrid::detect(points.iter().map(|p| p[3])).unwrap();
        assert_eq!(g.resolution(), "1/100 of 1/256", "{scan}");
    }
    let dir = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, dir.path());
    let out = dir.path().join("moving");
    inputs.generate(&out, "raycast-moving", "none");
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(
        meta["statistics"]["intensity_resolution"],
        serde_json::json!({"1/100 of 1/256": 12})
    );
    let base =
        lidar_ood::io::read_scan(&inputs.base.join("sequences/00/velodyne/000000.bin")).unwrap();
    let scan = hundredths(base.iter().map(|p| p[3]));
    let mut objects = vec![0.0; 101];
    for line in lidar_ood::dataset::read_insertions(&out).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let (points, labels) = labelled_scan(&out, seq, id);
        let values = (points.iter().zip(&labels))
            .filter(|(_, l)| l.semantic() == 2)
            .map(|(p, _)| p[3]);
        for (o, n) in objects.iter_mut().zip(hundredths(values)) {
            *o += n;
        }
    }
    let (real_teeth, object_teeth) = (
        tooth_contrast(&scan, &scan),
        tooth_contrast(&objects, &scan),
    );
    eprintln!("teeth: the scan's {real_teeth:.2}, the objects' {object_teeth:.2}");
    assert!(real_teeth > 1.4, "{real_teeth}");
    assert!(
        object_teeth > 1.25,
        "the objects' values fill the teeth {object_teeth:.2}x"
    );
}
