"""What the Python tests share: the CLI binary, and the CLI's demo inputs."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def cli():
    """The lidar-ood binary (LIDAR_OOD_BIN, or the repository's release build)."""
    p = Path(os.environ.get("LIDAR_OOD_BIN", REPO / "target" / "release" / "lidar-ood"))
    assert p.exists(), f"lidar-ood binary not found at {p}: build it or set LIDAR_OOD_BIN"
    return str(p)


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """The CLI's demo: a synthetic base, both splits generated, baseline predictions."""
    out = tmp_path_factory.mktemp("demo")
    subprocess.run([cli(), "demo", "--out", str(out), "--scans", "12"], check=True, capture_output=True)
    return out
