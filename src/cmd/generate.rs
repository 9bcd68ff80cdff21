use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use lidar_ood::generate::{self, Options, Shard};
use lidar_ood::manifest::Manifest;

/// Generate one split of an OoD dataset (PROTOCOL.md sections 1-7).
#[derive(clap::Args)]
pub struct Args {
    /// Manifest: a path, or a built-in name (semantickitti-ood, semanticposs-ood, nuscenes-ood).
    #[arg(long)]
    manifest: String,
    /// Split defined by the manifest (single, multi).
    #[arg(long)]
    split: String,
    /// Base dataset folder (the layout the manifest names).
    #[arg(long)]
    base: PathBuf,
    /// ModelNet40 root (<class>/{train,test}/*.off).
    #[arg(long)]
    modelnet: PathBuf,
    /// Output folder (SemanticKITTI layout). Re-running resumes.
    #[arg(long)]
    out: PathBuf,
    /// Seed (default: the manifest's).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Process only shard K of N (scan i belongs to shard i mod N).
    #[arg(long)]
    shard: Option<Shard>,
    /// Only the first N scans of the list.
    #[arg(long)]
    limit: Option<usize>,
    /// Also record the output scans (every --rrd-every-th) to this Rerun file.
    #[arg(long)]
    rrd: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    rrd_every: usize,
    /// Comma-separated sequences to use instead of the manifest's list.
    #[arg(long, value_delimiter = ',')]
    sequences: Option<Vec<String>>,
    /// Start over an output folder that a run with other options made (its outputs are
    /// removed first). Without it such a folder is refused and left as it is.
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let manifest = Manifest::load(&args.manifest)?;
    let (rrd, rrd_every, modelnet) = (args.rrd.clone(), args.rrd_every, args.modelnet.clone());
    let mut opts = Options {
        manifest,
        split: args.split,
        base: args.base,
        modelnet: args.modelnet,
        out: args.out,
        seed: args.seed,
        shard: args.shard,
        limit: args.limit,
        sequences: args.sequences,
        force: args.force,
        on_scan: None,
    };
    let total = generate::scans_of_this_process(&opts, generate::scan_list(&opts)?.len());
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scans {elapsed} eta {eta}")
            .expect("valid template"),
    );
    let b = bar.clone();
    opts.on_scan = Some(Box::new(move || b.inc(1)));
    let summary = crate::cmd::with_jobs(args.jobs, || generate::run(&opts))?;
    bar.finish_and_clear();
    let reasons: Vec<String> = summary
        .failures_by_reason
        .iter()
        .map(|(r, n)| format!("{r} {n}"))
        .collect();
    println!(
        "{} scans ({} generated, {} resumed), {} objects placed, {} failed{}, median {} points/object, {:.2} s{}",
        summary.scans,
        summary.scans_processed,
        summary.scans_resumed,
        summary.objects,
        summary.failures,
        if reasons.is_empty() { String::new() } else { format!(" ({})", reasons.join(", ")) },
        summary.median_points_per_object.map_or("-".into(), |m| m.to_string()),
        summary.seconds,
        if summary.finalized { String::new() } else { format!("; {} scans of other shards still missing, not finalized", summary.missing_scans) }
    );
    if let Some(rrd) = rrd {
        if summary.finalized {
            let n = lidar_ood::viz::record(&lidar_ood::viz::RecordOptions {
                dataset: &opts.out,
                range: None,
                every: rrd_every,
                predictions: None,
                modelnet: Some(&modelnet),
                rrd: Some(&rrd),
                manifest: None,
            })?;
            println!(
                "recorded {n} scans to {} (open it with: rerun {})",
                rrd.display(),
                rrd.display()
            );
        } else {
            println!("not recording: the dataset is not finalized until every shard is done");
        }
    }
    Ok(())
}
