//! The generator one scan at a time, in memory: anomalies inserted while training (outlier
//! exposure), with the same stages, rules and checks as `generate`. Keyed by a scan of the
//! run, the output is byte for byte what `generate` writes for that scan.
//!
//! Nothing here starts a thread or touches rayon: an inserter made before a `fork` (a PyTorch
//! data loader's workers) works in every child.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;

use crate::dataset::{FailureRecord, ObjectRecord};
use crate::error::{Error, Result};
use crate::io::{Label, Point};
use crate::manifest::{ClassTable, Manifest, SplitRules};
use crate::modelnet::ModelIndex;

use super::grid::AllowedSurfaces;
use super::label::OutputScan;
use super::models::MeshCache;
use super::scan::{generate_scan, Context, Workspace};
use super::{rng, ObjectSampling};

/// Where the meshes come from.
#[derive(Debug, Clone)]
pub enum MeshSource {
    /// A ModelNet40 tree (`<class>/{train,test}/*.off`), as `generate --modelnet` reads it.
    Tree(PathBuf),
    /// Mesh files, each in its class's folder.
    Files(Vec<PathBuf>),
}

/// Which random stream draws a scan's objects.
#[derive(Debug, Clone, Copy)]
pub enum DrawKey<'a> {
    /// The generator's own stream of this scan of the run: the output is the bytes `generate`
    /// writes for it.
    Scan { sequence: &'a str, id: &'a str },
    /// The caller's key (e.g. epoch × dataset size + index): one draw per key, reproducible.
    Key(u64),
}

/// What the inserter did to one scan: the output scan, as `generate` would write it, with its
/// `insertions.jsonl` records and the base points it removed.
#[derive(Debug, Clone)]
pub struct Insertion {
    pub points: Vec<Point>,
    pub labels: Vec<Label>,
    pub objects: Vec<ObjectRecord>,
    pub failures: Vec<FailureRecord>,
    /// Indices of the removed base points, ascending.
    pub removed: Vec<u32>,
}

/// How an inserter is made: `Inserter::new(manifest, split, meshes, InserterOptions::default())`
/// is the generator's run with the manifest's seed and sampling mode.
#[derive(Debug, Clone, Default)]
pub struct InserterOptions {
    /// The run's seed (default: the manifest's).
    pub seed: Option<u64>,
    /// Sampling mode and sensor effects (default: the manifest's mode, no effects).
    pub sampling: Option<ObjectSampling>,
    /// Draw only these classes (default: the whole class table).
    pub classes: Option<Vec<String>>,
    /// Replace the split's share of scans that receive objects (e.g. 1.0, when the data
    /// loader decides itself which samples get objects). The draws stay the same stream.
    pub anomalous_fraction: Option<f64>,
}

/// The manifest, the split's rules and the meshes, loaded once; `insert` runs the protocol on
/// one scan. Shared by threads (`Sync`); each thread works in its own memory.
pub struct Inserter {
    manifest: Manifest,
    split_name: String,
    split: SplitRules,
    classes: ClassTable,
    surfaces: AllowedSurfaces,
    real_objects: crate::real_objects::RealObjects,
    models: MeshCache,
    sampling: ObjectSampling,
    seed: u64,
}

thread_local! {
    /// Each thread works in the same memory call after call (nothing carries over but capacity).
    static WORKSPACE: RefCell<Workspace> = RefCell::default();
}

impl Inserter {
    pub fn new(
        manifest: Manifest,
        split: &str,
        meshes: &MeshSource,
        opts: InserterOptions,
    ) -> Result<Self> {
        let mut rules = manifest.split(split)?.clone();
        if let Some(f) = opts.anomalous_fraction {
            if !(0.0..=1.0).contains(&f) {
                return Err(Error::usage(format!(
                    "anomalous_fraction {f} is not a probability in [0, 1]"
                )));
            }
            rules.anomalous_fraction = f;
        }
        let classes = match &opts.classes {
            Some(names) => (manifest.classes.subset(names))
                .map_err(|why| Error::usage(format!("classes: {why}")))?,
            None => manifest.classes.clone(),
        };
        let index = match meshes {
            MeshSource::Tree(root) => ModelIndex::scan(root, &classes)?,
            MeshSource::Files(files) => ModelIndex::from_files(files, &classes)?,
        };
        index.require_complete()?;
        let sampling = opts.sampling.unwrap_or(ObjectSampling {
            mode: manifest.file.sampling.mode,
            effects: crate::effects::SensorEffects::None,
        });
        Ok(Inserter {
            surfaces: AllowedSurfaces::new(&rules.surfaces, &manifest.labels),
            real_objects: crate::real_objects::RealObjects::of(&manifest)?,
            seed: opts.seed.unwrap_or(manifest.file.seed),
            models: MeshCache::new(index),
            split_name: split.to_string(),
            split: rules,
            classes,
            manifest,
            sampling,
        })
    }

    /// Parse every mesh now (and, in the raycast modes, build its ray structure), instead of
    /// on its first draw: made before a `fork`, the children share them. A malformed mesh is
    /// an error naming its file, here rather than in some later call.
    pub fn preload(&self) -> Result<usize> {
        let raycast = self.sampling.mode != crate::manifest::SamplingMode::RangeImage;
        let mut n = 0;
        for c in &self.classes.classes {
            for model in 0..self.models.models_of(&c.name) {
                let mesh = self.models.get(&c.name, model)?;
                if raycast {
                    mesh.ray_mesh();
                }
                n += 1;
            }
        }
        Ok(n)
    }

    /// The meshes the inserter draws from, per class.
    pub fn models(&self) -> &ModelIndex {
        self.models.index()
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn sampling(&self) -> ObjectSampling {
        self.sampling
    }

    /// The random stream of a draw key.
    fn stream(&self, key: DrawKey) -> ChaCha8Rng {
        let (dataset, split) = (&self.manifest.file.name, &self.split_name);
        match key {
            DrawKey::Scan { sequence, id } => {
                rng::scan_stream(self.seed, dataset, split, sequence, id)
            }
            DrawKey::Key(k) => rng::key_stream(self.seed, dataset, split, k),
        }
    }

    /// Insert anomalies into one scan (`points` and `labels` as read from its `.bin` and
    /// `.label`; `tag`, SemanticPOSS's `.tag` file). An input that is not a scan (no point, a
    /// count mismatch, a non-finite value) is a usage error saying which; so is a scan whose
    /// rings cannot be estimated in a raycast mode.
    pub fn insert(
        &self,
        points: &[Point],
        labels: &[Label],
        key: DrawKey,
        tag: Option<&Path>,
    ) -> Result<Insertion> {
        check_scan(points, labels)?;
        let (m, s) = (&self.manifest, self.sampling);
        let ctx = Context::of_run(
            m,
            &self.split,
            &self.surfaces,
            &self.classes,
            &self.models,
            &self.real_objects,
            s,
        );
        let mut rng = self.stream(key);
        let g = WORKSPACE
            .with_borrow_mut(|ws| generate_scan(&ctx, points, labels, tag, ws, &mut rng))?;
        let out = OutputScan::new(points, labels, &g.removed, &g.object_points, &g.slots);
        // The bytes `generate` writes, read back as the arrays they are.
        let mut bytes = Vec::with_capacity(out.len() * 16);
        out.write_points(&mut bytes).expect("writing to memory");
        let points = bytemuck::pod_collect_to_vec(&bytes);
        bytes.clear();
        out.write_labels(&mut bytes).expect("writing to memory");
        let labels = bytemuck::pod_collect_to_vec(&bytes);
        Ok(Insertion {
            points,
            labels,
            objects: g.objects,
            failures: g.failures,
            removed: g.removed,
        })
    }
}

/// The checks `generate`'s readers make on a scan and its labels, for arrays given in memory.
fn check_scan(points: &[Point], labels: &[Label]) -> Result<()> {
    if points.is_empty() {
        return Err(Error::usage("the scan has no point"));
    }
    if labels.len() != points.len() {
        return Err(Error::usage(format!(
            "{} labels for {} points (one label per point)",
            labels.len(),
            points.len()
        )));
    }
    if let Some(i) = crate::io::first_non_finite(points) {
        return Err(Error::usage(format!(
            "point {i} has a non-finite value {:?}",
            points[i]
        )));
    }
    Ok(())
}
