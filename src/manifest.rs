//! Dataset manifests, label tables, the ModelNet class table and reflectivities, as data.
//!
//! The files under `manifests/` and `reflectivity.toml` are embedded in the binary as built-ins
//! (so `lidar-ood demo` works from any folder) and can be replaced by files of the user's.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

const BUILTIN: &[(&str, &str)] = &[
    (
        "semantickitti-ood.toml",
        include_str!("../manifests/semantickitti-ood.toml"),
    ),
    (
        "semanticposs-ood.toml",
        include_str!("../manifests/semanticposs-ood.toml"),
    ),
    (
        "nuscenes-ood.toml",
        include_str!("../manifests/nuscenes-ood.toml"),
    ),
    (
        "labels-semantickitti.toml",
        include_str!("../manifests/labels-semantickitti.toml"),
    ),
    (
        "labels-semanticposs.toml",
        include_str!("../manifests/labels-semanticposs.toml"),
    ),
    (
        "labels-nuscenes.toml",
        include_str!("../manifests/labels-nuscenes.toml"),
    ),
    (
        "modelnet40-classes.toml",
        include_str!("../manifests/modelnet40-classes.toml"),
    ),
    ("reflectivity.toml", include_str!("../reflectivity.toml")),
];

/// Text of a built-in manifest file by name (`semantickitti-ood.toml`, ...).
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BaseLayout {
    Semantickitti,
    Semanticposs,
    SceneFolders,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SamplingMode {
    RangeImage,
    Raycast,
    /// `raycast` from where the sensor was at each firing (`rings::sweep_motion`).
    RaycastMoving,
}

impl SamplingMode {
    /// The name a manifest and `dataset.json` spell it with.
    pub fn as_str(self) -> &'static str {
        match self {
            SamplingMode::RangeImage => "range-image",
            SamplingMode::Raycast => "raycast",
            SamplingMode::RaycastMoving => "raycast-moving",
        }
    }
}

impl std::str::FromStr for SamplingMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let modes = [
            SamplingMode::RangeImage,
            SamplingMode::Raycast,
            SamplingMode::RaycastMoving,
        ];
        (modes.into_iter())
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("{s:?}: expected range-image, raycast or raycast-moving"))
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Base {
    pub layout: BaseLayout,
    pub sequences: Vec<String>,
    /// An example `--sequences` list for a subset, shown when listed sequences are missing.
    #[serde(default)]
    pub subset_hint: Option<String>,
}

/// The spherical range image of the sensor (§4).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    pub beams: usize,
    pub fov_up_deg: f64,
    pub fov_down_deg: f64,
    pub width: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    pub mode: SamplingMode,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementRules {
    pub radius_m: f64,
    pub min_range_m: f64,
    pub grid_cell_m: f64,
    pub attempts: usize,
    pub min_visible_points: usize,
    pub max_slope_deg: f64,
    pub support_margin_m: f64,
    pub min_support_points: usize,
    pub free_space_margin_m: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitRules {
    pub anomalous_fraction: f64,
    /// P(k + 1 objects | anomalous scan), k = 0, 1, ...
    pub object_count_probs: Vec<f64>,
    pub surfaces: Vec<u16>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestFile {
    pub name: String,
    pub seed: u64,
    pub label_table: String,
    pub anomaly_label: u16,
    #[serde(default)]
    pub class_table: Option<String>,
    #[serde(default)]
    pub reflectivity: Option<String>,
    /// Only these classes of the class table are drawn (a copy of ModelNet40 holding some of
    /// them, or classes held out); ρ̄ stays the whole table's, so an object is shaded as the
    /// full benchmark shades it (§5).
    #[serde(default)]
    pub draw_classes: Option<Vec<String>>,
    pub base: Base,
    pub sensor: Sensor,
    pub sampling: Sampling,
    pub placement: PlacementRules,
    pub splits: BTreeMap<String, SplitRules>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelEntry {
    pub id: u16,
    pub name: String,
    pub learning: usize,
    pub color: [u8; 3],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelTable {
    pub learning_classes: Vec<String>,
    #[serde(rename = "label")]
    pub labels: Vec<LabelEntry>,
}

impl LabelTable {
    pub fn name(&self, id: u16) -> Option<&str> {
        self.labels
            .iter()
            .find(|l| l.id == id)
            .map(|l| l.name.as_str())
    }
    /// Learning class of a raw id; ids missing from the table are ignored (0).
    pub fn learning(&self, id: u16) -> usize {
        self.labels
            .iter()
            .find(|l| l.id == id)
            .map_or(0, |l| l.learning)
    }
    pub fn color(&self, id: u16) -> [u8; 3] {
        self.labels
            .iter()
            .find(|l| l.id == id)
            .map_or([128, 128, 128], |l| l.color)
    }
}

/// One ModelNet40 class that may be inserted.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectClass {
    pub name: String,
    pub material: String,
    pub size_m: [f64; 2],
    /// Filled from `reflectivity.toml`.
    #[serde(default)]
    pub rho: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClassTableFile {
    excluded: Vec<String>,
    #[serde(rename = "class")]
    classes: Vec<ObjectClass>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReflectivityFile {
    noise_sigma_fraction: f64,
    rho: BTreeMap<String, f64>,
}

/// The insertable classes with their reflectivities, in a fixed (file) order.
#[derive(Debug, Clone, Serialize)]
pub struct ClassTable {
    pub classes: Vec<ObjectClass>,
    pub excluded: Vec<String>,
    pub noise_sigma_fraction: f64,
    /// Mean ρ over the classes (ρ̄ of §5).
    pub rho_mean: f64,
}

impl ClassTable {
    pub fn builtin() -> Self {
        Self::parse(
            builtin("modelnet40-classes.toml").unwrap(),
            builtin("reflectivity.toml").unwrap(),
            Path::new("<builtin>"),
        )
        .expect("built-in class table is valid")
    }

    pub fn parse(classes_toml: &str, reflectivity_toml: &str, origin: &Path) -> Result<Self> {
        let c: ClassTableFile = toml::from_str(classes_toml)
            .map_err(|e| Error::invalid(origin, format!("class table: {e}")))?;
        let r: ReflectivityFile = toml::from_str(reflectivity_toml)
            .map_err(|e| Error::invalid(origin, format!("reflectivity table: {e}")))?;
        let mut classes = c.classes;
        if classes.is_empty() {
            return Err(Error::invalid(origin, "class table lists no class"));
        }
        for cl in classes.iter_mut() {
            if c.excluded.contains(&cl.name) {
                return Err(Error::invalid(
                    origin,
                    format!("class {} is both listed and excluded", cl.name),
                ));
            }
            let [lo, hi] = cl.size_m;
            if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
                return Err(Error::invalid(
                    origin,
                    format!("class {}: bad size range {:?}", cl.name, cl.size_m),
                ));
            }
            cl.rho = *r.rho.get(&cl.name).ok_or_else(|| {
                Error::invalid(
                    origin,
                    format!("reflectivity table has no rho for class {}", cl.name),
                )
            })?;
            if !(cl.rho > 0.0 && cl.rho <= 1.0) {
                return Err(Error::invalid(
                    origin,
                    format!("class {}: rho {} outside (0, 1]", cl.name, cl.rho),
                ));
            }
        }
        if let Some(extra) = r
            .rho
            .keys()
            .find(|k| !classes.iter().any(|c| &c.name == *k))
        {
            return Err(Error::invalid(
                origin,
                format!("reflectivity for unknown class {extra}"),
            ));
        }
        let rho_mean = classes.iter().map(|c| c.rho).sum::<f64>() / classes.len() as f64;
        Ok(ClassTable {
            classes,
            excluded: c.excluded,
            noise_sigma_fraction: r.noise_sigma_fraction,
            rho_mean,
        })
    }

    pub fn get(&self, name: &str) -> Option<&ObjectClass> {
        self.classes.iter().find(|c| c.name == name)
    }

    /// The table with only the named classes drawn (in the table's order), e.g. to keep a
    /// benchmark's evaluation classes out of training. ρ̄ stays the whole table's: a subset
    /// selects what is drawn, it does not change how an object is shaded.
    pub fn subset(&self, names: &[String]) -> std::result::Result<ClassTable, String> {
        if names.is_empty() {
            return Err("the class list is empty".into());
        }
        if let Some(unknown) = names.iter().find(|n| self.get(n).is_none()) {
            let why = if self.excluded.contains(unknown) {
                "it is excluded from insertion (PROTOCOL.md section 2)"
            } else {
                "it is not in the class table"
            };
            return Err(format!("class {unknown:?}: {why}"));
        }
        Ok(ClassTable {
            classes: (self.classes.iter())
                .filter(|c| names.contains(&c.name))
                .cloned()
                .collect(),
            ..self.clone()
        })
    }
}

/// A loaded and validated manifest with everything it refers to.
#[derive(Debug, Clone)]
pub struct Manifest {
    pub file: ManifestFile,
    pub labels: LabelTable,
    pub classes: ClassTable,
    /// Where it came from (a path, or `builtin:NAME`).
    pub origin: String,
    /// sha256 over the manifest text and every table it uses.
    pub sha256: String,
    /// The manifest text as read.
    pub text: String,
    /// The texts of the three tables, as read (recorded in dataset.json).
    pub label_text: String,
    pub class_text: String,
    pub refl_text: String,
}

impl Manifest {
    /// Load `spec`: a path to a TOML file, or the name of a built-in (`semantickitti-ood`).
    pub fn load(spec: &str) -> Result<Self> {
        let path = PathBuf::from(spec);
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
            return Self::parse(&text, &path, |name| {
                let p = dir.join(name);
                if p.exists() {
                    std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))
                } else if let Some(t) = builtin(name) {
                    Ok(t.to_string())
                } else {
                    Err(Error::invalid(
                        &p,
                        "table referenced by the manifest does not exist",
                    ))
                }
            });
        }
        let name = if spec.ends_with(".toml") {
            spec.to_string()
        } else {
            format!("{spec}.toml")
        };
        let name = Path::new(&name)
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("")
            .to_string();
        match builtin(&name) {
            Some(text) if !name.starts_with("labels-") => {
                Self::parse(text, Path::new(&format!("builtin:{name}")), |n| {
                    builtin(n)
                        .map(str::to_string)
                        .ok_or_else(|| Error::usage(format!("no built-in table {n}")))
                })
            }
            _ => Err(Error::invalid(
                &path,
                "manifest not found (neither a file nor a built-in name)",
            )),
        }
    }

    fn parse(text: &str, origin: &Path, read: impl Fn(&str) -> Result<String>) -> Result<Self> {
        let file: ManifestFile =
            toml::from_str(text).map_err(|e| Error::invalid(origin, format!("manifest: {e}")))?;
        let label_text = read(&file.label_table)?;
        let class_text = read(
            file.class_table
                .as_deref()
                .unwrap_or("modelnet40-classes.toml"),
        )?;
        let refl_text = read(file.reflectivity.as_deref().unwrap_or("reflectivity.toml"))?;
        Self::from_texts(text, &label_text, &class_text, &refl_text, origin)
    }

    /// A manifest from its text and the texts of its three tables (as `dataset.json` records
    /// them).
    pub fn from_texts(
        text: &str,
        label_text: &str,
        class_text: &str,
        refl_text: &str,
        origin: &Path,
    ) -> Result<Self> {
        let file: ManifestFile =
            toml::from_str(text).map_err(|e| Error::invalid(origin, format!("manifest: {e}")))?;
        let labels: LabelTable = toml::from_str(label_text).map_err(|e| {
            Error::invalid(origin, format!("label table {}: {e}", file.label_table))
        })?;
        let mut classes = ClassTable::parse(class_text, refl_text, origin)?;
        if let Some(names) = &file.draw_classes {
            classes = (classes.subset(names))
                .map_err(|why| Error::invalid(origin, format!("draw_classes: {why}")))?;
        }
        let mut h = Sha256::new();
        for t in [text, label_text, class_text, refl_text] {
            h.update((t.len() as u64).to_le_bytes());
            h.update(t.as_bytes());
        }
        let m = Manifest {
            file,
            labels,
            classes,
            origin: origin.display().to_string(),
            sha256: hex(&h.finalize()),
            text: text.to_string(),
            label_text: label_text.to_string(),
            class_text: class_text.to_string(),
            refl_text: refl_text.to_string(),
        };
        m.validate().map_err(|msg| Error::invalid(origin, msg))?;
        Ok(m)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let f = &self.file;
        let s = &f.sensor;
        if s.beams == 0 || s.width == 0 || s.beams > 1024 || s.width > 16384 {
            return Err(format!(
                "sensor: beams {} / width {} out of range",
                s.beams, s.width
            ));
        }
        if s.fov_up_deg <= s.fov_down_deg || s.fov_up_deg > 90.0 || s.fov_down_deg < -90.0 {
            return Err(format!(
                "sensor: fov up {} must exceed fov down {}",
                s.fov_up_deg, s.fov_down_deg
            ));
        }
        if f.base.sequences.is_empty() {
            return Err("base.sequences is empty".into());
        }
        let p = &f.placement;
        if p.radius_m <= 0.0 || p.grid_cell_m <= 0.0 || p.attempts == 0 || p.max_slope_deg <= 0.0 {
            return Err(
                "placement: radius, grid cell, attempts and max slope must be positive".into(),
            );
        }
        if f.splits.is_empty() {
            return Err("no [splits.*] defined".into());
        }
        for (name, sp) in &f.splits {
            if !(0.0..=1.0).contains(&sp.anomalous_fraction) {
                return Err(format!(
                    "split {name}: anomalous_fraction {} outside [0, 1]",
                    sp.anomalous_fraction
                ));
            }
            let total: f64 = sp.object_count_probs.iter().sum();
            if sp.object_count_probs.is_empty()
                || sp.object_count_probs.iter().any(|p| p.is_nan() || *p < 0.0)
                || (total - 1.0).abs() > 1e-9
            {
                return Err(format!(
                    "split {name}: object_count_probs must be non-negative and sum to 1"
                ));
            }
            if sp.surfaces.is_empty() {
                return Err(format!("split {name}: no allowed surfaces"));
            }
            for id in &sp.surfaces {
                if self.labels.name(*id).is_none() {
                    return Err(format!(
                        "split {name}: surface label {id} is not in the label table"
                    ));
                }
            }
        }
        if self.labels.name(f.anomaly_label).is_none() {
            return Err(format!(
                "anomaly_label {} is not in the label table",
                f.anomaly_label
            ));
        }
        for l in &self.labels.labels {
            if l.learning >= self.labels.learning_classes.len() {
                return Err(format!(
                    "label {}: learning class {} out of range",
                    l.id, l.learning
                ));
            }
        }
        Ok(())
    }

    pub fn split(&self, name: &str) -> Result<&SplitRules> {
        self.file.splits.get(name).ok_or_else(|| {
            Error::usage(format!(
                "manifest {} has no split {name:?} (it has: {})",
                self.file.name,
                self.file
                    .splits
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
    }
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_load_and_carry_the_protocol() {
        let k = Manifest::load("semantickitti-ood").unwrap();
        assert_eq!(k.file.sensor.beams, 64);
        assert_eq!(k.split("multi").unwrap().surfaces, vec![40, 44, 48, 49]);
        let n = Manifest::load("nuscenes-ood").unwrap();
        assert_eq!(n.file.anomaly_label, 100);
        assert_eq!(n.file.base.sequences.len(), 150);
        assert_eq!(n.labels.name(2), Some("human.pedestrian.adult"));
        let p = Manifest::load("semanticposs-ood").unwrap();
        assert_eq!(p.file.sensor.beams, 40);
        assert_eq!(k.classes.classes.len(), 29);
        assert!((k.classes.rho_mean - 0.4).abs() < 0.05);
    }

    #[test]
    fn drawn_classes_keep_the_whole_tables_mean_rho() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("seven.toml");
        let with = |line: &str| {
            let text = builtin("semantickitti-ood.toml")
                .unwrap()
                .replace("\n[base]", &format!("\n{line}\n\n[base]"));
            std::fs::write(&path, text).unwrap();
            Manifest::load(path.to_str().unwrap())
        };
        let m = with(r#"draw_classes = ["bathtub", "chair", "toilet"]"#).unwrap();
        let names: Vec<&str> = m.classes.classes.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["bathtub", "chair", "toilet"]);
        // The 29 classes' mean (§5), not the three's (0.60, 0.35, 0.60).
        let all = ClassTable::builtin();
        assert_eq!(m.classes.rho_mean, all.rho_mean);
        assert!((all.rho_mean - 0.4121).abs() < 1e-4, "{}", all.rho_mean);
        for bad in [
            r#"draw_classes = ["bathtub", "car"]"#,
            r#"draw_classes = []"#,
        ] {
            let e = with(bad).unwrap_err().to_string();
            assert!(
                e.contains("seven.toml") && e.contains("draw_classes"),
                "{e}"
            );
        }
        assert!(with(r#"draw_classes = ["car"]"#)
            .unwrap_err()
            .to_string()
            .contains("excluded"));
    }

    #[test]
    fn invalid_manifest_names_the_fault() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.toml");
        let text = builtin("semantickitti-ood.toml")
            .unwrap()
            .replace("[1.0]", "[0.5]");
        std::fs::write(&path, text).unwrap();
        let e = Manifest::load(path.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("sum to 1"), "{e}");
    }
}
