//! One file per subcommand, each thin over the library: parse, call, print.

pub mod audit;
pub mod demo;
pub mod generate;
pub mod inspect;
pub mod score;
pub mod stats;
pub mod verify;
pub mod visualize;

/// A command's result: its `Display` for people, or pretty JSON with `--json`.
pub fn show<T: serde::Serialize + std::fmt::Display>(value: &T, json: bool) {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(value).expect("serialises")
        );
        return;
    }
    let text = value.to_string();
    if text.ends_with('\n') {
        print!("{text}");
    } else {
        println!("{text}");
    }
}

/// `--jobs`, for every command that works in parallel.
#[derive(clap::Args)]
pub struct Jobs {
    /// Worker threads (default: all cores; outputs do not depend on it).
    #[arg(long)]
    pub jobs: Option<usize>,
}

impl Jobs {
    pub fn run<T: Send>(
        &self,
        f: impl FnOnce() -> lidar_ood::Result<T> + Send,
    ) -> lidar_ood::Result<T> {
        lidar_ood::with_threads(self.jobs, f)
    }
}

/// `--manifest` for commands that read a dataset: a generated dataset carries its own in
/// `dataset.json`; any other SemanticKITTI-layout folder is read with this one.
#[derive(clap::Args)]
pub struct DatasetManifest {
    /// Manifest (path or built-in name) for a folder without dataset.json
    /// [default: semantickitti-ood].
    #[arg(long)]
    pub manifest: Option<String>,
}

impl DatasetManifest {
    pub fn load(&self) -> lidar_ood::Result<lidar_ood::manifest::Manifest> {
        lidar_ood::manifest::Manifest::load(self.manifest.as_deref().unwrap_or("semantickitti-ood"))
    }
}
