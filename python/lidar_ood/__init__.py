"""lidar-ood from Python: STU-exact LiDAR anomaly metrics inside a training loop, and the
toolkit (score, generate, verify, scan and label I/O) with the CLI's options as keywords.

Every number comes from the same Rust library as the ``lidar-ood`` command line tool.
"""

import json as _json

from . import _lidar_ood
from ._lidar_ood import read_labels, read_scan, write_labels

__all__ = [
    "PointMetrics",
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
    ("range-image", "raycast" or "raycast-moving")."""
    return _json.loads(_lidar_ood.generate_json(manifest, split, base, modelnet, out, **options))


def verify(dataset, **options) -> dict:
    """``lidar-ood verify --json`` as a dict: {"problems": [...], ...}; an empty problem list
    means the dataset is what it claims to be. Keyword options: base and modelnet (together),
    sample, jobs."""
    return _json.loads(_lidar_ood.verify_json(dataset, **options))
