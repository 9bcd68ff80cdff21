use std::path::PathBuf;

use lidar_ood::io::write_atomic_bytes;
use lidar_ood::score::cluster::{Clustering, ThresholdRule};
use lidar_ood::score::table::{table, TableFormat};
use lidar_ood::score::{Protocol, ScoreRequest};

/// Score methods' predictions on an OoD dataset (STU-compatible, §8).
#[derive(clap::Args)]
pub struct Args {
    /// Generated OoD folder (or any SemanticKITTI-layout folder with --anomaly-label).
    #[arg(long)]
    dataset: PathBuf,
    /// Predictions folder of a method (sequences/<seq>/scores/<id>.txt|.bin); repeat for a table.
    #[arg(long, required = true)]
    predictions: Vec<PathBuf>,
    /// Instance predictions (STU layout <seq>/<id>.label), paired in order with --predictions.
    #[arg(long)]
    instances: Vec<PathBuf>,
    #[arg(long, value_enum, default_value = "stu")]
    protocol: Protocol,
    /// Anomaly label (default: from dataset.json).
    #[arg(long)]
    anomaly_label: Option<u16>,
    /// Object-level metrics for methods without --instances: cluster the points above a
    /// threshold (Euclidean, connected components at --cluster-radius, as DBSCAN with
    /// min_samples 1).
    #[arg(long)]
    instances_from_scores: bool,
    /// Score threshold of --instances-from-scores (points with a higher score) [default: 0.5].
    #[arg(long, requires = "instances_from_scores", conflicts_with = "at_fpr95")]
    threshold: Option<f64>,
    /// Cluster at each method's own FPR@95 threshold instead (points scoring at least it).
    #[arg(long, requires = "instances_from_scores")]
    at_fpr95: bool,
    /// Clustering radius (m).
    #[arg(long, default_value_t = 1.0, requires = "instances_from_scores")]
    cluster_radius: f64,
    /// Clusters with fewer points are not instances.
    #[arg(long, default_value_t = 1, requires = "instances_from_scores")]
    min_points: usize,
    /// Table format: text, markdown, latex or csv.
    #[arg(long, value_enum, default_value = "text")]
    format: TableFormat,
    #[command(flatten)]
    manifest: crate::cmd::DatasetManifest,
    /// Write every number as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let clustering = args.instances_from_scores.then(|| Clustering {
        rule: match (args.at_fpr95, args.threshold) {
            (true, _) => ThresholdRule::AtFpr95,
            (false, t) => ThresholdRule::Fixed(t.unwrap_or(0.5)),
        },
        radius_m: args.cluster_radius,
        min_points: args.min_points,
    });
    let request = ScoreRequest {
        dataset: args.dataset.clone(),
        predictions: args.predictions.clone(),
        instances: args.instances.clone(),
        clustering,
        protocol: args.protocol,
        anomaly_label: args.anomaly_label,
        labels: args.manifest.load()?.labels,
    };
    let report = args.jobs.run(|| request.run())?;
    print!("{}", table(&report, args.format));
    if let Some(p) = &args.json {
        write_atomic_bytes(
            p,
            (serde_json::to_string_pretty(&report).expect("serialises") + "\n").as_bytes(),
        )?;
    }
    Ok(())
}
