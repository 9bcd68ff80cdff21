use std::path::PathBuf;

use lidar_ood::baselines::{write_predictions, Baseline};
use lidar_ood::generate::{self, Options};
use lidar_ood::manifest::Manifest;
use lidar_ood::score::predictions::Method;
use lidar_ood::score::{score, Dataset, Protocol};
use lidar_ood::synth::{meshes::write_modelnet_tree, write_base_dataset, SensorProfile};

/// The whole benchmark on built-in synthetic data: base scans, meshes, both splits, two
/// baseline methods scored, statistics and metrics printed.
#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "lidar-ood-demo")]
    out: PathBuf,
    /// Synthetic base scans to make.
    #[arg(long, default_value_t = 50)]
    scans: usize,
    /// Seed of the synthetic base scans (the two splits are drawn with the manifest's own
    /// seed, as `generate` without `--seed`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let t0 = std::time::Instant::now();
    let manifest = Manifest::load("semantickitti-ood")?;
    let profile = SensorProfile::builtin("semantickitti")?;
    let base = args.out.join("base");
    let modelnet = args.out.join("modelnet");
    println!(
        "making {} synthetic KITTI-like scans and a 29-class mesh tree in {}",
        args.scans,
        args.out.display()
    );
    write_base_dataset(&base, &profile, args.scans, args.seed)?;
    let classes: Vec<String> = manifest
        .classes
        .classes
        .iter()
        .map(|c| c.name.clone())
        .collect();
    write_modelnet_tree(&modelnet, &classes, 2)?;

    for split in ["single", "multi"] {
        let out = args.out.join(format!("semantickitti-ood-{split}"));
        let opts = Options::new(manifest.clone(), split, &base, &modelnet, &out);
        let s = generate::run(&opts)?;
        println!("\n== SemanticKITTI-OoD {split}: {} scans, {} objects ({:.2} per scan), {} failed, median {} points/object",
            s.scans, s.objects, s.objects as f64 / s.scans as f64, s.failures, s.median_points_per_object.unwrap_or(0));
        let mut methods = Vec::new();
        for b in [Baseline::Random, Baseline::HeightAboveGround] {
            let dir = args.out.join("predictions").join(split).join(b.name());
            write_predictions(&out, &dir, b)?;
            methods.push(Method::new(&dir, None)?);
        }
        let ds = Dataset::open(&out, None, manifest.labels.clone())?;
        let report = score(&ds, &methods, Protocol::Stu)?;
        print!(
            "\n{}",
            lidar_ood::score::table::table(&report, lidar_ood::score::table::TableFormat::Text)
        );
    }
    // What the two splits hold, side by side, and their figures.
    let report = lidar_ood::stats::StatsReport {
        datasets: vec![
            lidar_ood::stats::compute(&args.out.join("semantickitti-ood-single"))?,
            lidar_ood::stats::compute(&args.out.join("semantickitti-ood-multi"))?,
        ],
    };
    print!("\n{report}");
    // How well rules of one line find the multi split's objects from what the sensor writes.
    let multi = Dataset::open(
        &args.out.join("semantickitti-ood-multi"),
        None,
        manifest.labels.clone(),
    )?;
    let mut audit = lidar_ood::audit::audit(&multi, None)?;
    // ... and its objects from the synthetic scans' own cars, by sensor cues.
    audit.objects = Some(lidar_ood::audit::audit_objects(&multi.root, &base, None)?);
    print!("\n{audit}");
    let figures = args.out.join("figures");
    lidar_ood::stats::figures::write_figures(&report.datasets, &figures)?;
    if let Some(objects) = &audit.objects {
        lidar_ood::audit::figures::write_object_cues(objects, &figures)?;
    }
    println!("figures (single against multi): {}", figures.display());
    // A recording of some scans of the multi split, with the geometric baseline's scores.
    let rrd = args.out.join("demo.rrd");
    let n = lidar_ood::viz::record(&lidar_ood::viz::RecordOptions {
        dataset: &args.out.join("semantickitti-ood-multi"),
        range: None,
        every: (args.scans / 5).max(1),
        predictions: Some(&args.out.join("predictions/multi/height")),
        modelnet: Some(&modelnet),
        rrd: Some(&rrd),
        manifest: None,
    })?;
    println!(
        "\nRerun recording of {n} scans: {} (open it with: rerun {})",
        rrd.display(),
        rrd.display()
    );
    println!(
        "done in {:.1} s; outputs in {}",
        t0.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}
