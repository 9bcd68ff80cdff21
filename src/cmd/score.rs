use std::fmt::Write as _;
use std::path::PathBuf;

use lidar_ood::io::write_atomic_bytes;
use lidar_ood::score::predictions::Method;
use lidar_ood::score::{score, Dataset, Protocol, Report};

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
    #[command(flatten)]
    manifest: crate::cmd::DatasetManifest,
    /// Write every number as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    jobs: crate::cmd::Jobs,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    if args.instances.len() > args.predictions.len() {
        return Err(lidar_ood::Error::usage(
            "more --instances than --predictions",
        ));
    }
    let labels = args.manifest.load()?.labels;
    let ds = Dataset::open(&args.dataset, args.anomaly_label, labels)?;
    let methods = args
        .predictions
        .iter()
        .enumerate()
        .map(|(k, p)| Method::new(p, args.instances.get(k).cloned()))
        .collect::<lidar_ood::Result<Vec<_>>>()?;
    let report = args.jobs.run(|| score(&ds, &methods, args.protocol))?;
    print!("{}", table(&report));
    if let Some(p) = &args.json {
        write_atomic_bytes(
            p,
            (serde_json::to_string_pretty(&report).expect("serialises") + "\n").as_bytes(),
        )?;
    }
    Ok(())
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.2}"))
}

/// The paper's table layout: one row per method.
pub fn table(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} scans, anomaly label {}, protocol {:?}",
        r.scans, r.anomaly_label, r.protocol
    );
    let w = r
        .methods
        .iter()
        .map(|m| m.name.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let _ = writeln!(s, "{:<w$}  {:>7} {:>7} {:>7} {:>10}   AP by range (m): 2.5-10 10-20 20-30 30-40 40-50   scans", "method", "AUROC", "FPR95", "AP", "threshold");
    for m in &r.methods {
        let bins: Vec<String> = m
            .range_ap
            .iter()
            .map(|b| format!("{:>6}", fmt(b.ap)))
            .collect();
        let thr = m.point.threshold.map_or("-".into(), |t| format!("{t:.4}"));
        let _ = writeln!(
            s,
            "{:<w$}  {:>7} {:>7} {:>7} {:>10}   {:>16}{}   {}",
            m.name,
            fmt(m.point.auroc),
            fmt(m.point.fpr95),
            fmt(m.point.ap),
            thr,
            "",
            bins.join(" "),
            m.scans_scored
        );
    }
    if r.methods.iter().any(|m| m.object.is_some()) {
        let _ = writeln!(
            s,
            "\n{:<w$}  {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>6}",
            "method", "RecallQ", "SQ", "RQ", "UQ", "PQ", "TP", "FP", "FN"
        );
        for m in &r.methods {
            if let Some(o) = &m.object {
                let _ = writeln!(
                    s,
                    "{:<w$}  {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>6} {:>6} {:>6}",
                    m.name, o.recall_q, o.sq, o.rq, o.uq, o.pq, o.tp, o.fp, o.fn_
                );
            }
        }
    }
    for m in &r.methods {
        if let Some(sem) = &m.semantic {
            let _ = writeln!(s, "\n{}: mIoU {:.2}", m.name, sem.miou);
            for (c, v) in &sem.per_class {
                let _ = writeln!(s, "  {c:<22} {v:>6.2}");
            }
        }
    }
    s
}
