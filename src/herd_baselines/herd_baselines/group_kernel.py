"""The smallest enclosing circle of a group, compiled (numba), for the rules' every decision.

:func:`enclosing_circle_xy` is Welzl's iterative algorithm of
:func:`herd_baselines.grouping.enclosing_circle` in scalars: the same loops, tolerances and
floating-point operations (``hypot`` is the C library's in both; not ``math.hypot``, which CPython computes its own way), so the same centre and radius
bit for bit (test_grouping.py holds the two together). It exists because the Python version's
small-array calls cost ~50 us a group, and the rules find groups at every decision. Without
numba (:mod:`herd_sim.jit`) ``grouping`` keeps the Python version.
"""

from __future__ import annotations

import numpy as np

from herd_sim.jit import AVAILABLE, compiled

__all__ = ["AVAILABLE", "enclosing_circle_xy"]


@compiled
def _two(ax, ay, bx, by):
    cx = 0.5 * (ax + bx)
    cy = 0.5 * (ay + by)
    return cx, cy, np.hypot(ax - cx, ay - cy)


@compiled
def _three(ax, ay, bx, by, qx, qy):
    ux0 = bx - ax
    uy0 = by - ay
    vx = qx - ax
    vy = qy - ay
    d = 2.0 * (ux0 * vy - uy0 * vx)
    scale = max(ux0 * ux0 + uy0 * uy0, vx * vx + vy * vy, 1e-300)
    if abs(d) < 1e-12 * scale:  # (nearly) collinear: the widest pair's circle, the first on ties
        best = _two(ax, ay, bx, by)
        other = _two(ax, ay, qx, qy)
        if other[2] > best[2]:
            best = other
        other = _two(bx, by, qx, qy)
        if other[2] > best[2]:
            best = other
        return best
    b2 = ux0 * ux0 + uy0 * uy0
    c2 = vx * vx + vy * vy
    ux = (vy * b2 - uy0 * c2) / d
    uy = (ux0 * c2 - vx * b2) / d
    return ax + ux, ay + uy, np.hypot(ux, uy)


@compiled
def _circle(px, py):
    n = px.shape[0]
    scale = 1.0
    for i in range(n):
        scale = max(scale, abs(px[i]), abs(py[i]))
    eps = 1e-9 * scale
    cx, cy, r = px[0], py[0], 0.0
    for i in range(1, n):
        if not np.hypot(px[i] - cx, py[i] - cy) > r + eps:
            continue
        cx, cy, r = px[i], py[i], 0.0
        for j in range(i):
            if not np.hypot(px[j] - cx, py[j] - cy) > r + eps:
                continue
            cx, cy, r = _two(px[i], py[i], px[j], py[j])
            for k in range(j):
                if np.hypot(px[k] - cx, py[k] - cy) > r + eps:
                    cx, cy, r = _three(px[i], py[i], px[j], py[j], px[k], py[k])
    return cx, cy, r


def enclosing_circle_xy(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre ``(2,)`` and radius of the smallest circle enclosing ``points (M, 2)`` (finite,
    M >= 1, as :func:`~herd_baselines.grouping.enclosing_circle` checks)."""
    cx, cy, r = _circle(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]))
    return np.array([cx, cy]), float(r)
