use std::path::PathBuf;

use lidar_ood::verify::{verify, VerifyOptions};

/// Check a generated dataset: SHA256SUMS, labels against insertions.jsonl, and (given the
/// inputs) every base scan present and a sample re-generated to the same bytes.
#[derive(clap::Args)]
pub struct Args {
    /// The generated dataset folder.
    #[arg(long)]
    dataset: PathBuf,
    /// Base dataset it was generated from (with --modelnet).
    #[arg(long, requires = "modelnet")]
    base: Option<PathBuf>,
    /// ModelNet40 root it was generated from (with --base).
    #[arg(long, requires = "base")]
    modelnet: Option<PathBuf>,
    /// How many scans to re-generate and compare byte for byte (with --base/--modelnet).
    #[arg(long, default_value_t = 8)]
    sample: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let inputs = args.base.as_deref().zip(args.modelnet.as_deref());
    let report = args.jobs.run(|| {
        verify(&VerifyOptions {
            dataset: &args.dataset,
            inputs,
            sample: args.sample,
        })
    })?;
    crate::cmd::show(&report, args.json);
    if report.ok() {
        Ok(())
    } else {
        Err(lidar_ood::Error::invalid(
            &args.dataset,
            format!("{} problems found", report.problems.len()),
        ))
    }
}
