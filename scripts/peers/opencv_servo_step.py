#!/usr/bin/env python3
"""Peer of one servo step (benches/servo_step.rs): OpenCV on the same rendered frames.

Per case, the goal frame's ORB features are computed once (as episervo's pipeline caches its
goal features); each timed step runs ORB detectAndCompute on the current frame, BFMatcher
(Hamming) knn k=2 with Lowe's ratio 0.8 against the goal, and findFundamentalMat with
USAC_MAGSAC (1 px threshold, confidence 0.999), single-threaded (cv2.setNumThreads(1)).
ORB keeps as many features as episervo's pixel front end may (4000). Prints one JSON object
per case: median and minimum step time, matches and inliers.

usage: opencv_servo_step.py FRAME_DIR [--repeats N]
FRAME_DIR holds <case>_<w>x<h>_goal.png / _current.png written by
`EPISERVO_SERVO_FRAMES=FRAME_DIR cargo bench --bench servo_step`.
"""
import argparse
import glob
import json
import os
import statistics
import time

import cv2
import numpy as np


def step(orb, matcher, current, goal_keypoints, goal_descriptors):
    keypoints, descriptors = orb.detectAndCompute(current, None)
    if descriptors is None or goal_descriptors is None:
        return 0, 0
    knn = matcher.knnMatch(descriptors, goal_descriptors, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    if len(good) < 8:
        return len(good), 0
    pc = np.float32([keypoints[m.queryIdx].pt for m in good])
    pg = np.float32([goal_keypoints[m.trainIdx].pt for m in good])
    try:
        _, mask = cv2.findFundamentalMat(pg, pc, cv2.USAC_MAGSAC, 1.0, 0.999)
    except cv2.error:
        # MAGSAC asserts when it finds no model (too few consistent matches): no inliers.
        mask = None
    return len(good), 0 if mask is None else int(mask.sum())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frame_dir")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--features", type=int, default=4000)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    orb = cv2.ORB_create(nfeatures=args.features)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    for current_path in sorted(glob.glob(os.path.join(args.frame_dir, "*_current.png"))):
        case = os.path.basename(current_path)[: -len("_current.png")]
        current = cv2.imread(current_path, cv2.IMREAD_GRAYSCALE)
        goal = cv2.imread(current_path.replace("_current", "_goal"), cv2.IMREAD_GRAYSCALE)
        goal_keypoints, goal_descriptors = orb.detectAndCompute(goal, None)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            matches, inliers = step(orb, matcher, current, goal_keypoints, goal_descriptors)
            times.append((time.perf_counter() - t0) * 1e3)
        print(json.dumps({
            "peer": "opencv ORB + BF ratio 0.8 + USAC_MAGSAC",
            "opencv": cv2.__version__,
            "case": case,
            "median_ms": round(statistics.median(times), 3),
            "min_ms": round(min(times), 3),
            "matches": matches,
            "inliers": inliers,
        }), flush=True)


if __name__ == "__main__":
    main()
