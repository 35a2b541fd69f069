#!/usr/bin/env python3
"""Prints the OpenCV reference numbers stored in tests/geometry_calibrated.rs (run once; the
test keeps the literals): raw pixels on a 5 x 4 grid over a 752 x 480 image, undistorted by
OpenCV to ideal pixels (P = K), for the EuRoC cam0 plumb-bob lens and for a fisheye lens.

Iterations: OpenCV's defaults stop undistortPoints after 5 iterations, which at the corners of
the EuRoC lens (k1 = -0.28) is still 0.54 px from the fixed point; the reference is taken at
convergence (criteria COUNT + EPS, 200, 1e-15), which is what both implementations solve.

Needs: opencv-python-headless (5.1.0 produced the stored numbers), numpy.
"""
import cv2
import numpy as np

CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
GRID = np.array([[x, y] for y in np.linspace(0, 479, 4) for x in np.linspace(0, 751, 5)],
                np.float64).reshape(-1, 1, 2)


def show(name, raw, ideal):
    print(f"// {name}")
    for p, q in zip(raw.reshape(-1, 2), ideal.reshape(-1, 2)):
        print(f"([{p[0]:.4f}, {p[1]:.4f}], [{q[0]:.9f}, {q[1]:.9f}]),")


K = np.array([[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1.0]])
D = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])
default = cv2.undistortPoints(GRID, K, D, P=K)
converged = cv2.undistortPoints(GRID, K, D, R=None, P=K, criteria=CRITERIA)
print(f"// OpenCV {cv2.__version__}; plumb bob default-criteria vs converged: "
      f"{np.abs(default - converged).max():.3f} px")
show("plumb bob (EuRoC cam0)", GRID, converged)
KF = np.array([[380.0, 0, 376.5], [0, 381.0, 240.2], [0, 0, 1.0]])
DF = np.array([-0.0135, 0.0211, -0.0152, 0.0041])
show("equidistant", GRID, cv2.fisheye.undistortPoints(GRID, KF, DF, P=KF, criteria=CRITERIA))
