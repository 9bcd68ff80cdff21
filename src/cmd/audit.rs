use std::path::PathBuf;

use lidar_ood::io::write_atomic_bytes;

/// How well rules of one line find the anomalies from what the sensor writes alone (intensity
/// values, file order, azimuth spacing, smoothness), each scored as a method.
#[derive(clap::Args)]
pub struct Args {
    /// The generated dataset folder (or any SemanticKITTI-layout folder, with --manifest).
    #[arg(long)]
    dataset: PathBuf,
    /// Write each detector's scores as a method folder here (`<dir>/<detector>/sequences/...`),
    /// for `lidar-ood score`.
    #[arg(long)]
    write_predictions: Option<PathBuf>,
    /// Write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    manifest: crate::cmd::DatasetManifest,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let report = args.jobs.run(|| {
        let m = args.manifest.load()?;
        let ds = lidar_ood::score::Dataset::open(&args.dataset, None, m.labels)?;
        lidar_ood::audit::audit(&ds, args.write_predictions.as_deref())
    })?;
    print!("{report}");
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialises") + "\n";
        write_atomic_bytes(p, text.as_bytes())?;
    }
    Ok(())
}
