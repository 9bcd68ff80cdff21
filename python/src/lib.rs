//! Python bindings of the lidar-ood library (the crate the CLI uses, without Rerun): the
//! STU point metrics fed array by array inside a validation loop, and score, generate, verify
//! and the scan/label readers. No metric is computed here: every number comes from the same
//! library functions as `lidar-ood score`.

use std::path::PathBuf;

use numpy::{
    dtype, PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray1,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

use lidar_ood::score::cluster::{Clustering, ThresholdRule};
use lidar_ood::score::{evaluated_bins, PointPools, Protocol, ScoreRequest};

/// A library error as the Python exception users expect, with the same message.
fn py_err(e: lidar_ood::Error) -> PyErr {
    match e {
        lidar_ood::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// `obj` as a NumPy array, or a ValueError naming the argument.
fn as_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyUntypedArray>> {
    obj.downcast::<PyUntypedArray>().cloned().map_err(|_| {
        let ty = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        value_error(format!("{name}: expected a NumPy array, got {ty}"))
    })
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().to_string()
}

/// Scores as float32, the STU cast (float64 rounds once, float16 widens exactly); borrowed
/// without a copy when they already are contiguous float32.
enum Scores<'py> {
    Borrowed(PyReadonlyArray1<'py, f32>),
    Owned(Vec<f32>),
}

fn scores<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Scores<'py>> {
    let a = as_array(obj, "scores")?;
    if a.ndim() != 1 {
        return Err(value_error(format!(
            "scores: expected a 1-D array, got shape {:?}",
            a.shape()
        )));
    }
    let py = obj.py();
    let d = a.dtype();
    let s = if d.is_equiv_to(&dtype::<f32>(py)) {
        let r = a.downcast::<PyArray1<f32>>()?.readonly();
        if r.as_slice().is_ok() {
            Scores::Borrowed(r)
        } else {
            Scores::Owned(r.as_array().iter().copied().collect())
        }
    } else if d.is_equiv_to(&dtype::<f64>(py)) {
        let r = a.downcast::<PyArray1<f64>>()?.readonly();
        Scores::Owned(r.as_array().iter().map(|&x| x as f32).collect())
    } else if d.is_equiv_to(&dtype::<half::f16>(py)) {
        let r = a.downcast::<PyArray1<half::f16>>()?.readonly();
        Scores::Owned(r.as_array().iter().map(|&x| f32::from(x)).collect())
    } else {
        return Err(value_error(format!(
            "scores: dtype {} is not float16, float32 or float64",
            dtype_name(&a)
        )));
    };
    let v: &[f32] = match &s {
        Scores::Borrowed(r) => r.as_slice().expect("checked contiguous"),
        Scores::Owned(v) => v,
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(value_error(format!(
            "scores: element {i} is {} (scores must be finite)",
            v[i]
        )));
    }
    Ok(s)
}

impl Scores<'_> {
    fn as_slice(&self) -> &[f32] {
        match self {
            Scores::Borrowed(r) => r.as_slice().expect("checked contiguous"),
            Scores::Owned(v) => v,
        }
    }
}

/// Each row of a points array (N, 3) or (N, 4), float32 or float64 (rounded to float32 once),
/// as x, y, z and the intensity (0 where there is none), mapped by `f`. `intensity`: whether
/// the array must have the fourth column.
fn point_rows<T>(
    obj: &Bound<'_, PyAny>,
    intensity: bool,
    f: impl Fn([f32; 4]) -> T,
) -> PyResult<Vec<T>> {
    let a = as_array(obj, "points")?;
    let shape = a.shape().to_vec();
    let columns_ok = a.ndim() == 2 && (shape[1] == 4 || (!intensity && shape[1] == 3));
    if !columns_ok {
        let want = if intensity {
            "(N, 4) (x, y, z, intensity)"
        } else {
            "(N, 3) or (N, 4)"
        };
        return Err(value_error(format!(
            "points: expected shape {want}, got {shape:?}"
        )));
    }
    let py = obj.py();
    macro_rules! rows {
        ($t:ty) => {{
            let r = a.downcast::<PyArray2<$t>>()?.readonly();
            let v = r.as_array();
            v.rows()
                .into_iter()
                .map(|p| {
                    let i = if p.len() > 3 { p[3] as f32 } else { 0.0 };
                    f([p[0] as f32, p[1] as f32, p[2] as f32, i])
                })
                .collect()
        }};
    }
    if a.dtype().is_equiv_to(&dtype::<f32>(py)) {
        Ok(rows!(f32))
    } else if a.dtype().is_equiv_to(&dtype::<f64>(py)) {
        Ok(rows!(f64))
    } else {
        Err(value_error(format!(
            "points: dtype {} is not float32 or float64",
            dtype_name(&a)
        )))
    }
}

/// The float32 range of each point, as the STU script computes it on float32 points.
fn ranges(obj: &Bound<'_, PyAny>) -> PyResult<Vec<f32>> {
    point_rows(obj, false, |p| {
        (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
    })
}

/// Each raw SemanticKITTI label word of an (N,) uint32, int32 or int64 array, widened to i64
/// and mapped by `f` (its index and value).
fn map_labels<T>(
    obj: &Bound<'_, PyAny>,
    f: impl Fn(usize, i64) -> PyResult<T>,
) -> PyResult<Vec<T>> {
    let a = as_array(obj, "labels")?;
    if a.ndim() != 1 {
        return Err(value_error(format!(
            "labels: expected a 1-D array, got shape {:?}",
            a.shape()
        )));
    }
    let py = obj.py();
    let d = a.dtype();
    macro_rules! each {
        ($t:ty) => {{
            let r = a.downcast::<PyArray1<$t>>()?.readonly();
            let v = r.as_array();
            v.iter().enumerate().map(|(i, &l)| f(i, l as i64)).collect()
        }};
    }
    if d.is_equiv_to(&dtype::<u32>(py)) {
        each!(u32)
    } else if d.is_equiv_to(&dtype::<i32>(py)) {
        each!(i32)
    } else if d.is_equiv_to(&dtype::<i64>(py)) {
        each!(i64)
    } else {
        Err(value_error(format!(
            "labels: dtype {} is not uint32, int32 or int64",
            dtype_name(&a)
        )))
    }
}

/// The semantic ids (low 16 bits) of raw SemanticKITTI labels, as STU's `labels & 0xFFFF`.
fn semantics(obj: &Bound<'_, PyAny>) -> PyResult<Vec<u16>> {
    map_labels(obj, |_, l| Ok((l as u32 & 0xFFFF) as u16))
}

/// STU's point-level metrics, fed scan by scan: the exact numbers of `lidar-ood score`, with
/// about 4 bytes per evaluated point kept.
#[pyclass(module = "lidar_ood._lidar_ood")]
struct PointMetrics {
    anomaly_label: u16,
    protocol: Protocol,
    pools: PointPools,
    scans: usize,
    scans_scored: usize,
}

#[pymethods]
impl PointMetrics {
    #[new]
    #[pyo3(signature = (anomaly_label = 2, protocol = "stu"))]
    fn new(anomaly_label: u16, protocol: &str) -> PyResult<Self> {
        Ok(PointMetrics {
            anomaly_label,
            protocol: protocol.parse().map_err(py_err)?,
            pools: PointPools::new(),
            scans: 0,
            scans_scored: 0,
        })
    }

    /// Add one scan: points (N, 3|4), scores (N,), raw labels (N,).
    fn update(
        &mut self,
        points: &Bound<'_, PyAny>,
        scores: &Bound<'_, PyAny>,
        labels: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let r = ranges(points)?;
        let s = self::scores(scores)?;
        let sem = semantics(labels)?;
        let (n, ns, nl) = (r.len(), s.as_slice().len(), sem.len());
        if ns != n || nl != n {
            return Err(value_error(format!(
                "points, scores and labels must have one entry per point: got {n} points, {ns} scores, {nl} labels"
            )));
        }
        let anomaly = self.anomaly_label;
        self.scans += 1;
        if let Some(bin) = evaluated_bins(n, |k| r[k], |k| sem[k], anomaly, self.protocol) {
            self.scans_scored += 1;
            self.pools.add(&bin, |k| sem[k] == anomaly, s.as_slice());
        }
        Ok(())
    }

    /// Every metric so far, as the JSON text `compute()` parses.
    fn compute_json(&mut self, py: Python<'_>) -> PyResult<String> {
        let pools = &mut self.pools;
        let (point, range_ap) = py.allow_threads(|| pools.metrics());
        let mut v = serde_json::to_value(point).expect("serialises");
        let m = v.as_object_mut().expect("struct");
        m.insert(
            "range_ap".into(),
            serde_json::to_value(&range_ap).expect("serialises"),
        );
        m.insert("scans".into(), self.scans.into());
        m.insert("scans_scored".into(), self.scans_scored.into());
        m.insert("anomaly_label".into(), self.anomaly_label.into());
        Ok(serde_json::Value::Object(m.clone()).to_string())
    }

    #[getter]
    fn scans(&self) -> usize {
        self.scans
    }

    #[getter]
    fn scans_scored(&self) -> usize {
        self.scans_scored
    }
}

/// `lidar-ood score --json`, as JSON text.
#[pyfunction]
#[pyo3(signature = (dataset, predictions, instances = None, protocol = "stu", anomaly_label = None,
    manifest = None, instances_from_scores = false, threshold = None, at_fpr95 = false,
    cluster_radius = 1.0, min_points = 1, jobs = None))]
#[allow(clippy::too_many_arguments)] // the CLI's options, as keyword arguments
fn score_json(
    py: Python<'_>,
    dataset: PathBuf,
    predictions: Vec<PathBuf>,
    instances: Option<Vec<PathBuf>>,
    protocol: &str,
    anomaly_label: Option<u16>,
    manifest: Option<String>,
    instances_from_scores: bool,
    threshold: Option<f64>,
    at_fpr95: bool,
    cluster_radius: f64,
    min_points: usize,
    jobs: Option<usize>,
) -> PyResult<String> {
    if threshold.is_some() && at_fpr95 {
        return Err(value_error("threshold and at_fpr95 exclude each other"));
    }
    let labels =
        lidar_ood::manifest::Manifest::load(manifest.as_deref().unwrap_or("semantickitti-ood"))
            .map_err(py_err)?
            .labels;
    let request = ScoreRequest {
        dataset,
        predictions,
        instances: instances.unwrap_or_default(),
        clustering: instances_from_scores.then(|| Clustering {
            rule: if at_fpr95 {
                ThresholdRule::AtFpr95
            } else {
                ThresholdRule::Fixed(threshold.unwrap_or(0.5))
            },
            radius_m: cluster_radius,
            min_points,
        }),
        protocol: protocol.parse().map_err(py_err)?,
        anomaly_label,
        labels,
    };
    let report = py
        .allow_threads(|| lidar_ood::with_threads(jobs, || request.run()))
        .map_err(py_err)?;
    Ok(serde_json::to_string(&report).expect("serialises"))
}

/// `lidar-ood generate --json`, as JSON text.
#[pyfunction]
#[pyo3(signature = (manifest, split, base, modelnet, out, seed = None, jobs = None, shard = None,
    limit = None, sequences = None, force = false, sampling = None, sensor_effects = None))]
#[allow(clippy::too_many_arguments)] // the CLI's options, as keyword arguments
fn generate_json(
    py: Python<'_>,
    manifest: &str,
    split: &str,
    base: PathBuf,
    modelnet: PathBuf,
    out: PathBuf,
    seed: Option<u64>,
    jobs: Option<usize>,
    shard: Option<String>,
    limit: Option<usize>,
    sequences: Option<Vec<String>>,
    force: bool,
    sampling: Option<String>,
    sensor_effects: Option<String>,
) -> PyResult<String> {
    let m = lidar_ood::manifest::Manifest::load(manifest).map_err(py_err)?;
    let mut opts = lidar_ood::generate::Options::new(m, split, &base, &modelnet, &out);
    opts.seed = seed;
    if let Some(s) = sampling {
        opts.sampling = s
            .parse()
            .map_err(|e: String| value_error(format!("sampling: {e}")))?;
    }
    opts.shard = shard
        .map(|s| {
            s.parse()
                .map_err(|e: String| value_error(format!("shard: {e}")))
        })
        .transpose()?;
    opts.sensor_effects = parse_effects(sensor_effects.as_deref())?;
    opts.limit = limit;
    opts.sequences = sequences;
    opts.force = force;
    let summary = py
        .allow_threads(|| lidar_ood::with_threads(jobs, || lidar_ood::generate::run(&opts)))
        .map_err(py_err)?;
    Ok(serde_json::to_string(&summary).expect("serialises"))
}

/// `lidar-ood verify --json`, as JSON text.
#[pyfunction]
#[pyo3(signature = (dataset, base = None, modelnet = None, sample = 8, jobs = None))]
fn verify_json(
    py: Python<'_>,
    dataset: PathBuf,
    base: Option<PathBuf>,
    modelnet: Option<PathBuf>,
    sample: usize,
    jobs: Option<usize>,
) -> PyResult<String> {
    let inputs = match (&base, &modelnet) {
        (Some(b), Some(m)) => Some((b.as_path(), m.as_path())),
        (None, None) => None,
        _ => return Err(value_error("base and modelnet go together")),
    };
    let report = py
        .allow_threads(|| {
            lidar_ood::with_threads(jobs, || {
                lidar_ood::verify::verify(&lidar_ood::verify::VerifyOptions {
                    dataset: &dataset,
                    inputs,
                    sample,
                })
            })
        })
        .map_err(py_err)?;
    Ok(serde_json::to_string(&report).expect("serialises"))
}

/// A `.bin` scan as an (N, 4) float32 array: x, y, z, intensity.
#[pyfunction]
fn read_scan<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let points = lidar_ood::io::read_scan(&path).map_err(py_err)?;
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([points.len(), 4])
}

/// A `.label` file as an (N,) uint32 array (semantic id in the low 16 bits).
#[pyfunction]
fn read_labels<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray1<u32>>> {
    let labels = lidar_ood::io::read_labels(&path).map_err(py_err)?;
    Ok(PyArray1::from_vec(py, labels.iter().map(|l| l.0).collect()))
}

/// Write an (N,) uint32 array as a `.label` file, atomically.
#[pyfunction]
fn write_labels(path: PathBuf, labels: PyReadonlyArray1<'_, u32>) -> PyResult<()> {
    let v = labels.as_array();
    let bytes: Vec<u8> = v.iter().flat_map(|l| l.to_le_bytes()).collect();
    lidar_ood::io::write_atomic_bytes(&path, &bytes).map_err(py_err)
}

/// Points as the generator reads them: (N, 4) float32 (float64 is rounded to float32, as a
/// `.bin` stores it), every value finite.
fn scan_points(obj: &Bound<'_, PyAny>) -> PyResult<Vec<[f32; 4]>> {
    let rows = point_rows(obj, true, |p| p)?;
    if rows.is_empty() {
        return Err(value_error("points: the scan has no point"));
    }
    if let Some(i) = lidar_ood::io::first_non_finite(&rows) {
        return Err(value_error(format!(
            "points: row {i} has a non-finite value {:?}",
            rows[i]
        )));
    }
    Ok(rows)
}

/// Raw SemanticKITTI label words, (N,) uint32 (int32 and int64 when every value is one).
fn label_words(obj: &Bound<'_, PyAny>) -> PyResult<Vec<lidar_ood::io::Label>> {
    map_labels(obj, |i, l| {
        u32::try_from(l).map(lidar_ood::io::Label).map_err(|_| {
            value_error(format!(
                "labels: element {i} is {l}, not a uint32 label word"
            ))
        })
    })
}

/// `sensor_effects=`: None (the paper's, as "none"), or the CLI's `--sensor-effects` value.
fn parse_effects(s: Option<&str>) -> PyResult<lidar_ood::effects::SensorEffects> {
    s.map_or(Ok(lidar_ood::effects::SensorEffects::None), |s| {
        s.parse()
            .map_err(|e: String| value_error(format!("sensor_effects: {e}")))
    })
}

/// Where an inserter's meshes come from: a ModelNet tree, or a list of mesh files.
fn mesh_source(obj: &Bound<'_, PyAny>) -> PyResult<lidar_ood::generate::MeshSource> {
    use lidar_ood::generate::MeshSource;
    if obj.is_instance_of::<pyo3::types::PyString>() || obj.hasattr("__fspath__")? {
        return Ok(MeshSource::Tree(obj.extract()?));
    }
    let files: Vec<PathBuf> = obj
        .extract()
        .map_err(|_| value_error("modelnet: expected a ModelNet folder or a list of mesh files"))?;
    Ok(MeshSource::Files(files))
}

/// The generator one scan at a time: see `lidar_ood.Inserter`.
#[pyclass(module = "lidar_ood._lidar_ood", frozen)]
struct Inserter {
    inner: lidar_ood::generate::Inserter,
}

/// What `Inserter.insert` returns to the Python wrapper: points, labels, the object and
/// failure records as JSON text, the removed indices.
type InsertResult<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<u32>>,
    String,
    String,
    Bound<'py, PyArray1<i64>>,
);

#[pymethods]
impl Inserter {
    #[new]
    #[pyo3(signature = (manifest, split, modelnet, seed = None, sampling = None, classes = None,
        sensor_effects = None, anomalous_fraction = None))]
    #[allow(clippy::too_many_arguments)] // the generator's options, as keyword arguments
    fn new(
        py: Python<'_>,
        manifest: &str,
        split: &str,
        modelnet: &Bound<'_, PyAny>,
        seed: Option<u64>,
        sampling: Option<String>,
        classes: Option<Vec<String>>,
        sensor_effects: Option<String>,
        anomalous_fraction: Option<f64>,
    ) -> PyResult<Self> {
        use lidar_ood::generate::{InserterOptions, ObjectSampling};
        let m = lidar_ood::manifest::Manifest::load(manifest).map_err(py_err)?;
        let mode = match sampling {
            Some(s) => s
                .parse()
                .map_err(|e: String| value_error(format!("sampling: {e}")))?,
            None => m.file.sampling.mode,
        };
        let effects = parse_effects(sensor_effects.as_deref())?;
        let meshes = mesh_source(modelnet)?;
        let opts = InserterOptions {
            seed,
            sampling: Some(ObjectSampling { mode, effects }),
            classes,
            anomalous_fraction,
        };
        let inner = py
            .allow_threads(|| lidar_ood::generate::Inserter::new(m, split, &meshes, opts))
            .map_err(py_err)?;
        Ok(Inserter { inner })
    }

    /// Parse every mesh now; returns how many.
    fn preload(&self, py: Python<'_>) -> PyResult<usize> {
        py.allow_threads(|| self.inner.preload()).map_err(py_err)
    }

    #[pyo3(signature = (points, labels, scan = None, rng = None, tag = None))]
    fn insert<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        labels: &Bound<'py, PyAny>,
        scan: Option<String>,
        rng: Option<&Bound<'py, PyAny>>,
        tag: Option<PathBuf>,
    ) -> PyResult<InsertResult<'py>> {
        use lidar_ood::generate::DrawKey;
        let key_of = |k: &Bound<'py, PyAny>| -> PyResult<u64> {
            k.extract::<u64>().map_err(|_| {
                value_error(format!(
                    "rng: expected an integer key in [0, 2**64), got {}",
                    k.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })
        };
        let key = match (&scan, rng) {
            (Some(_), Some(_)) => {
                return Err(value_error(
                    "scan and rng exclude each other: scan draws generate's objects of that scan, rng the key's",
                ))
            }
            (None, None) => {
                return Err(value_error(
                    "give scan=\"SEQUENCE/ID\" (the objects generate draws for that scan) or rng=an integer key (e.g. epoch * len(dataset) + index)",
                ))
            }
            (None, Some(k)) => Some(key_of(k)?),
            (Some(_), None) => None,
        };
        let p = scan_points(points)?;
        let l = label_words(labels)?;
        if l.len() != p.len() {
            return Err(value_error(format!(
                "labels: {} labels for {} points (one label per point)",
                l.len(),
                p.len()
            )));
        }
        let draw = match (key, &scan) {
            (Some(k), _) => DrawKey::Key(k),
            (None, Some(s)) => {
                let (sequence, id) = s
                    .split_once('/')
                    .filter(|(a, b)| !a.is_empty() && !b.is_empty() && !b.contains('/'))
                    .ok_or_else(|| {
                        value_error(format!(
                            "scan: expected \"SEQUENCE/ID\" such as \"08/000123\", got {s:?}"
                        ))
                    })?;
                DrawKey::Scan { sequence, id }
            }
            (None, None) => unreachable!("checked above"),
        };
        let inner = &self.inner;
        let out = py
            .allow_threads(|| inner.insert(&p, &l, draw, tag.as_deref()))
            .map_err(|e| match e {
                // What is wrong with the scan itself (its rings, its instance ids).
                lidar_ood::Error::Usage(m) => value_error(format!("points: {m}")),
                other => py_err(other),
            })?;
        let n = out.points.len();
        let flat: Vec<f32> = out.points.iter().flatten().copied().collect();
        Ok((
            PyArray1::from_vec(py, flat).reshape([n, 4])?,
            PyArray1::from_vec(py, out.labels.iter().map(|l| l.0).collect()),
            serde_json::to_string(&out.objects).expect("serialises"),
            serde_json::to_string(&out.failures).expect("serialises"),
            PyArray1::from_vec(py, out.removed.iter().map(|&i| i as i64).collect()),
        ))
    }

    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed()
    }

    #[getter]
    fn sampling(&self) -> String {
        self.inner.sampling().mode.as_str().to_string()
    }

    /// Model files per class, as the inserter draws them.
    #[getter]
    fn models(&self) -> std::collections::BTreeMap<String, usize> {
        (self.inner.models().by_class.iter())
            .map(|(c, files)| (c.clone(), files.len()))
            .collect()
    }
}

#[pymodule]
fn _lidar_ood(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PointMetrics>()?;
    m.add_class::<Inserter>()?;
    m.add_function(wrap_pyfunction!(score_json, m)?)?;
    m.add_function(wrap_pyfunction!(generate_json, m)?)?;
    m.add_function(wrap_pyfunction!(verify_json, m)?)?;
    m.add_function(wrap_pyfunction!(read_scan, m)?)?;
    m.add_function(wrap_pyfunction!(read_labels, m)?)?;
    m.add_function(wrap_pyfunction!(write_labels, m)?)?;
    Ok(())
}
