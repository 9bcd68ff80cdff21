use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use lidar_ood::generate::{self, Options, Shard};
use lidar_ood::manifest::{Manifest, SamplingMode};

/// Generate one split of an OoD dataset (§1-7).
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
    /// Output folder (SemanticKITTI layout). Re-running the same run resumes.
    #[arg(long)]
    out: PathBuf,
    /// Seed (default: the manifest's).
    #[arg(long)]
    seed: Option<u64>,
    /// How objects are sampled (default: the manifest's `[sampling] mode`): `range-image`, the
    /// paper's uniform H x W grid, `raycast`, the scan's own beams, or `raycast-moving`, those
    /// beams from where the sensor was at each firing of a sweep taken while moving.
    #[arg(long)]
    sampling: Option<SamplingMode>,
    /// Sensor effects on the inserted objects: `none` (the paper's, default), `scan`
    /// (estimated per scan from the scan itself: range noise, intensity response and typical
    /// level, ray drop, firing jitter, half steps and how far off the rings' beams its returns
    /// lie; range-image returns shaded by the face their beam hits; PROTOCOL.md §5b) or
    /// `scan-objects` (as `scan`, the intensity response, ray drop and offsets from the beams
    /// read on the scan's real objects: their zeros, spread and holes).
    #[arg(long, default_value = "none")]
    sensor_effects: lidar_ood::effects::SensorEffects,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
    /// Process only shard K of N (scan i belongs to shard i mod N). `slurm`: the shard of this
    /// task of a SLURM job array (`sbatch --array=0-<N-1>`), from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT. Any number of shards may start at once into one folder.
    #[arg(long)]
    shard: Option<Shard>,
    /// Only the first N scans of the list (N at least 1).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    limit: Option<usize>,
    /// Comma-separated sequences to use instead of the manifest's list.
    #[arg(long, value_delimiter = ',')]
    sequences: Option<Vec<String>>,
    /// Start over an output folder that a run with other options made (its outputs are
    /// removed first). Without it such a folder is refused and left as it is.
    #[arg(long)]
    force: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Also record the output scans (every --rrd-every-th) to this Rerun file.
    #[arg(long)]
    rrd: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    rrd_every: usize,
}

/// Said after a run without sensor effects: what a user regenerating the paper's datasets
/// should know before reading a method's numbers on them.
fn perfect_objects_note(out: &std::path::Path) -> String {
    format!(
        "note: without --sensor-effects the inserted objects carry none of the sensor's \
         imperfections, and rules of one line on what the sensor writes find them (run \
         `lidar-ood audit --dataset {}`; README, \"No shortcuts\"); --sensor-effects scan gives \
         them the scan's own",
        out.display()
    )
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let manifest = Manifest::load(&args.manifest)?;
    let mut opts = Options::new(manifest, &args.split, &args.base, &args.modelnet, &args.out);
    opts.seed = args.seed;
    opts.sensor_effects = args.sensor_effects;
    if let Some(s) = args.sampling {
        opts.sampling = s;
    }
    opts.shard = args.shard;
    opts.limit = args.limit;
    opts.sequences = args.sequences;
    opts.force = args.force;
    let total = generate::scans_of_this_process(&opts, generate::scan_list(&opts)?.len());
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scans {elapsed} eta {eta}")
            .expect("valid template"),
    );
    let b = bar.clone();
    opts.on_scan = Some(Box::new(move || b.inc(1)));
    let summary = args.jobs.run(|| generate::run(&opts))?;
    bar.finish_and_clear();
    crate::cmd::show(&summary, args.json);
    if opts.sensor_effects.is_none() {
        // On stderr, so a --json summary stays one document.
        eprintln!("{}", perfect_objects_note(&args.out));
    }
    if let Some(rrd) = args.rrd {
        if !summary.finalized {
            println!("not recording: the dataset is not finalized until every shard is done");
            return Ok(());
        }
        let n = lidar_ood::viz::record(&lidar_ood::viz::RecordOptions {
            dataset: &opts.out,
            range: None,
            every: args.rrd_every,
            predictions: None,
            modelnet: Some(&args.modelnet),
            rrd: Some(&rrd),
            manifest: None,
        })?;
        println!(
            "recorded {n} scans to {} (open it with: rerun {})",
            rrd.display(),
            rrd.display()
        );
    }
    Ok(())
}
