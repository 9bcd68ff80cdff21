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
    /// The base dataset the generated one was made from: also compare each inserted object
    /// with the real instance-labelled objects of the same base scans, by sensor cues.
    #[arg(long)]
    base: Option<PathBuf>,
    /// The real objects' classes (learning-class names, comma-separated) instead of the ones
    /// `manifests/real-objects.toml` names for the dataset's label table.
    #[arg(long, value_delimiter = ',', requires = "base")]
    real_objects: Option<Vec<String>>,
    /// Write the cue histograms (`object-cues.png`) into this folder.
    #[arg(long, requires = "base")]
    png_dir: Option<PathBuf>,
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
        // A folder without dataset.json takes its anomaly label from the manifest.
        let generated = args.dataset.join(lidar_ood::dataset::DATASET_JSON).exists();
        let label = (!generated).then_some(m.file.anomaly_label);
        let ds = lidar_ood::score::Dataset::open(&args.dataset, label, m.labels)?;
        let mut report = lidar_ood::audit::audit(&ds, args.write_predictions.as_deref())?;
        if let Some(base) = &args.base {
            report.objects = Some(lidar_ood::audit::audit_objects(
                &args.dataset,
                base,
                args.real_objects.clone(),
            )?);
        }
        Ok(report)
    })?;
    print!("{report}");
    if let (Some(dir), Some(objects)) = (&args.png_dir, &report.objects) {
        let p = lidar_ood::audit::figures::write_object_cues(objects, dir)?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialises") + "\n";
        write_atomic_bytes(p, text.as_bytes())?;
    }
    Ok(())
}
