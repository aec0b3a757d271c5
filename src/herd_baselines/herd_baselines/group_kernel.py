"""Sheep groups compiled (numba), for the rules' every decision: links, components, circles.

:func:`enclosing_circle_xy` is Welzl's iterative algorithm of
:func:`herd_baselines.grouping.enclosing_circle` in scalars: the same loops, tolerances and
floating-point operations (``hypot`` is the C library's in both; not ``math.hypot``, which CPython computes its own way), so the same centre and radius
bit for bit (test_grouping.py holds the two together). :func:`component_labels` is
:func:`~herd_baselines.grouping.connected_groups` with the line-of-sight test of a
``FreeSpace`` raster: the same links (squared distance below the squared radius, each linked
pair's segment sampled as one ``FreeSpace.segment_free`` call over all linked pairs samples it)
and so the same groups. They exist because the Python versions' small-array calls cost
~50-100 us a decision. Without numba (:mod:`herd_sim.jit`) ``grouping`` keeps the Python code.
"""

from __future__ import annotations

import math

import numpy as np

from herd_sim.jit import AVAILABLE, compiled
from herd_sim.raster_kernel import _sampled_free

__all__ = ["AVAILABLE", "enclosing_circle_xy", "component_labels"]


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


@compiled
def _labels(px, py, link2, clear, ox, oy, res, sight, out):
    n = px.shape[0]
    linked = np.zeros((n, n), dtype=np.bool_)
    longest2 = -1.0
    for i in range(n):
        for j in range(i + 1, n):
            dx = px[i] - px[j]
            dy = py[i] - py[j]
            if dx * dx + dy * dy < link2:
                linked[i, j] = True
                linked[j, i] = True
                ex = px[j] - px[i]  # the segment i -> j, as segment_free measures it
                ey = py[j] - py[i]
                longest2 = max(longest2, ex * ex + ey * ey)
    if sight and longest2 >= 0.0:
        # One segment_free call over the linked pairs: n samples set by the longest of them.
        samples = max(int(math.sqrt(longest2) / (0.5 * res)) + 2, 2)
        for i in range(n):
            for j in range(i + 1, n):
                if linked[i, j] and not _sampled_free(clear, ox, oy, res, px[i], py[i], px[j], py[j], 0.0, samples):
                    linked[i, j] = False
                    linked[j, i] = False
    for i in range(n):
        out[i] = -1
    stack = np.empty(n, dtype=np.int64)
    group = 0
    for seed in range(n):
        if out[seed] >= 0:
            continue
        out[seed] = group
        top = 0
        stack[0] = seed
        top = 1
        while top > 0:
            top -= 1
            i = stack[top]
            for j in range(n):
                if linked[i, j] and out[j] < 0:
                    out[j] = group
                    stack[top] = j
                    top += 1
        group += 1
    return group


def component_labels(points: np.ndarray, link_radius: float, space=None) -> np.ndarray:
    """Group label ``(N,)`` of each of ``points (N, 2)`` (finite), labels numbered by each group's
    smallest index: sheep closer than ``link_radius``, and in sight of each other in ``space``
    (a ``herd_sim.worldmodel.FreeSpace``; None: no sight test), are in one group."""
    out = np.empty(points.shape[0], dtype=np.int64)
    if space is None:
        clear, origin, res, sight = np.zeros((1, 1)), (0.0, 0.0), 1.0, False
    else:
        clear, origin, res, sight = space._clearance, space.origin, float(space.resolution), True
    _labels(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]), float(link_radius) * float(link_radius),
            clear, float(origin[0]), float(origin[1]), res, sight, out)
    return out


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel a rule's decision calls, once per
    process: a cold compile takes ~2 s, longer than the simulator's 2 s decision timeout, so the
    rules call this when they reset (before the episode's first decision), not in ``act``."""
    global _warm
    if _warm or not AVAILABLE:
        return
    from herd_sim.worldmodel import FreeSpace

    space = FreeSpace(np.zeros((4, 4), dtype=bool))
    pts = np.array([[1.0, 1.0], [2.5, 2.0]])
    enclosing_circle_xy(pts)
    component_labels(pts, 5.0, space)
    space.segment_free(pts[0], pts[1])
    space.segment_free(pts, pts[::-1])
    _warm = True
