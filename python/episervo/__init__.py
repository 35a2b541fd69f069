"""episervo: visual servoing driven by epipolar geometry, from Python.

The feature front end, two-view estimation and the servo pipeline of the Rust library, on numpy
arrays. Images are 2-D ``uint8`` arrays (grey, rows × columns); points are ``(N, 2)``
``float64`` arrays of pixels (x right, y down, origin at the top-left pixel's centre).
Convention: ``x_desiredᵀ F x_current = 0``.

    >>> import numpy as np, episervo
    >>> fe = episervo.Frontend(backend="cpu")
    >>> m = fe.match_pair(current, desired)              # doctest: +SKIP
    >>> fit = episervo.estimate(m["current"], m["desired"], seed=0)  # doctest: +SKIP
    >>> fit["F"], fit["epipole_current"], fit["inliers"].sum()       # doctest: +SKIP

Errors the library reports (bad input, degenerate geometry, too few matches, no adapter) are
raised as :class:`EpiservoError`; wrong argument types as ``TypeError`` / ``ValueError``.
"""

from ._native import (
    EpiservoError,
    Frontend,
    ServoPipeline,
    estimate,
    estimate_images,
    load_gray,
)

__all__ = [
    "EpiservoError",
    "Frontend",
    "ServoPipeline",
    "estimate",
    "estimate_images",
    "load_gray",
]
