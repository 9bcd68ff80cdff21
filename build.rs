//! The fingerprint of the source a build generates with: SHA-256 over every file of `src/`
//! and `manifests/`, `reflectivity.toml`, `Cargo.toml` and `Cargo.lock` (each path, its
//! length and its bytes, in path order), as `LIDAR_OOD_SOURCE_SHA256`. A run records it in
//! `.lidar-ood/run.json`, so a folder begun by one build is never resumed by another, whose
//! scans could differ (the crate's version stays the same from one change to the next).

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a folder entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let root = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let mut paths = Vec::new();
    for dir in ["src", "manifests"] {
        files(&root.join(dir), &mut paths);
        println!("cargo:rerun-if-changed={dir}");
    }
    for file in ["reflectivity.toml", "Cargo.toml", "Cargo.lock"] {
        let p = root.join(file);
        if p.exists() {
            paths.push(p);
        }
        println!("cargo:rerun-if-changed={file}");
    }
    let mut hash = Sha256::new();
    for p in &paths {
        let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let name = p
            .strip_prefix(&root)
            .expect("under the root")
            .to_string_lossy();
        hash.update((name.len() as u64).to_le_bytes());
        hash.update(name.as_bytes());
        hash.update((bytes.len() as u64).to_le_bytes());
        hash.update(&bytes);
    }
    let hex: String = hash.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=LIDAR_OOD_SOURCE_SHA256={hex}");
}
