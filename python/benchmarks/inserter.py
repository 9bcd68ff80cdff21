"""lidar_ood.Inserter against `lidar-ood generate`, per KITTI-size scan, and a loader's throughput.

    python python/benchmarks/inserter.py [--real ../shared/data/real] [--scans 20] [--repeats 3]

The base is the two labelled real SemanticKITTI scans in `--real`, cycled to `--scans` scans
(symlinks, ids 000000...); the meshes are the real ModelNet sample there, with the manifest
limited to its 7 classes and every scan anomalous. Per mode:

- generate: `lidar-ood generate --jobs 1` over the scans (a fresh output folder each run;
  process start, mesh parsing, reading and writing included), wall time / scans, min over runs;
- insert: `Inserter.insert(points, labels, scan=...)` over the same scans (the same draws),
  after one warm pass, arrays already in memory, min over runs;
- loader: scans per second of a `multiprocessing` pool (fork, inserter preloaded) whose
  workers read a scan and its labels and insert with `rng=` a key, for 1 and 2 workers.
"""

import argparse
import multiprocessing
import os
import subprocess
import tempfile
import time
from pathlib import Path

import lidar_ood

REPO = Path(__file__).resolve().parents[2]
KEEP = ["bathtub", "bed", "chair", "stool", "flower_pot", "lamp", "toilet"]
MODES = ["range-image", "raycast", "raycast-moving"]


def manifest_for_the_sample(dir):
    """SemanticKITTI-OoD with the 7 classes of the real ModelNet sample, every scan anomalous."""
    classes = (REPO / "manifests" / "modelnet40-classes.toml").read_text()
    blocks = classes.split("[[class]]")
    kept = [blocks[0]] + ["[[class]]" + b for b in blocks[1:] if any(f'name = "{c}"' in b for c in KEEP)]
    (dir / "classes7.toml").write_text("".join(kept))
    head, rho = (REPO / "reflectivity.toml").read_text().split("[rho]", 1)
    rho = [l for l in rho.splitlines() if any(l.startswith(f"{c} ") for c in KEEP)]
    (dir / "refl7.toml").write_text(head + "[rho]\n" + "\n".join(rho) + "\n")
    m = (REPO / "manifests" / "semantickitti-ood.toml").read_text()
    m = m.replace("\n[base]", '\nclass_table = "classes7.toml"\nreflectivity = "refl7.toml"\n\n[base]')
    m = m.replace("anomalous_fraction = 0.4", "anomalous_fraction = 1.0").replace("anomalous_fraction = 0.6", "anomalous_fraction = 1.0")
    p = dir / "real-semantickitti-ood.toml"
    p.write_text(m)
    return p


def cycled_base(real, dir, scans):
    src = real / "semantickitti" / "sequences" / "00"
    ids = sorted(f.stem for f in (src / "labels").glob("*.label"))
    for sub in ["velodyne", "labels"]:
        (dir / "sequences" / "00" / sub).mkdir(parents=True)
    for k in range(scans):
        sid = ids[k % len(ids)]
        (dir / "sequences" / "00" / "velodyne" / f"{k:06d}.bin").symlink_to(src / "velodyne" / f"{sid}.bin")
        (dir / "sequences" / "00" / "labels" / f"{k:06d}.label").symlink_to(src / "labels" / f"{sid}.label")
    return dir


_W = {}


def _init(inserter, base):
    _W.update(inserter=inserter, base=base)


def _load_and_insert(key):
    base, n = _W["base"]
    sid = f"{key % n:06d}"
    points = lidar_ood.read_scan(base / "velodyne" / f"{sid}.bin")
    labels = lidar_ood.read_labels(base / "labels" / f"{sid}.label")
    return len(_W["inserter"].insert(points, labels, rng=key)["points"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--real", type=Path, default=REPO.parent / "shared" / "data" / "real")
    ap.add_argument("--scans", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bin", default=os.environ.get("LIDAR_OOD_BIN", str(REPO / "target" / "release" / "lidar-ood")))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    manifest = manifest_for_the_sample(tmp)
    base = cycled_base(args.real, tmp / "base", args.scans)
    modelnet = args.real / "modelnet"
    folder = base / "sequences" / "00"
    scans = [
        (f"{k:06d}", lidar_ood.read_scan(folder / "velodyne" / f"{k:06d}.bin"), lidar_ood.read_labels(folder / "labels" / f"{k:06d}.label"))
        for k in range(args.scans)
    ]
    print(f"{args.scans} scans of {len(scans[0][1])} points (the two real KITTI scans, cycled), one thread")
    print(f"{'mode':16} {'generate ms/scan':>17} {'insert ms/call':>15} {'ratio':>6}   loader scans/s (1 worker, 2 workers)")
    for mode in MODES:
        gen = []
        for r in range(args.repeats):
            out = tmp / f"out-{mode}-{r}"
            cmd = [args.bin, "generate", "--manifest", str(manifest), "--split", "multi", "--base", str(base), "--modelnet", str(modelnet), "--out", str(out), "--sequences", "00", "--jobs", "1", "--sampling", mode]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            gen.append((time.perf_counter() - t0) / args.scans)
        inserter = lidar_ood.Inserter(str(manifest), "multi", modelnet, sampling=mode)
        for sid, points, labels in scans:  # warm: meshes parsed, ray structures built
            inserter.insert(points, labels, scan=f"00/{sid}")
        ins = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for sid, points, labels in scans:
                inserter.insert(points, labels, scan=f"00/{sid}")
            ins.append((time.perf_counter() - t0) / args.scans)
        inserter.preload()
        rates = []
        for workers in [1, 2]:
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(workers, initializer=_init, initargs=(inserter, (folder, args.scans))) as pool:
                pool.map(_load_and_insert, range(workers), chunksize=1)  # workers started
                best = 0.0
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    pool.map(_load_and_insert, range(2 * args.scans), chunksize=1)
                    best = max(best, 2 * args.scans / (time.perf_counter() - t0))
            rates.append(best)
        g, i = min(gen) * 1e3, min(ins) * 1e3
        print(f"{mode:16} {g:17.1f} {i:15.1f} {i / g:6.2f}   {rates[0]:.1f}, {rates[1]:.1f}")


if __name__ == "__main__":
    main()
