"""lidar_ood.Inserter: keyed by a scan it writes generate's bytes, in every sampling mode;
keyed by an integer the same draw in-process, in fork workers and in spawn workers; the input
arrays untouched; bad input refused with a ValueError naming the argument."""

import json
import multiprocessing
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import lidar_ood

REPO = Path(__file__).resolve().parents[2]
MODES = ["range-image", "raycast", "raycast-moving"]


def base_scans(base):
    folder = Path(base) / "sequences" / "08"
    for f in sorted((folder / "velodyne").glob("*.bin")):
        yield f.stem, lidar_ood.read_scan(f), lidar_ood.read_labels(folder / "labels" / f"{f.stem}.label")


@pytest.mark.parametrize("mode", MODES)
def test_a_scan_key_gives_the_bytes_generate_writes(demo, tmp_path, mode):
    out = tmp_path / "ood"
    lidar_ood.generate("semantickitti-ood", "multi", demo / "base", demo / "modelnet", out, seed=7, jobs=2, sampling=mode)
    lines = {json.loads(l)["scan"]: json.loads(l) for l in (out / "insertions.jsonl").read_text().splitlines()}
    inserter = lidar_ood.Inserter("semantickitti-ood", "multi", demo / "modelnet", seed=7, sampling=mode)
    assert inserter.sampling == mode and inserter.seed == 7
    objects = 0
    for sid, points, labels in base_scans(demo / "base"):
        got = inserter.insert(points, labels, scan=f"08/{sid}")
        o = out / "sequences" / "08"
        assert got["points"].dtype == np.float32 and got["points"].shape[1] == 4
        assert got["points"].tobytes() == (o / "velodyne" / f"{sid}.bin").read_bytes(), sid
        assert got["labels"].dtype == np.uint32
        assert got["labels"].tobytes() == (o / "labels" / f"{sid}.label").read_bytes(), sid
        line = lines[f"08/{sid}"]
        assert got["objects"] == line["objects"] and got["failures"] == line["failures"]
        kept = len(points) - len(got["removed"])
        assert kept + sum(r["points"] for r in got["objects"]) == line["points"]
        objects += len(got["objects"])
    assert objects > 0


@pytest.mark.parametrize("sampling,effects", [("raycast-moving", "scan"), ("range-image", "scan-objects")])
def test_sensor_effects_and_a_mesh_list_give_the_bytes_generate_writes(demo, tmp_path, sampling, effects):
    out = tmp_path / "ood"
    lidar_ood.generate("semantickitti-ood", "single", demo / "base", demo / "modelnet", out, seed=3, jobs=2, sampling=sampling, sensor_effects=effects)
    meshes = sorted(str(p) for p in (demo / "modelnet").rglob("*.off"))[::-1]
    inserter = lidar_ood.Inserter("semantickitti-ood", "single", meshes, seed=3, sampling=sampling, sensor_effects=effects)
    for sid, points, labels in base_scans(demo / "base"):
        got = inserter.insert(points, labels, scan=f"08/{sid}")
        assert got["points"].tobytes() == (out / "sequences" / "08" / "velodyne" / f"{sid}.bin").read_bytes(), sid


# The workers' inserter: given once per worker (inherited under fork, pickled under spawn).
_WORKER = {}


def _init_worker(inserter, points, labels):
    _WORKER.update(inserter=inserter, points=points, labels=labels)


def _insert_key(key):
    out = _WORKER["inserter"].insert(_WORKER["points"], _WORKER["labels"], rng=key)
    return key, multiprocessing.current_process().pid, out["points"].tobytes(), out["labels"].tobytes()


@pytest.fixture(scope="module")
def keyed(demo):
    inserter = lidar_ood.Inserter("semantickitti-ood", "multi", demo / "modelnet", anomalous_fraction=1.0)
    _, points, labels = next(base_scans(demo / "base"))
    return inserter, points, labels


def test_the_same_key_gives_the_same_draw_and_other_keys_other_draws(keyed):
    inserter, points, labels = keyed
    keys = [0, 1, 2, 3, 2**64 - 1, np.uint64(12)]
    first = {int(k): inserter.insert(points, labels, rng=k) for k in keys}
    for k in keys:
        again = inserter.insert(points, labels, rng=k)
        assert again["points"].tobytes() == first[int(k)]["points"].tobytes()
        assert again["labels"].tobytes() == first[int(k)]["labels"].tobytes()
    assert len({v["points"].tobytes() for v in first.values()}) == len(keys)
    # Every draw has objects at anomalous_fraction 1, on the anomaly label with fresh ids.
    for v in first.values():
        assert v["objects"] or v["failures"]
        anomaly = (v["labels"] & 0xFFFF) == 2
        assert anomaly.sum() == sum(o["points"] for o in v["objects"])
        assert ((v["labels"][anomaly] >> 16) > (labels >> 16).max()).all()
    # A pickled inserter (its arguments) draws the same.
    twin = pickle.loads(pickle.dumps(inserter))
    assert twin.insert(points, labels, rng=3)["points"].tobytes() == first[3]["points"].tobytes()


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_workers_draw_what_the_parent_draws(keyed, method):
    inserter, points, labels = keyed
    assert inserter.preload() > 0
    keys = list(range(6))
    want = {k: _insert_key_here(inserter, points, labels, k) for k in keys}
    ctx = multiprocessing.get_context(method)
    with ctx.Pool(2, initializer=_init_worker, initargs=(inserter, points, labels)) as pool:
        got = pool.map(_insert_key, keys, chunksize=1)
    for key, _pid, p, l in got:
        assert (p, l) == want[key], f"{method} worker, key {key}"


def _insert_key_here(inserter, points, labels, key):
    out = inserter.insert(points, labels, rng=key)
    return out["points"].tobytes(), out["labels"].tobytes()


def test_the_input_arrays_are_not_changed(keyed):
    inserter, points, labels = keyed
    p64 = np.asfortranarray(points.astype(np.float64))
    l64 = labels.astype(np.int64)
    copies = [a.copy() for a in (points, labels, p64, l64)]
    a = inserter.insert(points, labels, rng=5)
    b = inserter.insert(p64, l64, rng=5)
    for before, after in zip(copies, (points, labels, p64, l64)):
        assert np.array_equal(before, after) and before.dtype == after.dtype
    # float64 points are rounded to float32, as a .bin stores them: the same draw.
    assert a["points"].tobytes() == b["points"].tobytes()
    assert not np.shares_memory(a["points"], points)


def test_bad_input_raises_a_value_error_naming_the_argument(keyed, demo):
    inserter, points, labels = keyed
    cases = [
        (dict(points=points[:, :3]), r"points: expected shape \(N, 4\)"),
        (dict(points=points.astype(np.int32)), "points: dtype int32"),
        (dict(points=points.tolist()), "points: expected a NumPy array"),
        (dict(labels=labels[:-1]), f"labels: {len(labels) - 1} labels for {len(points)} points"),
        (dict(labels=labels.astype(np.float32)), "labels: dtype float32"),
        (dict(labels=-labels.astype(np.int64) - 1), "labels: element 0 is -"),
        (dict(rng=None), "give scan="),
        (dict(scan="08/000000"), "scan and rng exclude each other"),
        (dict(rng=-1), r"rng: expected an integer key in \[0, 2\*\*64\)"),
        (dict(rng=1.5), "rng: expected an integer key"),
    ]
    nan = points.copy()
    nan[11, 2] = np.nan
    cases.append((dict(points=nan), "points: row 11 has a non-finite value"))
    for change, message in cases:
        args = dict(points=points, labels=labels, rng=1)
        args.update(change)
        with pytest.raises(ValueError, match=message):
            inserter.insert(**args)
    with pytest.raises(ValueError, match='scan: expected "SEQUENCE/ID"'):
        inserter.insert(points, labels, scan="000000")
    # A raycast mode needs the scan's rings: shuffled, with smeared heights, it has none.
    raycast = lidar_ood.Inserter("semantickitti-ood", "multi", demo / "modelnet", sampling="raycast", anomalous_fraction=1.0)
    order = np.random.default_rng(0).permutation(len(points))
    smeared = points[order].copy()
    smeared[:, 2] += np.random.default_rng(1).uniform(0, 0.3, len(points)).astype(np.float32)
    before = smeared.copy()
    with pytest.raises(ValueError, match="points: .*ring"):
        raycast.insert(smeared, labels[order], rng=1)
    assert np.array_equal(smeared, before)
    # The constructor's arguments.
    for kwargs, message in [
        (dict(classes=["car"]), "classes: .*excluded"),
        (dict(sampling="rays"), "sampling: "),
        (dict(sensor_effects="all"), "sensor_effects: "),
        (dict(anomalous_fraction=1.5), "anomalous_fraction"),
        (dict(modelnet=demo / "nothing"), "nothing"),
        (dict(modelnet=[str(demo / "base" / "sequences" / "08" / "velodyne" / "000000.bin")]), "not a mesh file"),
    ]:
        args = dict(manifest="semantickitti-ood", split="multi", modelnet=demo / "modelnet")
        args.update(kwargs)
        with pytest.raises(ValueError, match=message):
            lidar_ood.Inserter(**args)


def test_a_class_subset_draws_only_its_classes(demo):
    inserter = lidar_ood.Inserter("semantickitti-ood", "multi", demo / "modelnet", classes=["chair", "lamp"], anomalous_fraction=1.0)
    assert sorted(inserter.models) == ["chair", "lamp"]
    _, points, labels = next(base_scans(demo / "base"))
    classes = {o["class"] for k in range(10) for o in inserter.insert(points, labels, rng=k)["objects"]}
    assert classes and classes <= {"chair", "lamp"}


def test_the_readme_training_loop_runs_as_written(demo, monkeypatch):
    """The README's "Outlier exposure during training" snippet, with a stand-in for torch (the
    package does not depend on it)."""
    readme = (REPO / "README.md").read_text()
    code = readme.split("## Outlier exposure during training", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    torch = types.ModuleType("torch")
    torch.from_numpy = lambda a: a
    torch.utils = types.ModuleType("torch.utils")
    torch.utils.data = types.ModuleType("torch.utils.data")
    torch.utils.data.Dataset = object
    for name, module in [("torch", torch), ("torch.utils", torch.utils), ("torch.utils.data", torch.utils.data)]:
        monkeypatch.setitem(sys.modules, name, module)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    ds = namespace["OutlierExposure"](demo / "base", ["08"], demo / "modelnet", p=1.0)
    ds.epoch = 2
    points, labels = ds[1]
    again, _ = ds[1]
    assert points.shape[1] == 4 and len(points) == len(labels)
    assert np.array_equal(points, again)
    assert ((labels & 0xFFFF) == 2).any(), "p = 1: the sample has objects"


def test_threads_share_an_inserter(keyed):
    """The GIL is released during the work; threads calling one inserter get each key's draw."""
    from concurrent.futures import ThreadPoolExecutor

    inserter, points, labels = keyed
    keys = list(range(8))
    serial = [inserter.insert(points, labels, rng=k)["points"].tobytes() for k in keys]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda k: inserter.insert(points, labels, rng=k)["points"].tobytes(), keys))
    assert threaded == serial
