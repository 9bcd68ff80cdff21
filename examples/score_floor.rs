//! `lidar-ood score --jobs 1` against the floor of reading its files: `cat` of exactly the
//! scans, labels and score files it reads, on real-size scans (the two real SemanticKITTI scans
//! of `../shared/data/real` cycled, each copy its own draws) and on the benchmark's synthetic
//! ones, single and multi split, `.bin`, `.txt` and `.npy` scores. Random float32 scores, so
//! every score is a threshold (the text files print each value to the digits that give it
//! back, and again as `np.savetxt` writes it by default, `%.18e`). The two commands run in turn, each as a whole process, warm page cache; min, median
//! and max of each and of the pairwise ratio.
//!
//!     cargo run --release --example score_floor -- [--scans 100] [--runs 7]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use lidar_ood::generate::{self, Options};
use lidar_ood::io::write_atomic_bytes;
use lidar_ood::layout::list_scans;
use lidar_ood::manifest::{BaseLayout, Manifest};
use lidar_ood::synth::{meshes::write_modelnet_tree, write_base_dataset, SensorProfile};
use lidar_ood::{Error, Result};
use rand::{Rng, SeedableRng};

#[path = "../tests/common/real_base.rs"]
mod real_base;
use real_base::cycled_real_base;

#[derive(clap::Parser)]
struct Args {
    /// Work folder (inputs are made once and reused).
    #[arg(long, default_value = "lidar-ood-score-bench")]
    out: PathBuf,
    /// The real sample data (two labelled SemanticKITTI scans in sequence 00).
    #[arg(long, default_value = "../shared/data/real")]
    real: PathBuf,
    #[arg(long, default_value_t = 100)]
    scans: usize,
    /// Timed runs of each command (after one warm-up each).
    #[arg(long, default_value_t = 7)]
    runs: usize,
    /// The lidar-ood binary.
    #[arg(long, default_value = "target/release/lidar-ood")]
    bin: PathBuf,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// Random float32 scores for every scan of `dataset`, in `.bin`, `.txt` and `.npy` method
/// folders under `preds`.
fn write_scores(dataset: &Path, preds: &Path) -> Result<()> {
    for (k, s) in list_scans(dataset, BaseLayout::Semantickitti, None)?
        .iter()
        .enumerate()
    {
        let n = lidar_ood::io::read_labels(&s.labels)?.len();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k as u64);
        let scores: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
        let file = |ext: &str| {
            preds
                .join(ext)
                .join("sequences")
                .join(&s.sequence)
                .join("scores")
                .join(format!("{}.{ext}", s.id))
        };
        write_atomic_bytes(&file("bin"), bytemuck::cast_slice(&scores))?;
        let text: String = scores.iter().map(|v| format!("{v}\n")).collect();
        write_atomic_bytes(&file("txt"), text.as_bytes())?;
        let savetxt: String = scores.iter().map(|&v| savetxt_line(v)).collect();
        let e18 = preds
            .join("e18")
            .join(file("txt").strip_prefix(preds.join("txt")).unwrap());
        write_atomic_bytes(&e18, savetxt.as_bytes())?;
        let npy = file("npy");
        std::fs::create_dir_all(npy.parent().unwrap()).map_err(|e| Error::io(&npy, e))?;
        npyz::to_file_1d(&npy, scores.iter().copied()).map_err(|e| Error::io(&npy, e))?;
    }
    Ok(())
}

fn make_inputs(args: &Args) -> Result<()> {
    let done = args.out.join("inputs-ready-2");
    if done.exists() {
        return Ok(());
    }
    let _ = std::fs::remove_dir_all(&args.out);
    eprintln!("making the inputs (not timed)...");
    let m = Manifest::load("semantickitti-ood")?;
    let classes: Vec<String> = m.classes.classes.iter().map(|c| c.name.clone()).collect();
    let modelnet = args.out.join("modelnet");
    write_modelnet_tree(&modelnet, &classes, 3)?;
    // Sequence 08: the split the built-in manifest scores.
    cycled_real_base(&args.real, &args.out.join("real"), "08", args.scans)
        .map_err(|e| Error::io(&args.real, e))?;
    write_base_dataset(
        &args.out.join("synthetic/base"),
        &SensorProfile::builtin("semantickitti")?,
        args.scans,
        0,
    )?;
    for kind in ["real", "synthetic"] {
        for split in ["single", "multi"] {
            let root = args.out.join(kind);
            let ds = root.join(split);
            let opts = Options::new(m.clone(), split, &root.join("base"), &modelnet, &ds);
            lidar_ood::with_threads(None, || generate::run(&opts).map(|_| ()))?;
            write_scores(&ds, &root.join(format!("pred-{split}")))?;
        }
    }
    write_atomic_bytes(&done, b"")
}

/// `v` as `np.savetxt` writes it by default (`%.18e`: `4.427855014801025391e-01`).
fn savetxt_line(v: f32) -> String {
    let rust = format!("{:.18e}", f64::from(v));
    let (mantissa, exponent) = rust.split_once('e').unwrap();
    let exponent: i32 = exponent.parse().unwrap();
    let sign = if exponent < 0 { '-' } else { '+' };
    format!("{mantissa}e{sign}{:02}\n", exponent.abs())
}

/// Wall seconds of one run of `cmd` (its output discarded); an error if it fails.
fn wall(cmd: &mut Command) -> Result<f64> {
    let t = Instant::now();
    // Output to /dev/null, as `cat ... > /dev/null` (a pipe into this process would time the
    // copy into its memory too).
    let o = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| Error::usage(format!("{cmd:?}: {e}")))?;
    if !o.status.success() {
        return Err(Error::usage(format!(
            "{cmd:?} failed: {}",
            String::from_utf8_lossy(&o.stderr)
        )));
    }
    Ok(t.elapsed().as_secs_f64())
}

fn min_med_max(mut v: Vec<f64>) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    [v[0], v[v.len() / 2], v[v.len() - 1]]
}

fn run(args: &Args) -> Result<()> {
    make_inputs(args)?;
    println!("{} scans per set, `score --jobs 1` against `cat` of the files it reads, {} interleaved runs each (min / median / max)\n", args.scans, args.runs);
    println!("| scans | split | scores | scored scans | `cat` s | `score` s | ratio |");
    println!("|---|---|---|---|---|---|---|");
    for kind in ["real", "synthetic"] {
        for split in ["single", "multi"] {
            let root = args.out.join(kind);
            let ds = root.join(split);
            let scans = list_scans(&ds, BaseLayout::Semantickitti, None)?;
            for (folder, ext, shown) in [
                ("bin", "bin", ".bin"),
                ("txt", "txt", ".txt"),
                ("e18", "txt", ".txt (`%.18e`)"),
                ("npy", "npy", ".npy"),
            ] {
                let pred = root.join(format!("pred-{split}")).join(folder);
                let mut files: Vec<PathBuf> = Vec::new();
                for s in &scans {
                    files.push(s.scan.clone());
                    files.push(s.labels.clone());
                    files.push(
                        pred.join("sequences")
                            .join(&s.sequence)
                            .join("scores")
                            .join(format!("{}.{ext}", s.id)),
                    );
                }
                let cat = || {
                    let mut c = Command::new("cat");
                    c.args(&files);
                    c
                };
                let json = args.out.join("score.json");
                let score = || {
                    let mut c = Command::new(&args.bin);
                    c.args(["score", "--jobs", "1", "--dataset"])
                        .arg(&ds)
                        .arg("--predictions")
                        .arg(&pred)
                        .arg("--json")
                        .arg(&json);
                    c
                };
                wall(&mut cat())?;
                wall(&mut score())?;
                let (mut tc, mut ts, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
                for _ in 0..args.runs {
                    let c = wall(&mut cat())?;
                    let s = wall(&mut score())?;
                    tc.push(c);
                    ts.push(s);
                    ratio.push(s / c);
                }
                let report: serde_json::Value =
                    serde_json::from_slice(&std::fs::read(&json).map_err(|e| Error::io(&json, e))?)
                        .map_err(|e| Error::invalid(&json, e.to_string()))?;
                let scored = report["methods"][0]["scans_scored"].as_u64().unwrap_or(0);
                let f =
                    |v: [f64; 3], d: usize| format!("{:.d$} / {:.d$} / {:.d$}", v[0], v[1], v[2]);
                println!(
                    "| {kind} | {split} | {shown} | {scored} | {} | {} | {}x |",
                    f(min_med_max(tc), 3),
                    f(min_med_max(ts), 3),
                    f(min_med_max(ratio), 1)
                );
            }
        }
    }
    Ok(())
}
