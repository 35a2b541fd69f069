#!/usr/bin/env python3
"""Essential-matrix peer next to episervo, on the same correspondences, in one run.

Peer: OpenCV undistortPoints + findEssentialMat (USAC_MAGSAC, 1 px, confidence 0.999) +
recoverPose, single-threaded (cv2.setNumThreads(1)). OpenCV gets the undistorted normalised
points with K = I and the threshold divided by the mean focal length, as its own pixel
overload does. episervo runs `examples/essential_cases` (geometry::estimate_essential, raw pixels
and the calibration file, RAYON_NUM_THREADS=1); its time is in-process, the fastest of N, as
OpenCV's is the fastest of N calls.

Two kinds of case:
- `--euroc FRAME1 FRAME2 CAMERA.yaml`: the EuRoC MH_01 pair. The matches are episervo's own
  (`episervo match --json --backend cpu`, deterministic), so both methods see the very same
  correspondences; `episervo estimate --model essential --camera` on the images is checked to
  reproduce episervo's figure for seed 0. Ground truth (data/README.md): rotation angle
  2.7021 deg and unit t = +-(0.2422, -0.2330, 0.9418) for points1 = frame 1 = current,
  X2 = R X1 + t. Translation error: the angle between the directions, sign folded (the
  README gives t up to sign). Rotation error: only the angle of the true R is known, so it is
  |angle(R) - 2.7021 deg|, a lower bound of the angle of R_true^T R. Also printed: the
  translation error against R t_gt, the direction the ground truth would give if the
  derivation's T_C1_C2 (kornia-rs derive_mh01_gt.py) had been taken as X1 = R' X2 + t'
  without inverting it.
- `--cases DIR`: the synthetic cases of `cargo run --release --example export_synthetic -- DIR`
  (general motion, 0.5 px noise, 100/1000/5000 points x 10/30/50 % outliers, K, R, t known).

Per case: time median over seeds (and scene seeds), errors median and max.

Needs: opencv-python-headless, numpy.
Usage: scripts/peers/essential.py [--euroc F1 F2 CAM] [--cases DIR] [--episervo BIN]
       [--cases-bin BIN] [--repeats N] [--seeds N] [--out-json FILE]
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

THRESHOLD = 1.0
CONFIDENCE = 0.999

# EuRoC MH_01 cam0, frames 1403636633263555584 -> 1403636634263555584: the relative pose
# X2 = R X1 + t derived from the dataset's ground-truth trajectory and the cam0 extrinsics
# (kornia-rs kornia-py/scripts/derive_mh01_gt.py; data/README.md gives its angle 2.7021 deg and
# the unit t). R is given as a rotation vector (axis * angle, radians).
EUROC_T = np.array([0.2422, -0.2330, 0.9418])
EUROC_ANGLE_DEG = 2.7021


def rotation_angle_deg(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def rot_err_deg(R, R_true):
    return rotation_angle_deg(R_true.T @ R)


def dir_err_deg(t, t_true, folded=False):
    a, b = t / np.linalg.norm(t), t_true / np.linalg.norm(t_true)
    cos = abs(a @ b) if folded else a @ b
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def read_camera(path):
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    D = np.zeros(5) if D is None else D.ravel()
    return K, D


def opencv_essential(c, d, K, D, seed):
    """(R, t, inlier mask) or None."""
    cv2.setRNGSeed(seed)
    nc = cv2.undistortPoints(c.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    nd = cv2.undistortPoints(d.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    f = 0.5 * (K[0, 0] + K[1, 1])
    E, mask = cv2.findEssentialMat(nc, nd, np.eye(3), cv2.USAC_MAGSAC, CONFIDENCE,
                                   THRESHOLD / f)
    if E is None or E.shape != (3, 3):
        return None
    _, R, t, mask2 = cv2.recoverPose(E, nc, nd, np.eye(3), mask=mask.copy())
    return R, t.ravel(), mask.ravel().astype(bool)


def timed(fn, repeats):
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, (time.perf_counter() - t0) * 1e3)
    return best, out


def episervo_cases(binary, camera, seeds, repeats, files):
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    p = subprocess.run([binary, camera, str(seeds), str(repeats)] + list(files),
                       capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"{binary} failed: {p.stderr}")
    return [json.loads(line) for line in p.stdout.splitlines() if line.strip()]


def summary(name, runs):
    ok = [r for r in runs if r[1] is not None]
    ms = float(np.median([r[0] for r in runs]))
    if not ok:
        return {"method": name, "time_ms": ms, "failed": len(runs)}
    t = np.array([r[1] for r in ok])
    rr = np.array([r[2] for r in ok])
    return {"method": name, "time_ms": ms, "t_deg_median": float(np.median(t)),
            "t_deg_max": float(t.max()), "R_deg_median": float(np.median(rr)),
            "R_deg_max": float(rr.max()), "failed": len(runs) - len(ok)}


def row_text(case, s):
    if "t_deg_median" not in s:
        return f"| {case} | {s['method']} | {s['time_ms']:.3f} | failed | |"
    note = f" ({s['failed']} failed)" if s["failed"] else ""
    return (f"| {case} | {s['method']}{note} | {s['time_ms']:.3f} | "
            f"{s['t_deg_median']:.3f} / {s['t_deg_max']:.3f} | "
            f"{s['R_deg_median']:.4f} / {s['R_deg_max']:.4f} |")


def header():
    print("| case | method | time ms | t err deg median / max | R err deg median / max |")
    print("|---|---|---:|---:|---:|")


def euroc(args, rows):
    f1, f2, cam = args.euroc
    env = dict(os.environ)
    p = subprocess.run([args.episervo, "match", f1, f2, "--json", "--backend", "cpu"],
                       capture_output=True, text=True, env=env, check=True)
    m = json.loads(p.stdout)
    c = np.array([x["current"] for x in m["matches"]], dtype=np.float64)
    d = np.array([x["desired"] for x in m["matches"]], dtype=np.float64)
    path = os.path.join(tempfile.mkdtemp(), "euroc_matches.json")
    json.dump({"current": c.tolist(), "desired": d.tolist()}, open(path, "w"))
    K, D = read_camera(cam)
    print(f"\nEuRoC MH_01 {f1} / {f2}: {len(c)} episervo matches (CPU front end, written to "
          f"{path}); threshold {THRESHOLD} px; seeds 0..{args.seeds - 1}; time: fastest of "
          f"{args.repeats}, median over seeds; errors: median / max over seeds")
    print("| case | method | time ms | t err deg median / max | |angle - 2.7021| deg median / max "
          "| t err vs R t_gt deg median |")
    print("|---|---|---:|---:|---:|---:|")
    runs_cv = []
    for seed in range(args.seeds):
        ms, out = timed(lambda: opencv_essential(c, d, K, D, seed), args.repeats)
        if out is None:
            runs_cv.append((ms, None, None, None))
            continue
        R, t, _ = out
        runs_cv.append((ms, dir_err_deg(t, EUROC_T, True),
                        abs(rotation_angle_deg(R) - EUROC_ANGLE_DEG),
                        dir_err_deg(t, R @ EUROC_T, True)))
    runs_ep = []
    for line in episervo_cases(args.cases_bin, cam, args.seeds, args.repeats, [path]):
        if line.get("pose") is None:
            runs_ep.append((line.get("time_ms", float("nan")), None, None, None))
            continue
        R, t = np.array(line["pose"]["R"]), np.array(line["pose"]["t"])
        runs_ep.append((line["time_ms"], dir_err_deg(t, EUROC_T, True),
                        abs(rotation_angle_deg(R) - EUROC_ANGLE_DEG),
                        dir_err_deg(t, R @ EUROC_T, True)))
    # The CLI on the images reproduces the same estimate (same matches, same seed).
    p = subprocess.run([args.episervo, "estimate", f1, f2, "--camera", cam, "--model",
                        "essential", "--json", "--backend", "cpu", "--seed", "0"],
                       capture_output=True, text=True, check=True)
    cli = json.loads(p.stdout)
    cli_t = dir_err_deg(np.array(cli["t"]), EUROC_T, True)
    same = cli["num_matches"] == len(c) and abs(cli_t - runs_ep[0][1]) < 1e-9
    print(f"(episervo estimate --model essential, seed 0: t err {cli_t:.3f} deg, "
          f"{cli['num_inliers']} inliers; same as on the exported matches: {same})")
    for name, runs in [("OpenCV USAC_MAGSAC + recoverPose", runs_cv),
                       ("episervo 1 thread", runs_ep)]:
        s = summary(name, runs)
        s["case"] = "euroc_mh01"
        alt = [r[3] for r in runs if r[1] is not None]
        s["t_deg_vs_R_tgt_median"] = float(np.median(alt)) if alt else None
        rows.append(s)
        extra = f" {s['t_deg_vs_R_tgt_median']:.3f} |" if alt else " |"
        print(row_text("euroc_mh01", s) + extra, flush=True)


def synthetic(args, rows):
    print(f"\nSynthetic cases from {args.cases}: threshold {THRESHOLD} px; time: fastest of "
          f"{args.repeats}, median over scene seeds; errors: median / max over scene seeds")
    header()
    groups = {}
    for path in glob.glob(os.path.join(args.cases, "general_*_s*.json")):
        _, n, out, _ = os.path.basename(path)[:-len(".json")].split("_")
        groups.setdefault((int(n), int(out)), []).append(path)
    tmp = tempfile.mkdtemp()
    for (n, out) in sorted(groups):
        paths = sorted(groups[(n, out)])
        docs = {p: json.load(open(p)) for p in paths}
        K = np.array(docs[paths[0]]["K"])
        cam = os.path.join(tmp, "camera.yaml")
        fs = cv2.FileStorage(cam, cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("camera_matrix", K)
        fs.release()
        runs_cv, runs_ep = [], []
        for p in paths:
            doc = docs[p]
            c = np.array(doc["current"], dtype=np.float64)
            d = np.array(doc["desired"], dtype=np.float64)
            R_true, t_true = np.array(doc["R_true"]), np.array(doc["t_true"])
            ms, res = timed(lambda: opencv_essential(c, d, K, np.zeros(5), 0), args.repeats)
            if res is None:
                runs_cv.append((ms, None, None))
            else:
                runs_cv.append((ms, dir_err_deg(res[1], t_true), rot_err_deg(res[0], R_true)))
        for line in episervo_cases(args.cases_bin, cam, 1, args.repeats, paths):
            doc = docs[line["file"]]
            R_true, t_true = np.array(doc["R_true"]), np.array(doc["t_true"])
            if line.get("pose") is None:
                runs_ep.append((line.get("time_ms", float("nan")), None, None))
                continue
            R, t = np.array(line["pose"]["R"]), np.array(line["pose"]["t"])
            runs_ep.append((line["time_ms"], dir_err_deg(t, t_true), rot_err_deg(R, R_true)))
        for name, runs in [("OpenCV USAC_MAGSAC + recoverPose", runs_cv),
                           ("episervo 1 thread", runs_ep)]:
            s = summary(name, runs)
            s["case"] = f"{n}_{out}"
            rows.append(s)
            print(row_text(f"{n}_{out}", s), flush=True)


def main():
    target = os.environ.get("CARGO_TARGET_DIR", "target")
    ap = argparse.ArgumentParser()
    ap.add_argument("--euroc", nargs=3)
    ap.add_argument("--cases")
    ap.add_argument("--episervo", default=os.path.join(target, "release", "episervo"))
    ap.add_argument("--cases-bin", default=os.path.join(target, "release", "examples",
                                                        "essential_cases"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out-json")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"OpenCV {cv2.__version__}; one thread each")
    rows = []
    if args.euroc:
        euroc(args, rows)
    if args.cases:
        synthetic(args, rows)
    if args.out_json:
        json.dump(rows, open(args.out_json, "w"), indent=1)


if __name__ == "__main__":
    main()
