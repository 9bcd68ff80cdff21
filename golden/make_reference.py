"""Reference values for `lidar-ood score`, computed with scikit-learn and the STU conventions.

Run once (python3 golden/make_reference.py) to rewrite golden/score_cases.json (the inputs)
and golden/score_reference.json (the expected metrics); tests/score.rs rebuilds each case as a
dataset + predictions folder, runs the binary and compares every number to 1e-9.

Conventions reproduced (PROTOCOL.md section 8, STU compute_point_level_ood.py and
compute_object_level_ood.py): float32 points and float32 scores (np.loadtxt(...).astype
(np.float32)), range ||xyz|| in float32, points with label 0 or outside [2.5, 50] m ignored, a
scan skipped under the `stu` protocol when fewer than 5 anomaly points remain.
"""
import json, os, tomllib
import numpy as np
from sklearn.metrics import auc, average_precision_score, roc_curve

HERE = os.path.dirname(os.path.abspath(__file__))
BINS = [(2.5, 10), (10, 20), (20, 30), (30, 40), (40, 50)]
ANOMALY = 2


def make_case(rng, n_scans, n_points, quantize=None, constant=None, with_objects=False, with_semantics=False):
    scans = []
    for k in range(n_scans):
        d = rng.uniform(1.0, 56.0, n_points)
        d[:4] = [2.5, 50.0, 2.4999, 50.001]  # exact boundaries
        az = rng.uniform(-np.pi, np.pi, n_points)
        el = rng.uniform(-0.4, 0.05, n_points)
        pts = np.stack([d * np.cos(el) * np.cos(az), d * np.cos(el) * np.sin(az), d * np.sin(el)], 1).astype(np.float32)
        sem = rng.choice([0, 40, 50, 10], n_points, p=[0.1, 0.5, 0.3, 0.1]).astype(np.uint32)
        inst = np.zeros(n_points, np.uint32)
        n_anom = [0, 3, 40, 120][k % 4]  # scan 1 has too few anomaly points for the stu protocol
        idx = rng.choice(n_points, n_anom, replace=False)
        sem[idx] = ANOMALY
        inst[idx] = 1 + (np.arange(n_anom) % 2)  # two anomaly instances per scan
        s = np.where(sem == ANOMALY, rng.normal(0.6, 0.2, n_points), rng.normal(0.3, 0.2, n_points))
        if quantize:
            s = np.round(s / quantize) * quantize
        if constant is not None:
            s = np.full(n_points, constant)
        lines = [f"{v:.6f}" for v in s]
        scan = {"id": f"{k:06d}", "points": pts.astype(float).tolist(), "labels": ((inst << 16) | sem).astype(int).tolist(), "scores": lines}
        if with_objects:
            thr = np.array([float(t) for t in lines]) > 0.5
            pi = np.where(thr, 1 + (np.arange(n_points) % 3 == 0), 0).astype(np.uint32)
            pi[idx[: len(idx) // 2]] = 7  # part of the anomaly as one predicted instance
            psem = np.where(thr | (pi == 7), 1, 0).astype(np.uint32)
            scan["instances"] = ((pi << 16) | psem).astype(int).tolist()
        if with_semantics:
            flip = rng.random(n_points) < 0.2
            # Flips include the unlabelled class 0 and the anomaly label (both learning class 0).
            pred = np.where(flip, rng.choice([40, 50, 10, 48, 0, ANOMALY], n_points), sem).astype(np.uint32)
            scan["semantic"] = pred.astype(int).tolist()
        scans.append(scan)
    return scans


def point_metrics(y, s):
    fpr, tpr, thr = roc_curve(y, s)
    i = int(np.argmax(tpr > 0.95))
    return {"auroc": 100 * auc(fpr, tpr), "fpr95": 100 * fpr[i], "ap": 100 * average_precision_score(y, s), "threshold": float(thr[i])}


def uq_scan(gt_anom, gt_inst, pr_anom, pr_inst, acc, min_points=5):
    g = np.where(gt_anom, gt_inst.astype(np.int64) + 1, 0)
    p = np.where(pr_anom, pr_inst.astype(np.int64) + 1, 0)
    ug, cg = np.unique(g[g > 0], return_counts=True)
    up, cp = np.unique(p[p > 0], return_counts=True)
    both = (g > 0) & (p > 0)
    combos, inter = np.unique(g[both] * 2**32 + p[both], return_counts=True)
    mg, mp = set(), set()
    for c, i in zip(combos, inter):
        gi, pi = c // 2**32, c % 2**32
        iou = i / (cg[list(ug).index(gi)] + cp[list(up).index(pi)] - i)
        if iou > 0.5:
            acc["tp"] += 1; acc["iou"] += iou; mg.add(gi); mp.add(pi)
    acc["fn"] += sum(1 for u, c in zip(ug, cg) if c >= min_points and u not in mg)
    acc["fp"] += sum(1 for u, c in zip(up, cp) if c >= min_points and u not in mp)


def reference(case, protocol, labels_toml):
    ys, ss, ds, used = [], [], [], 0
    acc = {"tp": 0, "fp": 0, "fn": 0, "iou": 0.0}
    table = tomllib.load(open(labels_toml, "rb"))
    lmap = {l["id"]: l["learning"] for l in table["label"]}
    nl = len(table["learning_classes"])
    conf = np.zeros((nl, nl), np.int64)
    for scan in case:
        pts = np.array(scan["points"], np.float32)
        lab = np.array(scan["labels"], np.uint32)
        sem, inst = lab & 0xFFFF, lab >> 16
        dist = np.linalg.norm(pts, axis=1)
        keep = (sem != 0) & (dist >= 2.5) & (dist <= 50)
        if "semantic" in scan:
            pred = np.array(scan["semantic"], np.uint32) & 0xFFFF
            for a, b in zip(pred, sem):
                conf[lmap.get(int(a), 0), lmap.get(int(b), 0)] += 1
        y = (sem[keep] == ANOMALY).astype(np.int64)
        if protocol == "stu" and y.sum() < 5:
            continue
        s = np.array([float(t) for t in scan["scores"]]).astype(np.float32)
        ys.append(y); ss.append(s[keep]); ds.append(dist[keep]); used += 1
        if "instances" in scan:
            pl = np.array(scan["instances"], np.uint32)
            uq_scan(sem[keep] == ANOMALY, inst[keep], (pl & 0xFFFF)[keep] == 1, (pl >> 16)[keep], acc)
    y, s, d = np.concatenate(ys), np.concatenate(ss), np.concatenate(ds)
    out = point_metrics(y, s)
    out["scans_scored"] = used
    out["range_ap"] = []
    for lo, hi in BINS:
        m = (d >= lo) & ((d < hi) if hi < 50 else (d <= hi))
        out["range_ap"].append(100 * average_precision_score(y[m], s[m]) if y[m].sum() > 0 else None)
    if "instances" in case[0]:
        tp, fp, fn = acc["tp"], acc["fp"], acc["fn"]
        sq = acc["iou"] / max(tp, 1e-15)
        rq = tp / max(tp + 0.5 * fp + 0.5 * fn, 1e-15)
        rec = tp / max(tp + fn, 1e-15)
        out["object"] = {"tp": tp, "fp": fp, "fn": fn, "sq": 100 * sq, "rq": 100 * rq, "pq": 100 * sq * rq, "recall_q": 100 * rec, "uq": 100 * sq * rec}
    if "semantic" in case[0]:
        # semantic-kitti-api iouEval.getStats: conf[pred, gt], only the ignored gt column zeroed.
        c = conf.copy(); c[:, 0] = 0
        tp = np.diag(c).astype(float); fp = c.sum(1) - tp; fn = c.sum(0) - tp
        iou = tp / (tp + fp + fn + 1e-15)
        out["miou"] = 100 * iou[1:].mean()
    return out


def main():
    rng = np.random.default_rng(20261212)
    cases = {
        "continuous": make_case(rng, 4, 1500, with_objects=True),
        "ties": make_case(rng, 4, 1500, quantize=0.1, with_semantics=True),
        "equal": make_case(rng, 4, 600, constant=0.5),
    }
    labels = os.path.join(HERE, "..", "manifests", "labels-semantickitti.toml")
    ref = {}
    for name, case in cases.items():
        for protocol in ["stu", "all-scans"]:
            ref[f"{name}/{protocol}"] = reference(case, protocol, labels)
    json.dump(cases, open(os.path.join(HERE, "score_cases.json"), "w"))
    json.dump(ref, open(os.path.join(HERE, "score_reference.json"), "w"), indent=1)
    print(json.dumps({k: {m: v[m] for m in ("auroc", "fpr95", "ap")} for k, v in ref.items()}, indent=1))


if __name__ == "__main__":
    main()
