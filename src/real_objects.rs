//! The real objects of each label table (`manifests/real-objects.toml`): the classes whose
//! instance-labelled objects in a base scan `audit --base` compares the inserted objects with,
//! and `--sensor-effects scan` reads the objects' response on (PROTOCOL.md §5b, §10).

use std::collections::BTreeSet;
use std::path::Path;

use serde::Deserialize;

use crate::manifest::LabelTable;

const REAL_OBJECTS: &str = include_str!("../manifests/real-objects.toml");

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RealObjectsFile {
    table: Vec<RealObjectsEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RealObjectsEntry {
    labels: String,
    classes: Vec<String>,
}

/// The real-object classes `manifests/real-objects.toml` names for a label table (by the
/// table's file name, however the manifest referred to it); None for a table it does not list.
pub fn real_object_classes(label_table: &str) -> Option<Vec<String>> {
    let file: RealObjectsFile = toml::from_str(REAL_OBJECTS).expect("built-in, tested");
    let name = Path::new(label_table)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(label_table);
    (file.table.into_iter())
        .find(|t| t.labels == name)
        .map(|t| t.classes)
}

/// The raw label ids of the learning classes `classes` of `table`; an unknown name is an error.
pub fn real_object_labels(
    table: &LabelTable,
    classes: &[String],
) -> std::result::Result<BTreeSet<u16>, String> {
    let mut ids = BTreeSet::new();
    for c in classes {
        let learning = (table.learning_classes.iter())
            .position(|l| l == c)
            .filter(|&k| k > 0)
            .ok_or_else(|| {
                format!(
                    "real-object class {c:?} is not a learning class of the label table ({})",
                    table.learning_classes[1..].join(", ")
                )
            })?;
        ids.extend(
            (table.labels.iter())
                .filter(|l| l.learning == learning)
                .map(|l| l.id),
        );
    }
    Ok(ids)
}

/// The raw labels of a manifest's real objects, as `--sensor-effects scan` reads them: the
/// classes `manifests/real-objects.toml` names for its label table, none for a table it does
/// not list (SemanticPOSS), whose objects then respond as the scan's surfaces.
#[derive(Debug, Clone, Default)]
pub struct RealObjects(BTreeSet<u16>);

impl RealObjects {
    pub fn of(manifest: &crate::manifest::Manifest) -> crate::Result<Self> {
        let Some(classes) = real_object_classes(&manifest.file.label_table) else {
            return Ok(RealObjects::default());
        };
        real_object_labels(&manifest.labels, &classes)
            .map(RealObjects)
            .map_err(|why| {
                crate::Error::usage(format!(
                    "label table {}: {why} (manifests/real-objects.toml)",
                    manifest.file.label_table
                ))
            })
    }

    pub fn contains(&self, label: u16) -> bool {
        self.0.contains(&label)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_real_object_tables_name_learning_classes_of_their_label_tables() {
        for (table, n) in [
            ("labels-semantickitti.toml", 8),
            ("labels-nuscenes.toml", 10),
        ] {
            let classes = real_object_classes(table).unwrap();
            assert_eq!(classes.len(), n);
            let labels: LabelTable =
                toml::from_str(crate::manifest::builtin(table).unwrap()).unwrap();
            let ids = real_object_labels(&labels, &classes).unwrap();
            assert!(!ids.is_empty());
        }
        assert!(real_object_classes("labels-semanticposs.toml").is_none());
        assert!(real_object_classes("/some/where/labels-semantickitti.toml").is_some());
        let labels: LabelTable =
            toml::from_str(crate::manifest::builtin("labels-semantickitti.toml").unwrap()).unwrap();
        let err = real_object_labels(&labels, &["chair".to_string()]).unwrap_err();
        assert!(err.contains("\"chair\""), "{err}");
        // Moving classes count as their learning class.
        let car = real_object_labels(&labels, &["car".to_string()]).unwrap();
        assert!(car.contains(&10) && car.contains(&252), "{car:?}");
    }
}
