//! A dataset is what it claims to be: a folder is resumed only by the run that made it,
//! `verify` catches tampering, and a killed run resumes to the same bytes.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use lidar_ood::dataset::DatasetJson;

fn args<'a>(
    base: &'a Path,
    modelnet: &'a Path,
    out: &'a Path,
    split: &'a str,
    seed: &'a str,
) -> Vec<&'a str> {
    let mut a = generate_cmd("semantickitti-ood", split, base, modelnet, out);
    a.extend(["--seed", seed]);
    a
}

#[test]
fn a_folder_is_only_resumed_by_the_run_that_made_it() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 6);
    let out = dir.path().join("out");
    run_ok(&args(&base, &modelnet, &out, "single", "1"));
    let before = snapshot(&out);

    // Another split and seed into the same folder: refused, saying what differs, untouched.
    let e = run_err(&args(&base, &modelnet, &out, "multi", "2"));
    assert!(e.contains("split") && e.contains("seed"), "{e}");
    assert!(e.contains("nothing was touched"), "{e}");
    assert_eq!(snapshot(&out), before, "a refused run changed the folder");
    // A subset of scans or another shard count is another run too.
    let mut limited = args(&base, &modelnet, &out, "single", "1");
    limited.extend(["--limit", "3"]);
    assert!(run_err(&limited).contains("limit"));
    let mut sharded = args(&base, &modelnet, &out, "single", "1");
    sharded.extend(["--shard", "0/2"]);
    assert!(run_err(&sharded).contains("shards"));
    assert_eq!(snapshot(&out), before);

    // The same run resumes everything (the summary as data, with --json).
    let mut again = args(&base, &modelnet, &out, "single", "1");
    again.push("--json");
    let summary: serde_json::Value = serde_json::from_str(&run_ok(&again)).unwrap();
    assert_eq!(
        (
            &summary["scans_processed"],
            &summary["scans_resumed"],
            &summary["finalized"]
        ),
        (&0.into(), &6.into(), &true.into()),
        "{summary}"
    );
    assert_eq!(snapshot(&out), before);

    // --force starts over: the result is a fresh multi/2 run, nothing of single/1 is left.
    let mut forced = args(&base, &modelnet, &out, "multi", "2");
    forced.push("--force");
    let summary = run_ok(&forced);
    assert!(summary.contains("6 generated, 0 resumed"), "{summary}");
    let fresh = dir.path().join("fresh");
    run_ok(&args(&base, &modelnet, &fresh, "multi", "2"));
    assert_eq!(snapshot(&out), snapshot(&fresh));
    let ds = DatasetJson::read(&out).unwrap();
    assert_eq!((ds.identity.split.as_str(), ds.identity.seed), ("multi", 2));
}

/// A folder another build of lidar-ood began (the same version, other source), or an older
/// tool whose run.json has no source fingerprint: its scans may differ from this build's, so
/// it is not resumed, and the message says why; the folder is untouched.
#[test]
fn a_folder_another_build_began_is_not_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 3);
    let out = dir.path().join("out");
    let mut limited = args(&base, &modelnet, &out, "single", "1");
    limited.extend(["--limit", "3"]);
    run_ok(&limited);
    let run_json = out.join(".lidar-ood/run.json");
    let mut recorded: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&run_json).unwrap()).unwrap();
    assert_eq!(
        recorded["source_sha256"],
        lidar_ood::dataset::SOURCE_SHA256,
        "the run records the source of the build that made it"
    );
    assert_eq!(lidar_ood::dataset::SOURCE_SHA256.len(), 64);
    for other in [Some("0".repeat(64)), None] {
        match &other {
            Some(s) => recorded["source_sha256"] = s.as_str().into(),
            None => {
                recorded.as_object_mut().unwrap().remove("source_sha256");
            }
        }
        std::fs::write(&run_json, serde_json::to_string_pretty(&recorded).unwrap()).unwrap();
        let before = snapshot(&out);
        let e = run_err(&limited);
        assert!(
            e.contains("source_sha256") && e.contains("another build of lidar-ood"),
            "{e}"
        );
        assert!(e.contains("nothing was touched"), "{e}");
        assert_eq!(snapshot(&out), before, "a refused run changed the folder");
    }
    // --force starts it over with this build.
    let mut forced = limited.clone();
    forced.push("--force");
    assert!(run_ok(&forced).contains("3 generated, 0 resumed"));
}

#[test]
fn a_folder_no_run_made_is_refused_even_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 2);
    let out = dir.path().join("mine");
    std::fs::create_dir_all(out.join("sequences")).unwrap();
    std::fs::write(out.join("notes.txt"), "my thesis").unwrap();
    let before = snapshot(&out);
    for force in [false, true] {
        let mut a = args(&base, &modelnet, &out, "single", "1");
        if force {
            a.push("--force");
        }
        let e = run_err(&a);
        assert!(e.contains("not made by lidar-ood"), "{e}");
        assert_eq!(snapshot(&out), before, "a foreign folder was changed");
    }
}

fn verify_args(ds: &Path) -> Vec<&str> {
    vec!["verify", "--dataset", s(ds)]
}

/// Copy a dataset folder (files only) so each tampering starts from a clean copy.
fn copy_dataset(from: &Path, to: &Path) {
    for (rel, bytes) in snapshot(from) {
        let p = to.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

fn set_sum(ds: &Path, rel: &str) {
    use sha2::Digest;
    let h = lidar_ood::manifest::hex(&sha2::Sha256::digest(std::fs::read(ds.join(rel)).unwrap()));
    let sums = std::fs::read_to_string(ds.join("SHA256SUMS")).unwrap();
    let text: String = sums
        .lines()
        .map(|l| {
            if l.ends_with(&format!("  {rel}")) {
                format!("{h}  {rel}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(ds.join("SHA256SUMS"), text).unwrap();
}

#[test]
fn verify_passes_a_clean_dataset_and_catches_tampering() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 10);
    let clean = dir.path().join("clean");
    run_ok(&args(&base, &modelnet, &clean, "multi", "3"));
    let lines = lidar_ood::dataset::read_insertions(&clean).unwrap();
    let with_object = lines
        .iter()
        .find(|l| !l.objects.is_empty())
        .expect("an object");
    let (seq, id) = with_object.sequence_and_id();
    let bin = format!("sequences/{seq}/velodyne/{id}.bin");
    let label = format!("sequences/{seq}/labels/{id}.label");

    // Clean: one summary line, exit 0; with the inputs, the sample re-generates byte for byte.
    let out = run_ok(&verify_args(&clean));
    assert_eq!(out.lines().count(), 1, "{out}");
    assert!(out.contains(": ok: 10 scans"), "{out}");
    assert_verify_regenerates(&clean, &base, &modelnet, 4, &[]);

    // A flipped byte in a scan.
    let t = dir.path().join("flipped");
    copy_dataset(&clean, &t);
    let mut b = std::fs::read(t.join(&bin)).unwrap();
    b[7] ^= 0x40;
    std::fs::write(t.join(&bin), &b).unwrap();
    let e = run_err(&verify_args(&t));
    assert!(e.contains("problems found"), "{e}");
    let report = String::from_utf8(run(&verify_args(&t)).stdout).unwrap();
    assert!(report.contains(&format!("{bin}: sha256")), "{report}");
    // ... and with the SHA256SUMS line re-hashed, re-generation still catches it.
    set_sum(&t, &bin);
    let mut a = verify_args(&t);
    a.extend([
        "--base",
        s(&base),
        "--modelnet",
        s(&modelnet),
        "--sample",
        "10",
    ]);
    let report = String::from_utf8(run(&a).stdout).unwrap();
    assert!(report.contains(&format!("re-generated {bin}")), "{report}");

    // A deleted label file.
    let t = dir.path().join("deleted");
    copy_dataset(&clean, &t);
    std::fs::remove_file(t.join(&label)).unwrap();
    let o = run(&verify_args(&t));
    assert!(!o.status.success());
    let report = String::from_utf8(o.stdout).unwrap();
    assert!(report.contains(&label), "{report}");

    // A record edited to disagree with the labels, its SHA256SUMS line updated to match.
    let t = dir.path().join("edited");
    copy_dataset(&clean, &t);
    let text = std::fs::read_to_string(t.join("insertions.jsonl")).unwrap();
    let edited: String = text
        .lines()
        .map(|l| {
            let mut line: lidar_ood::dataset::InsertionLine = serde_json::from_str(l).unwrap();
            if line.scan == with_object.scan {
                line.objects[0].points += 1;
                line.points += 1;
            }
            serde_json::to_string(&line).unwrap() + "\n"
        })
        .collect();
    std::fs::write(t.join("insertions.jsonl"), edited).unwrap();
    set_sum(&t, "insertions.jsonl");
    let o = run(&verify_args(&t));
    assert!(!o.status.success());
    let report = String::from_utf8(o.stdout).unwrap();
    assert!(
        report.contains(&format!(
            "scan {}: anomaly points by instance",
            with_object.scan
        )),
        "{report}"
    );
    assert!(!report.contains("SHA256SUMS says"), "{report}");
}

/// Every `.lidar-ood-*.tmp` below `dir`.
fn temporaries(dir: &Path) -> Vec<String> {
    snapshot(dir)
        .keys()
        .map(|p| p.to_string_lossy().to_string())
        .filter(|p| {
            let name = p.rsplit('/').next().unwrap();
            name.starts_with(".lidar-ood-") && name.ends_with(".tmp")
        })
        .collect()
}

fn records(out: &Path) -> usize {
    std::fs::read_dir(out.join(".lidar-ood/records/08"))
        .map(|d| {
            d.filter(|e| {
                e.as_ref()
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == "json")
            })
            .count()
        })
        .unwrap_or(0)
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 24);
    let whole = dir.path().join("whole");
    run_ok(&args(&base, &modelnet, &whole, "multi", "5"));
    let want = std::fs::read(whole.join("SHA256SUMS")).unwrap();

    // SIGKILL after k scans are done (k = 0 kills during start-up), resume, compare.
    let mut interrupted = 0;
    for k in [0, 1, 6, 15] {
        let out = dir.path().join(format!("killed-{k}"));
        let mut a = args(&base, &modelnet, &out, "multi", "5");
        a.extend(["--jobs", "1"]);
        let mut child = bin().args(&a).spawn().unwrap();
        let t0 = Instant::now();
        while records(&out) < k && t0.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_micros(200));
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        interrupted += !out.join("SHA256SUMS").exists() as usize;
        let summary = run_ok(&a);
        assert!(summary.contains("24 scans"), "{summary}");
        assert_eq!(
            std::fs::read(out.join("SHA256SUMS")).unwrap(),
            want,
            "killed after {k} scans: resumed run differs from the uninterrupted one"
        );
        assert_eq!(
            temporaries(&out),
            Vec::<String>::new(),
            "killed after {k} scans"
        );
        assert!(run_ok(&verify_args(&out)).contains(": ok:"));
    }
    assert!(
        interrupted >= 3,
        "only {interrupted} of 4 kills interrupted the run"
    );
}
