#!/usr/bin/env python3
"""Fundamental-matrix peers next to `episervo fit`, on the same correspondences, in one run.

Peers: OpenCV findFundamentalMat (FM_RANSAC, USAC_DEFAULT, USAC_MAGSAC), PoseLib
`estimate_fundamental` and pycolmap `estimate_fundamental_matrix`, each single-threaded, each at
its library defaults except the inlier threshold (1 px) and the seed. episervo runs as a
subprocess (`fit --json --repeat N --seed S`) with RAYON_NUM_THREADS=1; its time is the
in-process `timings_ms.total_ms` (fastest of N), the peers' the fastest of N calls.

Two kinds of case:
- `--cases DIR`: the synthetic cases of `cargo run --release --example export_synthetic -- DIR`
  (general 3-D motion, 0.5 px noise, 100/1000/5000 points x 10/30/50 % outliers, known K, R, t).
  Accuracy: inlier recall and precision (of the method's own mask), the mean Sampson distance of
  the true inliers to the estimate over that to the true F, the epipole error as the larger of
  the two angles between K^-1 e directions (true and estimated, sign ignored).
- `--real LEFT RIGHT --disparity PFM`: a rectified real pair (the bundled motorcycle pair) with
  OpenCV ORB matches (2000 features, BF Hamming knn, ratio 0.8, as opencv_orb.py). Accuracy:
  the mean Sampson distance of the disparity map's ground-truth correspondences (every 2nd pixel,
  as `groundtruth::mean_sampson_of_disparity`) and the epipole error as the larger of the two
  angles between the pixel-homogeneous epipoles and the true (1, 0, 0).

Per case: time median over seeds (or scene seeds), accuracy median (and max) over them.

Needs: opencv-python-headless, numpy, poselib, pycolmap (pip).
Usage: scripts/peers/fundamental.py [--cases DIR] [--real LEFT RIGHT --disparity PFM]
       [--episervo BIN] [--repeats N] [--seeds N] [--out-json FILE]
"""
import argparse
import glob
import json
import os
import subprocess
import tempfile
import time

import cv2
import numpy as np

try:
    import poselib
except ImportError:  # reported as a missing row
    poselib = None
try:
    import pycolmap
except ImportError:
    pycolmap = None

THRESHOLD = 1.0


def sampson(F, c, d):
    xc = np.hstack([c, np.ones((len(c), 1))])
    xd = np.hstack([d, np.ones((len(d), 1))])
    l = xc @ F.T          # F x_c
    m = xd @ F            # F^T x_d
    e = np.sum(xd * l, axis=1)
    g = l[:, 0] ** 2 + l[:, 1] ** 2 + m[:, 0] ** 2 + m[:, 1] ** 2
    return np.abs(e) / np.sqrt(np.maximum(g, 1e-300))


def null_vector(M):
    _, _, vt = np.linalg.svd(M)
    return vt[-1]


def angle_deg(T, a, b):
    da, db = T @ a, T @ b
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(da, db)), abs(da @ db)))


def epipole_error(F, T, ec, ed):
    return max(angle_deg(T, null_vector(F), ec), angle_deg(T, null_vector(F.T), ed))


# --- the estimators: each returns (F, inlier mask) or (None, None) ---

def opencv(method):
    def run(c, d, seed):
        cv2.setRNGSeed(seed)
        F, mask = cv2.findFundamentalMat(c, d, method, THRESHOLD, 0.999)
        if F is None or F.shape != (3, 3):
            return None, None
        return F, mask.ravel().astype(bool)
    return run


def run_poselib(c, d, seed):
    F, info = poselib.estimate_fundamental(
        c, d, {"max_epipolar_error": THRESHOLD, "seed": seed}, {})
    return F, np.array(info["inliers"], dtype=bool)


def run_pycolmap(c, d, seed):
    opt = pycolmap.RANSACOptions()
    opt.max_error = THRESHOLD
    opt.random_seed = seed
    opt.num_threads = 1
    out = pycolmap.estimate_fundamental_matrix(c, d, opt)
    if out is None:
        return None, None
    return np.array(out["F"]), np.array(out["inlier_mask"], dtype=bool).ravel()


def peers():
    out = [("OpenCV FM_RANSAC", opencv(cv2.FM_RANSAC)),
           ("OpenCV USAC_DEFAULT", opencv(cv2.USAC_DEFAULT)),
           ("OpenCV USAC_MAGSAC", opencv(cv2.USAC_MAGSAC))]
    if poselib is not None:
        out.append((f"PoseLib {poselib.__version__}", run_poselib))
    if pycolmap is not None:
        out.append((f"pycolmap {pycolmap.__version__}", run_pycolmap))
    return out


def timed(run, c, d, seed, repeats):
    best, result = float("inf"), (None, None)
    for _ in range(repeats):
        t = time.perf_counter()
        result = run(c, d, seed)
        best = min(best, (time.perf_counter() - t) * 1e3)
    return best, result


def run_episervo(binary, path, seed, repeats):
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    p = subprocess.run([binary, "fit", path, "--json", "--repeat", str(repeats),
                        "--seed", str(seed)], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        return float("nan"), (None, None)
    out = json.loads(p.stdout)
    F = np.array(out["F"], dtype=np.float64)
    return out["timings_ms"]["total_ms"], (F, np.array(out["inliers"], dtype=bool))


# --- synthetic cases ---

def load_case(path):
    doc = json.load(open(path))
    return {
        "c": np.array(doc["current"], dtype=np.float64),
        "d": np.array(doc["desired"], dtype=np.float64),
        "is_inlier": np.array(doc["is_inlier"], dtype=bool),
        "F": np.array(doc["F_true"], dtype=np.float64),
        "Kinv": np.linalg.inv(np.array(doc["K"], dtype=np.float64)),
        "ec": np.array(doc["epipole_current"]),
        "ed": np.array(doc["epipole_desired"]),
    }


def synthetic_accuracy(case, F, mask):
    c, d, truth = case["c"], case["d"], case["is_inlier"]
    tp = np.sum(mask & truth)
    recall = tp / max(np.sum(truth), 1)
    precision = tp / max(np.sum(mask), 1)
    ratio = sampson(F, c[truth], d[truth]).mean() / sampson(case["F"], c[truth], d[truth]).mean()
    return recall, precision, ratio, epipole_error(F, case["Kinv"], case["ec"], case["ed"])


def synthetic(args, rows):
    print(f"\nSynthetic cases from {args.cases}: threshold {THRESHOLD} px; time: fastest of "
          f"{args.repeats}, median over scene seeds; recall, precision, Sampson ratio: mean; "
          f"epipole error: median / max over scene seeds")
    print("| case | method | time ms | recall | precision | Sampson ratio | epipole err deg median / max |")
    print("|---|---|---:|---:|---:|---:|---:|")
    groups = {}
    for path in glob.glob(os.path.join(args.cases, "general_*_s*.json")):
        _, n, out, _ = os.path.basename(path)[:-len(".json")].split("_")
        groups.setdefault((int(n), int(out)), []).append(path)
    for (n, out) in sorted(groups):
        results = {}
        for path in sorted(groups[(n, out)]):
            case = load_case(path)
            for name, run in peers():
                ms, (F, mask) = timed(run, case["c"], case["d"], 0, args.repeats)
                acc = None if F is None else synthetic_accuracy(case, F, mask)
                results.setdefault(name, []).append((ms, acc))
            ms, (F, mask) = run_episervo(args.episervo, path, 0, args.repeats)
            acc = None if F is None else synthetic_accuracy(case, F, mask)
            results.setdefault("episervo 1 thread", []).append((ms, acc))
        for method, runs in results.items():
            ms = float(np.median([r[0] for r in runs]))
            accs = np.array([r[1] for r in runs if r[1] is not None])
            failed = len(runs) - len(accs)
            note = f" ({failed} failed)" if failed else ""
            if not len(accs):
                print(f"| {n}_{out} | {method} | {ms:.3f} | failed | | | |")
                continue
            row = {"case": f"{n}_{out}", "method": method, "time_ms": ms,
                   "recall": accs[:, 0].mean(), "precision": accs[:, 1].mean(),
                   "sampson_ratio": accs[:, 2].mean(),
                   "epipole_deg_median": float(np.median(accs[:, 3])),
                   "epipole_deg_max": float(accs[:, 3].max()), "failed": failed}
            rows.append(row)
            print(f"| {n}_{out} | {method}{note} | {ms:.3f} | {row['recall']:.3f} | "
                  f"{row['precision']:.4f} | {row['sampson_ratio']:.4f} | "
                  f"{row['epipole_deg_median']:.3f} / {row['epipole_deg_max']:.3f} |", flush=True)


# --- the real pair ---

def load_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w))


def orb_matches(left, right):
    orb = cv2.ORB_create(nfeatures=2000)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    kc, dc = orb.detectAndCompute(left, None)
    kd, dd = orb.detectAndCompute(right, None)
    knn = matcher.knnMatch(dc, dd, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    c = np.array([kc[m.queryIdx].pt for m in good], dtype=np.float64)
    d = np.array([kd[m.trainIdx].pt for m in good], dtype=np.float64)
    return c, d


def real(args, rows):
    left = cv2.imread(args.real[0], cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(args.real[1], cv2.IMREAD_GRAYSCALE)
    c, d = orb_matches(left, right)
    disp = load_pfm(args.disparity)
    ys, xs = np.mgrid[0:disp.shape[0]:2, 0:disp.shape[1]:2]
    dv = disp[ys, xs]
    known = np.isfinite(dv)
    gt_c = np.stack([xs[known], ys[known]], axis=1).astype(np.float64)
    gt_d = np.stack([xs[known] - dv[known], ys[known]], axis=1).astype(np.float64)
    e_true = np.array([1.0, 0.0, 0.0])
    path = os.path.join(tempfile.mkdtemp(), "real_orb.json")
    json.dump({"current": c.tolist(), "desired": d.tolist()}, open(path, "w"))
    print(f"\nReal pair {args.real[0]} / {args.real[1]}: {len(c)} OpenCV ORB matches "
          f"(written to {path}); threshold {THRESHOLD} px; seeds 0..{args.seeds - 1}; time: fastest "
          f"of {args.repeats}, median over seeds; accuracy: median (max) over seeds")
    print("| method | time ms | inliers | GT Sampson px | epipole err deg |")
    print("|---|---:|---:|---:|---:|")
    methods = peers() + [("episervo 1 thread", None)]
    for name, run in methods:
        runs = []
        for seed in range(args.seeds):
            if run is None:
                ms, (F, mask) = run_episervo(args.episervo, path, seed, args.repeats)
            else:
                ms, (F, mask) = timed(run, c, d, seed, args.repeats)
            if F is None:
                runs.append((ms, None))
                continue
            gt = float(sampson(F, gt_c, gt_d).mean())
            err = float(epipole_error(F, np.eye(3), e_true, e_true))
            runs.append((ms, (int(mask.sum()), gt, err)))
        accs = np.array([r[1] for r in runs if r[1] is not None])
        ms = float(np.median([r[0] for r in runs]))
        if not len(accs):
            print(f"| {name} | {ms:.3f} | failed | | |")
            continue
        row = {"case": "real", "method": name, "time_ms": ms,
               "inliers": float(np.median(accs[:, 0])),
               "gt_sampson_px": float(np.median(accs[:, 1])),
               "gt_sampson_px_max": float(accs[:, 1].max()),
               "epipole_deg": float(np.median(accs[:, 2])),
               "epipole_deg_max": float(accs[:, 2].max())}
        rows.append(row)
        print(f"| {name} | {ms:.3f} | {row['inliers']:.0f} | {row['gt_sampson_px']:.4f} "
              f"({row['gt_sampson_px_max']:.4f}) | {row['epipole_deg']:.3f} "
              f"({row['epipole_deg_max']:.3f}) |", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases")
    ap.add_argument("--real", nargs=2)
    ap.add_argument("--disparity")
    ap.add_argument("--episervo", default=os.path.join(
        os.environ.get("CARGO_TARGET_DIR", "target"), "release", "episervo"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out-json")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"OpenCV {cv2.__version__}; PoseLib {getattr(poselib, '__version__', 'missing')}; "
          f"pycolmap {getattr(pycolmap, '__version__', 'missing')}; one thread each")
    rows = []
    if args.real:
        real(args, rows)
    if args.cases:
        synthetic(args, rows)
    if args.out_json:
        json.dump(rows, open(args.out_json, "w"), indent=1)


if __name__ == "__main__":
    main()
