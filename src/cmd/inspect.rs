use std::path::PathBuf;

use lidar_ood::inspect::inspect;
use lidar_ood::manifest::Manifest;

/// Summarise a scan, label file, mesh or dataset folder.
#[derive(clap::Args)]
pub struct Args {
    /// A `.bin` scan, `.pcd.bin` nuScenes sweep, `.label` file, `.off`/`.obj` mesh, or a dataset folder.
    path: PathBuf,
    /// Manifest whose label table names the classes (a path or a built-in name).
    #[arg(long, default_value = "semantickitti-ood")]
    manifest: String,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> lidar_ood::Result<()> {
    let manifest = Manifest::load(&args.manifest)?;
    let summary = inspect(&args.path, &manifest.labels)?;
    crate::cmd::show(&summary, args.json);
    Ok(())
}
