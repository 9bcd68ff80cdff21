from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]

class PointMetrics:
    def __init__(self, anomaly_label: int = 2, protocol: str = "stu") -> None: ...
    def update(self, points: npt.NDArray[Any], scores: npt.NDArray[Any], labels: npt.NDArray[Any]) -> None: ...
    def compute(self) -> Dict[str, Any]: ...
    @property
    def scans(self) -> int: ...
    @property
    def scans_scored(self) -> int: ...

class Inserter:
    def __init__(
        self,
        manifest: str,
        split: str,
        modelnet: Union[_Path, Sequence[_Path]],
        seed: Optional[int] = ...,
        sampling: Optional[str] = ...,
        classes: Optional[Sequence[str]] = ...,
        sensor_effects: Optional[str] = ...,
        anomalous_fraction: Optional[float] = ...,
    ) -> None: ...
    def preload(self) -> int: ...
    def insert(
        self,
        points: npt.NDArray[Any],
        labels: npt.NDArray[Any],
        scan: Optional[str] = ...,
        rng: Optional[int] = ...,
        tag: Optional[_Path] = ...,
    ) -> Dict[str, Any]: ...
    @property
    def seed(self) -> int: ...
    @property
    def sampling(self) -> str: ...
    @property
    def models(self) -> Dict[str, int]: ...

def score(
    dataset: _Path,
    predictions: Union[_Path, Sequence[_Path]],
    *,
    instances: Optional[Sequence[_Path]] = ...,
    protocol: str = ...,
    anomaly_label: Optional[int] = ...,
    manifest: Optional[str] = ...,
    instances_from_scores: bool = ...,
    threshold: Optional[float] = ...,
    at_fpr95: bool = ...,
    cluster_radius: float = ...,
    min_points: int = ...,
    jobs: Optional[int] = ...,
) -> Dict[str, Any]: ...
def generate(
    manifest: str,
    split: str,
    base: _Path,
    modelnet: _Path,
    out: _Path,
    *,
    seed: Optional[int] = ...,
    jobs: Optional[int] = ...,
    shard: Optional[str] = ...,
    limit: Optional[int] = ...,
    sequences: Optional[List[str]] = ...,
    force: bool = ...,
    sampling: Optional[str] = ...,
    sensor_effects: Optional[str] = ...,
) -> Dict[str, Any]: ...
def verify(
    dataset: _Path,
    *,
    base: Optional[_Path] = ...,
    modelnet: Optional[_Path] = ...,
    sample: int = ...,
    jobs: Optional[int] = ...,
) -> Dict[str, Any]: ...
def read_scan(path: _Path) -> npt.NDArray[np.float32]: ...
def read_labels(path: _Path) -> npt.NDArray[np.uint32]: ...
def write_labels(path: _Path, labels: npt.NDArray[np.uint32]) -> None: ...
