"""PointMetrics against STU's own PointOODMetricsCalculator on the same synthetic arrays.

    python python/benchmarks/point_metrics_vs_stu.py --stu PATH/TO/compute_point_level_ood.py \
        [--scans 4071] [--points 12000]

STU's file (kumuji/stu_dataset) is imported from where it is, not copied; its unused imports
(tqdm, utils.common) are satisfied with empty stand-ins. Each side runs in its own process,
which reports the time spent in update() and compute() (not in making the arrays) and its
peak RSS; the two results are compared.
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def stream(scans, points, seed=0):
    """A validation loop's arrays: float32 xyz, float32 scores, uint32 labels (anomaly 2)."""
    rng = np.random.default_rng(seed)
    for k in range(scans):
        d = rng.uniform(1.0, 60.0, points)
        az = rng.uniform(-np.pi, np.pi, points)
        el = rng.uniform(-0.4, 0.05, points)
        xyz = np.stack([d * np.cos(el) * np.cos(az), d * np.cos(el) * np.sin(az), d * np.sin(el)], 1).astype(np.float32)
        sem = rng.choice(np.array([0, 40, 50, 10], np.uint32), points, p=[0.1, 0.5, 0.3, 0.1])
        if k % 10 < 4:  # 40 % of scans carry an anomaly, as the single split
            sem[: points // 100] = 2
        scores = np.where(sem == 2, rng.normal(0.7, 0.2, points), rng.normal(0.3, 0.2, points)).astype(np.float32)
        yield xyz, scores, sem


def timed_loop(m, update, compute, args):
    """Feed the stream; time only the metric calls (making the arrays is not counted)."""
    spent = 0.0
    for xyz, s, lab in stream(args.scans, args.points):
        t = time.perf_counter()
        update(xyz, s, lab)
        spent += time.perf_counter() - t
    t = time.perf_counter()
    r = compute()
    return r, spent + time.perf_counter() - t


def run_side(side, args):
    if side == "ours":
        import lidar_ood

        m = lidar_ood.PointMetrics(anomaly_label=2)
        r, seconds = timed_loop(m, m.update, m.compute, args)
        out = {"AUROC": r["auroc"], "FPR95": r["fpr95"], "AP": r["ap"]}
    else:
        stubs = Path(tempfile.mkdtemp())
        (stubs / "utils").mkdir()
        (stubs / "utils" / "__init__.py").write_text("")
        (stubs / "utils" / "common.py").write_text("convert_to_builtin_types = load_labels = load_point_cloud = None\n")
        (stubs / "tqdm.py").write_text("tqdm = None\n")
        sys.path[:0] = [str(stubs), str(Path(args.stu).parent)]
        from compute_point_level_ood import PointOODMetricsCalculator

        m = PointOODMetricsCalculator()
        r, seconds = timed_loop(m, m.update, m.compute_metrics, args)
        out = {k: float(r[k]) for k in ("AUROC", "FPR95", "AP")}
    out["seconds"] = seconds
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--stu", required=True, help="path to STU's compute_point_level_ood.py")
    p.add_argument("--scans", type=int, default=4071)
    p.add_argument("--points", type=int, default=12000)
    p.add_argument("--side", choices=["ours", "stu"])
    args = p.parse_args()
    if args.side:
        return run_side(args.side, args)
    base = [sys.executable, __file__, "--stu", args.stu, "--scans", str(args.scans), "--points", str(args.points)]
    res = {s: json.loads(subprocess.run(base + ["--side", s], check=True, capture_output=True, text=True).stdout) for s in ("stu", "ours")}
    n = args.scans * args.points
    print(f"{args.scans} updates of {args.points} points ({n / 1e6:.1f} M points)")
    print("| | STU PointOODMetricsCalculator | lidar_ood.PointMetrics | ratio |\n|---|---|---|---|")
    for key, unit in (("seconds", "s"), ("peak_rss_mb", "MB")):
        a, b = res["stu"][key], res["ours"][key]
        print(f"| {key.replace('_', ' ')} | {a:.1f} {unit} | {b:.1f} {unit} | {a / b:.1f}x |")
    worst = max(abs(res["stu"][k] - res["ours"][k]) for k in ("AUROC", "FPR95", "AP"))
    print(f"\nlargest difference over AUROC / FPR95 / AP: {worst:.2e} percentage points")


if __name__ == "__main__":
    main()
