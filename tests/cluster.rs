//! One output folder, many processes (issue "Shards started together on a cluster"): a job
//! array's tasks start within the same second and write into one folder. Whatever the
//! interleaving, every process succeeds and the folder ends as one process's run would leave
//! it, byte for byte; a killed process's work is redone to the same bytes; a failed write
//! names its file and leaves no temporary.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};

use common::*;

fn spawn(args: &[String]) -> Child {
    bin()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn generate_args(base: &Path, modelnet: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = generate_cmd("semantickitti-ood", "multi", base, modelnet, out)
        .into_iter()
        .map(String::from)
        .collect();
    a.extend(["--jobs", "1"].iter().map(|s| s.to_string()));
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// Run to success, as `run_ok`.
fn run_args(a: &[String]) -> String {
    run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
}

/// A one-process run of the whole split into `out`.
fn reference(base: &Path, modelnet: &Path, out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    run_args(&generate_args(base, modelnet, out, &[]));
    snapshot(out)
}

/// Every file of the folder but `run.json` (which records the shard count), and the names of
/// any temporaries.
fn outputs(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut s = snapshot(dir);
    s.remove(Path::new(".lidar-ood/run.json"));
    s
}

fn temporaries(files: &BTreeMap<PathBuf, Vec<u8>>) -> Vec<&PathBuf> {
    files
        .keys()
        .filter(|p| {
            p.iter()
                .any(|c| c.to_string_lossy().starts_with(".lidar-ood-"))
        })
        .collect()
}

fn wait_ok(children: Vec<Child>, what: &str) {
    for (k, c) in children.into_iter().enumerate() {
        let o = c.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "{what}: process {k} failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn shards_started_together_into_a_new_folder_all_succeed_and_leave_one_runs_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 16);
    let reference_dir = dir.path().join("reference");
    reference(&base, &modelnet, &reference_dir);
    let want = outputs(&reference_dir);
    assert!(temporaries(&want).is_empty());
    // N = 2..8 shards, three trials each: 21 folders, every process started at once
    // (LIDAR_OOD_STRESS_TRIALS asks for more, as BENCHMARKS.md's longer run does).
    let trials: usize = std::env::var("LIDAR_OOD_STRESS_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(21);
    for trial in 0..trials {
        let n = 2 + trial % 7;
        let out = dir.path().join(format!("trial-{trial}"));
        let children: Vec<Child> = (0..n)
            .map(|k| {
                let shard = format!("{k}/{n}");
                spawn(&generate_args(&base, &modelnet, &out, &["--shard", &shard]))
            })
            .collect();
        wait_ok(children, &format!("trial {trial}, {n} shards"));
        let got = outputs(&out);
        assert!(
            temporaries(&got).is_empty(),
            "trial {trial}: {:?}",
            temporaries(&got)
        );
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>(),
            "trial {trial}, {n} shards: other files"
        );
        for (p, bytes) in &want {
            assert!(
                got[p] == *bytes,
                "trial {trial}, {n} shards: {} differs",
                p.display()
            );
        }
    }
}

#[test]
fn the_same_run_started_twice_at_once_ends_once_and_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 16);
    let reference = dir.path().join("reference");
    let args = |out: &Path| generate_args(&base, &modelnet, out, &[]);
    run_ok(
        &args(&reference)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let want = snapshot(&reference);
    for trial in 0..10 {
        let out = dir.path().join(format!("twice-{trial}"));
        wait_ok(
            vec![spawn(&args(&out)), spawn(&args(&out))],
            &format!("trial {trial}"),
        );
        let got = snapshot(&out);
        assert!(
            temporaries(&got).is_empty(),
            "trial {trial}: {:?}",
            temporaries(&got)
        );
        assert!(
            got == want,
            "trial {trial}: the folder differs from one run's"
        );
        run_ok(&["verify", "--dataset", s(&out)]);
    }
}

#[test]
fn a_shard_killed_while_the_others_run_is_redone_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 40);
    let reference_dir = dir.path().join("reference");
    reference(&base, &modelnet, &reference_dir);
    let want = outputs(&reference_dir);
    for (trial, after_ms) in [30u64, 120, 250, 400].into_iter().enumerate() {
        let out = dir.path().join(format!("killed-{trial}"));
        let shard =
            |k: usize| generate_args(&base, &modelnet, &out, &["--shard", &format!("{k}/3")]);
        let mut victim = spawn(&shard(1));
        let others = vec![spawn(&shard(0)), spawn(&shard(2))];
        std::thread::sleep(std::time::Duration::from_millis(after_ms));
        victim.kill().unwrap(); // SIGKILL
        victim.wait().unwrap();
        wait_ok(others, &format!("trial {trial}"));
        // The killed shard run again completes the dataset, its dead temporaries removed.
        wait_ok(vec![spawn(&shard(1))], &format!("trial {trial}, re-run"));
        let got = outputs(&out);
        assert!(
            temporaries(&got).is_empty(),
            "trial {trial}: {:?}",
            temporaries(&got)
        );
        assert!(
            got == want,
            "trial {trial} (killed after {after_ms} ms): differs"
        );
    }
}

/// A tmpfs mounted for a test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// None when this process may not mount one (not root, or no mount in this container).
    fn mount(at: &Path, bytes: usize) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.to_path_buf()))
    }

    fn resize(&self, bytes: usize) {
        let remount = std::process::Command::new("mount")
            .args(["-o", &format!("remount,size={bytes}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(remount.success());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_write_that_fails_names_its_file_leaves_no_temporary_and_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 6);
    let args = |out: &Path| generate_args(&base, &modelnet, out, &[]);
    let want = reference(&base, &modelnet, &dir.path().join("reference"));
    // A file-size limit makes every write past 64 KiB fail as a full disk does (EFBIG, with
    // SIGXFSZ ignored), in the process alone: the records and run.json fit, scans do not.
    let out = dir.path().join("limited");
    let quoted: Vec<String> = std::iter::once(env!("CARGO_BIN_EXE_lidar-ood").to_string())
        .chain(args(&out))
        .map(|a| format!("'{a}'"))
        .collect();
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 128; exec {}",
            quoted.join(" ")
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run did not fail: {err}");
    assert!(
        err.contains("File too large") && err.contains(".bin"),
        "the error names no file: {err}"
    );
    let left = snapshot(&out);
    assert!(temporaries(&left).is_empty(), "{:?}", temporaries(&left));
    run_args(&args(&out));
    assert!(snapshot(&out) == want, "the resumed run differs");

    // A real full disk where the test may mount one: a tmpfs of half the dataset's size, then
    // made large enough and the run resumed.
    let total: usize = want.values().map(Vec::len).sum();
    let Some(fs) = Tmpfs::mount(&dir.path().join("tmpfs"), total / 2) else {
        eprintln!("no tmpfs could be mounted here: the file-size limit stood in for a full disk");
        return;
    };
    let out = fs.0.join("out");
    let o = bin().args(args(&out)).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run did not fail: {err}");
    assert!(
        err.contains("No space left on device") && err.contains(&*out.to_string_lossy()),
        "the error names no file: {err}"
    );
    let left = snapshot(&out);
    assert!(temporaries(&left).is_empty(), "{:?}", temporaries(&left));
    fs.resize(4 * total + (1 << 20));
    run_args(&args(&out));
    assert!(snapshot(&out) == want, "the resumed run differs");
}

#[test]
fn shard_slurm_reads_the_array_task() {
    let dir = tempfile::tempdir().unwrap();
    let (base, modelnet) = synthetic_inputs(dir.path(), 6);
    let reference_dir = dir.path().join("reference");
    reference(&base, &modelnet, &reference_dir);
    let out = dir.path().join("array");
    let children: Vec<Child> = (0..3)
        .map(|k| {
            bin()
                .args(generate_args(&base, &modelnet, &out, &["--shard", "slurm"]))
                .env("SLURM_ARRAY_TASK_ID", (10 + k).to_string())
                .env("SLURM_ARRAY_TASK_MIN", "10")
                .env("SLURM_ARRAY_TASK_MAX", "12")
                .env("SLURM_ARRAY_TASK_COUNT", "3")
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    wait_ok(children, "slurm array");
    assert!(outputs(&out) == outputs(&reference_dir));
    let e = bin()
        .args(generate_args(
            &base,
            &modelnet,
            &dir.path().join("x"),
            &["--shard", "slurm"],
        ))
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("SLURM_ARRAY_TASK_ID is not set"));
}
