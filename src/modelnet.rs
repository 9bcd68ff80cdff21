//! The ModelNet40 tree: which model files exist for each insertable class.
//!
//! Only the sorted file list is built here; meshes are parsed lazily, only when selected.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::manifest::ClassTable;

/// Model files per class, each list sorted by path relative to the root.
#[derive(Debug, Clone)]
pub struct ModelIndex {
    pub root: PathBuf,
    pub by_class: BTreeMap<String, Vec<PathBuf>>,
}

fn mesh_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if !dir.is_dir() {
        return Ok(());
    }
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if p.is_file() && matches!(ext.as_deref(), Some("off") | Some("obj")) {
            out.push(p);
        }
    }
    Ok(())
}

impl ModelIndex {
    /// Index `<root>/<class>/{train,test}/*.off` and flat `<root>/<class>/*.off` for the classes
    /// of the table. Folders of other classes (airplane, car, person, ...) are never looked at.
    pub fn scan(root: &Path, classes: &ClassTable) -> Result<Self> {
        if !root.is_dir() {
            return Err(Error::invalid(root, "ModelNet root is not a folder"));
        }
        let mut by_class = BTreeMap::new();
        for c in &classes.classes {
            let dir = root.join(&c.name);
            let mut files = Vec::new();
            mesh_files(&dir, &mut files)?;
            mesh_files(&dir.join("train"), &mut files)?;
            mesh_files(&dir.join("test"), &mut files)?;
            files.sort_by(|a, b| a.strip_prefix(root).ok().cmp(&b.strip_prefix(root).ok()));
            by_class.insert(c.name.clone(), files);
        }
        Ok(ModelIndex {
            root: root.to_path_buf(),
            by_class,
        })
    }

    /// Index a list of mesh files (`.off`/`.obj`) for the classes of the table. A file's class
    /// is the folder it lies in, as in the ModelNet tree (`<class>/{train,test}/*.off` or
    /// `<class>/*.off`); files of classes not in the table are left out, as a folder scan
    /// leaves their folders. The root is the folder above the first file's class folder, so the
    /// list of a tree's files gives the same index (and model paths) as the tree itself.
    pub fn from_files(files: &[PathBuf], classes: &ClassTable) -> Result<Self> {
        let class_dir = |f: &Path| -> Result<PathBuf> {
            if !f.is_file() {
                return Err(Error::invalid(f, "mesh file does not exist"));
            }
            let ext = (f.extension().and_then(|e| e.to_str())).map(str::to_ascii_lowercase);
            if !matches!(ext.as_deref(), Some("off") | Some("obj")) {
                return Err(Error::invalid(f, "not a mesh file (.off or .obj)"));
            }
            let parent = f.parent().unwrap_or(Path::new(""));
            let split = parent.file_name().and_then(|n| n.to_str());
            Ok(match split {
                Some("train" | "test") => parent.parent().unwrap_or(Path::new("")).to_path_buf(),
                _ => parent.to_path_buf(),
            })
        };
        let first = files
            .first()
            .ok_or_else(|| Error::usage("the list of mesh files is empty"))?;
        let root = class_dir(first)?
            .parent()
            .unwrap_or(Path::new(""))
            .to_path_buf();
        let mut by_class: BTreeMap<String, Vec<PathBuf>> = (classes.classes.iter())
            .map(|c| (c.name.clone(), Vec::new()))
            .collect();
        for f in files {
            let dir = class_dir(f)?;
            let class = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if let Some(list) = by_class.get_mut(class) {
                list.push(f.clone());
            }
        }
        for list in by_class.values_mut() {
            list.sort_by(|a, b| a.strip_prefix(&root).ok().cmp(&b.strip_prefix(&root).ok()));
            list.dedup();
        }
        Ok(ModelIndex { root, by_class })
    }

    pub fn missing_classes(&self) -> Vec<&str> {
        self.by_class
            .iter()
            .filter(|(_, v)| v.is_empty())
            .map(|(k, _)| k.as_str())
            .collect()
    }

    /// Error unless every class has at least one model.
    pub fn require_complete(&self) -> Result<()> {
        let missing = self.missing_classes();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(Error::invalid(
                &self.root,
                format!(
                    "no model for class(es) {}: a benchmark with a missing class is a different benchmark",
                    missing.join(", ")
                ),
            ))
        }
    }

    pub fn total(&self) -> usize {
        self.by_class.values().map(Vec::len).sum()
    }
}
