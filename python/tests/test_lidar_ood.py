"""lidar_ood from Python: PointMetrics against scikit-learn with the STU rules, against the CLI
on a generated dataset, and the toolkit functions."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import auc, average_precision_score, roc_curve

import lidar_ood
from conftest import cli

REPO = Path(__file__).resolve().parents[2]
BINS = [(2.5, 10), (10, 20), (20, 30), (30, 40), (40, 50)]


def stu_reference(scans, anomaly=2, protocol="stu"):
    """STU's compute_point_level_ood.py rules with scikit-learn: float32 points and scores,
    float32 ranges, labelled points within [2.5, 50] m, scans under 5 anomaly points skipped."""
    ys, ss, ds, scored = [], [], [], 0
    for points, scores, labels in scans:
        pts = np.asarray(points, np.float32)[:, :3]
        sem = np.asarray(labels).astype(np.uint32) & 0xFFFF
        dist = np.linalg.norm(pts, axis=1)
        keep = (sem != 0) & (dist >= 2.5) & (dist <= 50)
        y = (sem[keep] == anomaly).astype(np.int64)
        if protocol == "stu" and y.sum() < 5:
            continue
        scored += 1
        ys.append(y)
        ss.append(np.asarray(scores).astype(np.float32)[keep])
        ds.append(dist[keep])
    y, s, d = np.concatenate(ys), np.concatenate(ss), np.concatenate(ds)
    fpr, tpr, thr = roc_curve(y, s)
    i = int(np.argmax(tpr > 0.95))
    out = {
        "auroc": 100 * auc(fpr, tpr),
        "fpr95": 100 * fpr[i],
        "ap": 100 * average_precision_score(y, s),
        "threshold": float(thr[i]),
        "scans_scored": scored,
        "range_ap": [],
    }
    for lo, hi in BINS:
        m = (d >= lo) & ((d < hi) if hi < 50 else (d <= hi))
        out["range_ap"].append(100 * average_precision_score(y[m], s[m]) if y[m].sum() > 0 else None)
    return out


def synthetic_scans(rng, n_scans, kind, score_dtype=np.float32, label_dtype=np.uint32):
    scans = []
    for k in range(n_scans):
        n = int(rng.integers(500, 3000))
        d = rng.uniform(1.0, 56.0, n)
        az = rng.uniform(-np.pi, np.pi, n)
        el = rng.uniform(-0.4, 0.05, n)
        pts = np.stack([d * np.cos(el) * np.cos(az), d * np.cos(el) * np.sin(az), d * np.sin(el), rng.random(n)], 1)
        sem = rng.choice([0, 40, 50, 10], n, p=[0.1, 0.5, 0.3, 0.1]).astype(np.uint32)
        n_anom = [0, 3, 40, 200][k % 4]  # scans 0 and 1 fall under the 5-point rule
        idx = rng.choice(n, n_anom, replace=False)
        sem[idx] = 2
        labels = (sem | ((np.arange(n) % 3).astype(np.uint32) << 16)).astype(label_dtype)
        if kind == "random":
            s = rng.random(n)
        elif kind == "informative":
            s = np.where(sem == 2, rng.normal(0.7, 0.2, n), rng.normal(0.3, 0.2, n))
        else:  # heavily tied
            s = np.round(np.where(sem == 2, rng.normal(0.6, 0.2, n), rng.normal(0.4, 0.2, n)) * 10) / 10
        scans.append((pts.astype(np.float32 if k % 2 else np.float64), s.astype(score_dtype), labels))
    return scans


def assert_close(ours, ref):
    for key in ["auroc", "fpr95", "ap", "threshold", "scans_scored"]:
        assert ours[key] == pytest.approx(ref[key], abs=1e-9), key
    for a, b in zip([b["ap"] for b in ours["range_ap"]], ref["range_ap"]):
        assert (a is None and b is None) or a == pytest.approx(b, abs=1e-9)


@pytest.mark.parametrize("kind", ["random", "informative", "tied"])
@pytest.mark.parametrize("score_dtype", [np.float16, np.float32, np.float64])
def test_point_metrics_equal_scikit_learn_with_the_stu_rules(kind, score_dtype):
    rng = np.random.default_rng(20261215)
    scans = synthetic_scans(rng, 24, kind, score_dtype, [np.uint32, np.int32, np.int64][len(kind) % 3])
    m = lidar_ood.PointMetrics(anomaly_label=2, protocol="stu")
    for points, scores, labels in scans:
        m.update(points, scores, labels)
    ours = m.compute()
    assert m.scans == 24 and ours["scans_scored"] == 12
    assert_close(ours, stu_reference(scans))
    # all-scans keeps the small scans too.
    m = lidar_ood.PointMetrics(protocol="all-scans")
    for s in scans:
        m.update(*s)
    assert_close(m.compute(), stu_reference(scans, protocol="all-scans"))


def test_compute_can_be_called_between_updates():
    rng = np.random.default_rng(1)
    scans = synthetic_scans(rng, 8, "informative")
    m = lidar_ood.PointMetrics()
    for s in scans[:4]:
        m.update(*s)
    assert_close(m.compute(), stu_reference(scans[:4]))
    for s in scans[4:]:
        m.update(*s)
    assert_close(m.compute(), stu_reference(scans))


def test_bad_input_names_the_argument():
    m = lidar_ood.PointMetrics()
    pts = np.zeros((10, 4), np.float32)
    s = np.zeros(10, np.float32)
    lab = np.zeros(10, np.uint32)
    with pytest.raises(ValueError, match="9 scores"):
        m.update(pts, s[:9], lab)
    with pytest.raises(ValueError, match="scores: element 3 is NaN"):
        bad = s.copy()
        bad[3] = np.nan
        m.update(pts, bad, lab)
    with pytest.raises(ValueError, match="scores: expected a 1-D array"):
        m.update(pts, s.reshape(5, 2), lab)
    with pytest.raises(ValueError, match="scores: dtype int64"):
        m.update(pts, np.zeros(10, np.int64), lab)
    with pytest.raises(ValueError, match=r"points: expected shape \(N, 3\) or \(N, 4\)"):
        m.update(np.zeros((10, 2), np.float32), s, lab)
    with pytest.raises(ValueError, match="labels: dtype float32"):
        m.update(pts, s, np.zeros(10, np.float32))
    with pytest.raises(ValueError, match="points: expected a NumPy array"):
        m.update([[0, 0, 0]] * 10, s, lab)
    with pytest.raises(ValueError, match="protocol"):
        lidar_ood.PointMetrics(protocol="nope")


def test_point_metrics_equal_the_cli_on_a_generated_dataset(demo, tmp_path):
    ds = demo / "semantickitti-ood-multi"
    pred = demo / "predictions" / "multi" / "height"
    js = tmp_path / "score.json"
    subprocess.run([cli(), "score", "--dataset", str(ds), "--predictions", str(pred), "--json", str(js)], check=True, capture_output=True)
    want = json.loads(js.read_text())["methods"][0]
    m = lidar_ood.PointMetrics(anomaly_label=2)
    for f in sorted((ds / "sequences" / "08" / "velodyne").glob("*.bin")):
        points = lidar_ood.read_scan(f)
        labels = lidar_ood.read_labels(ds / "sequences" / "08" / "labels" / f"{f.stem}.label")
        scores = np.fromfile(pred / "sequences" / "08" / "scores" / f"{f.stem}.bin", dtype="<f4")
        m.update(points, scores, labels)
    got = m.compute()
    for key in ["auroc", "fpr95", "ap", "threshold", "positives", "negatives", "scans_scored", "range_ap"]:
        assert got[key] == want[key], key
    # score() is the CLI's --json.
    r = lidar_ood.score(ds, pred)
    assert r["methods"][0]["ap"] == want["ap"]
    with pytest.raises(ValueError, match="predictions folder does not exist"):
        lidar_ood.score(ds, tmp_path / "nothing")


def test_generate_verify_and_label_io(demo, tmp_path):
    out = tmp_path / "ood"
    summary = lidar_ood.generate("semantickitti-ood", "single", demo / "base", demo / "modelnet", out, seed=3, jobs=1)
    assert summary["scans"] == 12 and summary["finalized"]
    report = lidar_ood.verify(out, base=demo / "base", modelnet=demo / "modelnet", sample=2)
    assert report["problems"] == [] and report["regenerated"] == 2
    # A refused run raises with the CLI's message.
    with pytest.raises(ValueError, match="nothing was touched"):
        lidar_ood.generate("semantickitti-ood", "multi", demo / "base", demo / "modelnet", out, seed=4)
    # The raycast mode, recorded in the dataset and regenerated by verify.
    rc = tmp_path / "ood-raycast"
    summary = lidar_ood.generate("semantickitti-ood", "single", demo / "base", demo / "modelnet", rc, seed=3, jobs=1, sampling="raycast")
    assert summary["objects"] > 0
    assert json.loads((rc / "dataset.json").read_text())["identity"]["sampling"] == "raycast"
    report = lidar_ood.verify(rc, base=demo / "base", modelnet=demo / "modelnet", sample=2)
    assert report["problems"] == [] and report["regenerated"] == 2
    with pytest.raises(ValueError, match="expected range-image, raycast or raycast-moving"):
        lidar_ood.generate("semantickitti-ood", "single", demo / "base", demo / "modelnet", tmp_path / "x", sampling="rays")
    lab = lidar_ood.read_labels(out / "sequences" / "08" / "labels" / "000000.label")
    assert lab.dtype == np.uint32
    lidar_ood.write_labels(tmp_path / "copy.label", lab)
    assert np.array_equal(lidar_ood.read_labels(tmp_path / "copy.label"), lab)
    pts = lidar_ood.read_scan(out / "sequences" / "08" / "velodyne" / "000000.bin")
    assert pts.shape == (len(lab), 4) and pts.dtype == np.float32
    with pytest.raises(OSError, match="missing.bin"):
        lidar_ood.read_scan(tmp_path / "missing.bin")


def test_the_readme_snippet_runs_as_written(capsys):
    readme = (REPO / "README.md").read_text()
    code = readme.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "'auroc'" in out and "'range_ap'" in out
