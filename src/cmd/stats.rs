use std::path::PathBuf;

use lidar_ood::io::write_atomic_bytes;
use lidar_ood::stats::{compute, figures::write_figures, StatsReport};

/// What a generated dataset holds: objects per class and per scan, failures, distances,
/// points per object, intensity; with --png-dir, the figures.
#[derive(clap::Args)]
pub struct Args {
    /// The generated dataset folder.
    #[arg(long)]
    dataset: PathBuf,
    /// A second generated dataset, side by side in the table and overlaid in the figures.
    #[arg(long)]
    compare: Option<PathBuf>,
    /// Write the figures (PNG) into this folder.
    #[arg(long)]
    png_dir: Option<PathBuf>,
    /// Write the statistics as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let report = args.jobs.run(|| {
        let mut datasets = vec![compute(&args.dataset)?];
        if let Some(other) = &args.compare {
            datasets.push(compute(other)?);
        }
        Ok(StatsReport { datasets })
    })?;
    print!("{report}");
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialises") + "\n";
        write_atomic_bytes(p, text.as_bytes())?;
    }
    if let Some(dir) = &args.png_dir {
        for p in write_figures(&report.datasets, dir)? {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}
