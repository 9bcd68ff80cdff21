#![allow(dead_code)]
//! Shared helpers for the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `../shared/data/real` beside the checkout. Missing data skips a test, except under
/// LIDAR_OOD_REQUIRE_REAL_DATA=1 (CI), where it fails it.
pub fn real_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
    if p.join("SOURCES.md").exists() {
        return Some(p);
    }
    if std::env::var("LIDAR_OOD_REQUIRE_REAL_DATA").as_deref() == Ok("1") {
        panic!(
            "real sample data missing at {} and LIDAR_OOD_REQUIRE_REAL_DATA=1",
            p.display()
        );
    }
    eprintln!("skipping: no real sample data at {}", p.display());
    None
}

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lidar-ood"))
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("binary runs")
}

pub fn run_ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        o.status.success(),
        "lidar-ood {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Run expecting failure; returns stderr.
pub fn run_err(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        !o.status.success(),
        "lidar-ood {args:?} unexpectedly succeeded"
    );
    String::from_utf8(o.stderr).unwrap()
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A manifest limited to the 7 classes the real ModelNet sample covers, every scan anomalous,
/// written beside its tables in `dir`.
pub fn real_class_manifest(dir: &Path, fraction: f64) -> PathBuf {
    let keep = [
        "bathtub",
        "bed",
        "chair",
        "stool",
        "flower_pot",
        "lamp",
        "toilet",
    ];
    let classes = lidar_ood::manifest::builtin("modelnet40-classes.toml").unwrap();
    let mut out = String::new();
    for (k, block) in classes.split("[[class]]").enumerate() {
        if k == 0
            || keep
                .iter()
                .any(|c| block.contains(&format!("name = \"{c}\"")))
        {
            if k > 0 {
                out += "[[class]]";
            }
            out += block;
        }
    }
    std::fs::write(dir.join("classes7.toml"), out).unwrap();
    let refl = lidar_ood::manifest::builtin("reflectivity.toml").unwrap();
    let (head, rho) = refl.split_once("[rho]").unwrap();
    let rho: Vec<&str> = rho
        .lines()
        .filter(|l| keep.iter().any(|c| l.starts_with(&format!("{c} "))))
        .collect();
    std::fs::write(
        dir.join("refl7.toml"),
        format!("{head}[rho]\n{}\n", rho.join("\n")),
    )
    .unwrap();
    let m = lidar_ood::manifest::builtin("semantickitti-ood.toml")
        .unwrap()
        .replace(
            "anomaly_label = 2",
            "anomaly_label = 2\nclass_table = \"classes7.toml\"\nreflectivity = \"refl7.toml\"",
        )
        .replace(
            "anomalous_fraction = 0.4",
            &format!("anomalous_fraction = {fraction}"),
        )
        .replace(
            "anomalous_fraction = 0.6",
            &format!("anomalous_fraction = {fraction}"),
        );
    let p = dir.join("real.toml");
    std::fs::write(&p, m).unwrap();
    p
}

pub fn read_f32x4(p: &Path) -> Vec<[f32; 4]> {
    lidar_ood::io::read_scan(p).unwrap()
}
