"""lidar-ood from Python: STU-exact LiDAR anomaly metrics inside a training loop, anomalies
inserted into training scans (``Inserter``), and the toolkit (score, generate, verify, scan and
label I/O) with the CLI's options as keywords.

Every number comes from the same Rust library as the ``lidar-ood`` command line tool.
"""

import json as _json

from . import _lidar_ood
from ._lidar_ood import read_labels, read_scan, write_labels

__all__ = [
    "PointMetrics",
    "Inserter",
    "score",
    "generate",
    "verify",
    "read_scan",
    "read_labels",
    "write_labels",
]


class PointMetrics:
    """STU's point-level OoD metrics (AUROC, FPR@95, AP, range-binned AP), fed scan by scan.

    A drop-in for STU's ``PointOODMetricsCalculator``::

        metrics = PointMetrics(anomaly_label=2, protocol="stu")
        for points, scores, labels in loader:
            metrics.update(points, scores, labels)
        result = metrics.compute()   # {"auroc": ..., "fpr95": ..., "ap": ..., ...}

    ``points`` is (N, 3) or (N, 4) float32/float64, ``scores`` (N,) float16/32/64 (higher is
    more anomalous, cast to float32 as the STU script does), ``labels`` (N,) uint32/int32/int64
    raw SemanticKITTI labels (semantic id in the low 16 bits). Points that are unlabelled or
    outside 2.5-50 m are ignored; under ``protocol="stu"`` a scan with fewer than 5 anomaly
    points left is skipped (``"all-scans"`` keeps it). About 4 bytes are kept per evaluated
    point; contiguous float32 scores are read without a copy.
    """

    def __init__(self, anomaly_label: int = 2, protocol: str = "stu"):
        self._inner = _lidar_ood.PointMetrics(anomaly_label, protocol)

    def update(self, points, scores, labels) -> None:
        """Add one scan. Raises ValueError naming the argument on a bad shape, dtype, length
        or a non-finite score."""
        self._inner.update(points, scores, labels)

    def compute(self) -> dict:
        """All metrics so far (percentages, as ``lidar-ood score --json``): auroc, fpr95, ap,
        threshold, positives, negatives, range_ap (per bin: range_m, ap, positives,
        negatives), scans, scans_scored, anomaly_label. May be called again after more
        updates."""
        return _json.loads(self._inner.compute_json())

    @property
    def scans(self) -> int:
        """Scans given to update()."""
        return self._inner.scans

    @property
    def scans_scored(self) -> int:
        """Scans the protocol kept."""
        return self._inner.scans_scored


class Inserter:
    """The generator one scan at a time, for outlier exposure in a training data loader::

        inserter = Inserter("semantickitti-ood", "multi", "/data/ModelNet40", classes=["chair", "lamp"])
        out = inserter.insert(points, labels, rng=epoch * len(dataset) + index)
        out["points"], out["labels"]   # (N', 4) float32, (N',) uint32

    The manifest (a built-in name or a path) and the meshes are loaded once; ``insert`` runs
    the stages of ``lidar-ood generate`` (sample, place, occlude, re-sample through the scan's
    own beams, shade, label, order) on one scan, with the same rules and checks.

    ``modelnet`` is a ModelNet40 folder or a list of mesh files (each in its class's folder).
    ``seed`` defaults to the manifest's; ``sampling`` (``"range-image"``, ``"raycast"``,
    ``"raycast-moving"``) to the manifest's mode (range-image for the built-ins);
    ``sensor_effects`` is None, ``"scan"`` or ``"scan-objects"``; ``classes`` a subset of the manifest's classes to
    draw (keep the evaluation classes out of training); ``anomalous_fraction`` replaces the
    split's share of scans that receive objects (e.g. 1.0 when the loader decides itself).

    Meshes are parsed on first draw and kept; ``preload()`` parses them all at once, so that
    the workers of a ``fork`` data loader share them. Nothing starts a thread: an inserter
    made before ``fork`` works in the children, and it pickles (by its arguments) for
    ``spawn``.
    """

    def __init__(self, manifest, split, modelnet, seed=None, sampling=None, classes=None, sensor_effects=None, anomalous_fraction=None):
        if not isinstance(modelnet, (str, bytes)) and not hasattr(modelnet, "__fspath__"):
            modelnet = [str(f) for f in modelnet]
        self._args = (manifest, split, modelnet, seed, sampling, classes, sensor_effects, anomalous_fraction)
        self._inner = _lidar_ood.Inserter(*self._args)

    def __reduce__(self):
        return (Inserter, self._args)

    def preload(self) -> int:
        """Parse every mesh now (and build the ray structures in the raycast modes); returns
        how many. Raises ValueError naming a malformed mesh file."""
        return self._inner.preload()

    def insert(self, points, labels, scan=None, rng=None, tag=None) -> dict:
        """Insert anomalies into one scan: ``points`` (N, 4) float32 (x, y, z, intensity;
        float64 is rounded to float32), ``labels`` (N,) uint32 raw SemanticKITTI labels.

        Exactly one of ``scan`` and ``rng`` says which objects are drawn: ``scan="08/000123"``
        is the draw ``lidar-ood generate`` makes for that scan with this seed (the output is
        byte-identical to the file it writes), ``rng`` an integer key (e.g.
        ``epoch * len(dataset) + index``): the same key gives the same insertion, in any
        process. ``tag`` is SemanticPOSS's ``.tag`` file of the scan, where it has one.

        Returns a dict: ``points`` (N', 4) float32 and ``labels`` (N',) uint32, the output scan
        (the anomaly label and fresh instance ids on the object points); ``objects`` and
        ``failures``, the ``insertions.jsonl`` records of this scan; ``removed``, the indices
        of the base points the objects hide (int64). A scan may receive no object (the split's
        anomalous fraction, or no placement that fits): then ``points`` is the input.

        The input arrays are never changed. Bad input (shape, dtype, a non-finite value, a
        label count mismatch, a scan whose rings cannot be estimated in a raycast mode)
        raises ValueError naming the argument. The GIL is released during the work."""
        pts, lab, objects, failures, removed = self._inner.insert(points, labels, scan, rng, tag)
        return {
            "points": pts,
            "labels": lab,
            "objects": _json.loads(objects),
            "failures": _json.loads(failures),
            "removed": removed,
        }

    @property
    def seed(self) -> int:
        """The run's seed."""
        return self._inner.seed

    @property
    def sampling(self) -> str:
        """The sampling mode."""
        return self._inner.sampling

    @property
    def models(self) -> dict:
        """Mesh files per class drawn from."""
        return self._inner.models


def score(dataset, predictions, **options) -> dict:
    """``lidar-ood score --json`` as a dict. ``predictions`` is one folder or a list of them;
    keyword options as on the command line: instances, protocol, anomaly_label, manifest,
    instances_from_scores, threshold, at_fpr95, cluster_radius, min_points, jobs."""
    if isinstance(predictions, (str, bytes)) or hasattr(predictions, "__fspath__"):
        predictions = [predictions]
    return _json.loads(_lidar_ood.score_json(dataset, list(predictions), **options))


def generate(manifest, split, base, modelnet, out, **options) -> dict:
    """``lidar-ood generate --json`` as a dict (the run's summary). Keyword options as on the
    command line: seed, jobs, shard ("K/N"), limit, sequences (a list), force, sampling
    ("range-image", "raycast" or "raycast-moving"), sensor_effects ("none", "scan" or "scan-objects")."""
    return _json.loads(_lidar_ood.generate_json(manifest, split, base, modelnet, out, **options))


def verify(dataset, **options) -> dict:
    """``lidar-ood verify --json`` as a dict: {"problems": [...], ...}; an empty problem list
    means the dataset is what it claims to be. Keyword options: base and modelnet (together),
    sample, jobs."""
    return _json.loads(_lidar_ood.verify_json(dataset, **options))
