use std::path::PathBuf;

use lidar_ood::viz::{record, RecordOptions};

/// Record scans, inserted objects and predictions for the Rerun viewer.
#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    dataset: PathBuf,
    /// Scan range, inclusive: `08/000100..08/000140`, or one scan `08/000100`.
    #[arg(long)]
    scans: Option<String>,
    /// Record every n-th scan of the range.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// A method's predictions (scores, and semantics when present).
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// ModelNet root, to show the inserted CAD meshes.
    #[arg(long)]
    modelnet: Option<PathBuf>,
    /// Write the recording here (open with `rerun FILE.rrd`).
    #[arg(long, conflicts_with = "spawn", required_unless_present = "spawn")]
    rrd: Option<PathBuf>,
    /// Stream to a newly spawned viewer (needs `rerun` on PATH).
    #[arg(long)]
    spawn: bool,
    #[command(flatten)]
    manifest: crate::cmd::DatasetManifest,
}

/// `08/000100..08/000140` -> ("08/000100", "08/000140"); one key -> (key, key).
pub fn parse_range(s: &str) -> (String, String) {
    match s.split_once("..") {
        Some((a, b)) => (a.to_string(), b.to_string()),
        None => (s.to_string(), s.to_string()),
    }
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let manifest = args.manifest.load()?;
    let n = record(&RecordOptions {
        dataset: &args.dataset,
        range: args.scans.as_deref().map(parse_range),
        every: args.every,
        predictions: args.predictions.as_deref(),
        modelnet: args.modelnet.as_deref(),
        rrd: args.rrd.as_deref(),
        manifest: Some(&manifest),
    })?;
    match &args.rrd {
        Some(p) => println!(
            "recorded {n} scans to {} (open it with: rerun {})",
            p.display(),
            p.display()
        ),
        None => println!("streamed {n} scans to the viewer"),
    }
    Ok(())
}
