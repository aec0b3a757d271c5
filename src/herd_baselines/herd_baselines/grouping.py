"""Sheep groups: connected components, smallest enclosing circles, group selection.

Units: positions in world px. Two sheep are linked when their distance is below ``link_radius``
(the sheep view radius, 25 px: the same strict ``<`` the dynamics use for neighbours) and, when a
``visible`` test is given, the straight line between them is free: sheep on both sides of a thin
wall are two groups for the shepherd (pushing their common centre would push into the wall),
even though the simulator lets them attract each other through it. A group is a connected
component of that graph. A group is summarised by the smallest circle enclosing its
members (centre C, radius R), with R floored at ``min_radius`` for steering (FACTS ``R >= 2``,
read as 2 m = 10 px; the exact radius is kept too).

FACTS mentions that the group's code splits a large group further by compactness; with the
2-4 sheep of the paper a connected group is always compact, so this is not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from herd_baselines import group_kernel


def connected_groups(positions: np.ndarray, link_radius: float,
                     visible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                     space=None) -> list[np.ndarray]:
    """Connected components of the "closer than ``link_radius`` (and visible)" graph.

    positions: ``(N, 2)`` px; visible: optional test ``(a (M, 2), b (M, 2)) -> (M,) bool`` of
    the segments a -> b; space: or a ``herd_sim.worldmodel.FreeSpace`` whose ``segment_free``
    is the test (compiled with the links when numba is there: ``group_kernel``). Returns index
    arrays (each sorted), ordered by their smallest index; an empty list for N = 0.
    """
    if visible is not None and space is not None:
        raise ValueError("connected_groups takes a visible test or a space, not both")
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = pos.shape[0]
    if n == 0:
        return []
    if group_kernel.AVAILABLE and visible is None and np.isfinite(pos).all():
        labels = group_kernel.component_labels(pos, link_radius, space)
        return [np.flatnonzero(labels == g) for g in range(int(labels.max()) + 1)]
    if space is not None:
        visible = space.segment_free
    diff = pos[:, None, :] - pos[None, :, :]
    linked = np.sum(diff * diff, axis=-1) < link_radius * link_radius
    # On Python lists from here: N is a handful of sheep, and numpy calls per pair or per node
    # cost more than the work. The pairs and the visiting order are those of the matrix rows.
    rows = linked.tolist()
    if visible is not None and n > 1:
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if rows[i][j]]
        if pairs:
            ii, jj = np.array(pairs, dtype=np.int64).T
            seen = np.asarray(visible(pos[ii], pos[jj]), dtype=bool)
            for (i, j), ok in zip(pairs, seen.tolist()):
                if not ok:
                    rows[i][j] = rows[j][i] = False
    adjacency = [[j for j, near in enumerate(row) if near] for row in rows]
    label = [-1] * n
    groups = []
    for seed in range(n):
        if label[seed] >= 0:
            continue
        label[seed] = len(groups)
        stack = [seed]
        members = [seed]
        while stack:
            i = stack.pop()
            for j in [j for j in adjacency[i] if label[j] < 0]:
                label[j] = len(groups)
                stack.append(j)
                members.append(j)
        groups.append(np.array(sorted(members), dtype=np.int64))
    return groups


def _circle_two(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    c = 0.5 * (a + b)
    return c, float(np.hypot(*(a - c)))


def _circle_three(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float]:
    """Circumcircle of a, b, c; for (nearly) collinear points the widest pair's circle."""
    bx, by = b - a
    cx, cy = c - a
    d = 2.0 * (bx * cy - by * cx)
    scale = max(bx * bx + by * by, cx * cx + cy * cy, 1e-300)
    if abs(d) < 1e-12 * scale:
        pairs = [(a, b), (a, c), (b, c)]
        return max((_circle_two(p, q) for p, q in pairs), key=lambda t: t[1])
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / d
    uy = (bx * c2 - cx * b2) / d
    centre = a + np.array([ux, uy])
    return centre, float(np.hypot(ux, uy))


def enclosing_circle(points: np.ndarray, rng: np.random.Generator | None = None) -> tuple[np.ndarray, float]:
    """Smallest circle enclosing ``points (M, 2)``: centre ``(2,)`` and radius (same units).

    Welzl's incremental algorithm in its iterative form (exact; expected O(M) on shuffled input,
    O(M^3) worst case, which is nothing for a flock). ``rng`` shuffles the input first (optional;
    without it the order is the input order, so the result is deterministic either way up to
    round-off). Raises ``ValueError`` for no points or non-finite points.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        raise ValueError("enclosing_circle needs at least one point")
    if not np.all(np.isfinite(pts)):
        raise ValueError("enclosing_circle got non-finite points")
    if rng is not None:
        pts = pts[rng.permutation(pts.shape[0])]
    if group_kernel.AVAILABLE:  # the same loops and arithmetic, compiled
        return group_kernel.enclosing_circle_xy(pts)
    return _enclosing_circle_python(pts)


def _enclosing_circle_python(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`enclosing_circle` of checked ``(M, 2)`` points in Python (without numba, and the
    reference the compiled one is tested against)."""
    scale = max(1.0, float(np.max(np.abs(pts))))
    eps = 1e-9 * scale

    def outside(p, centre, radius):
        return np.hypot(*(p - centre)) > radius + eps

    centre, radius = pts[0].copy(), 0.0
    for i in range(1, pts.shape[0]):
        if not outside(pts[i], centre, radius):
            continue
        centre, radius = pts[i].copy(), 0.0
        for j in range(i):
            if not outside(pts[j], centre, radius):
                continue
            centre, radius = _circle_two(pts[i], pts[j])
            for k in range(j):
                if outside(pts[k], centre, radius):
                    centre, radius = _circle_three(pts[i], pts[j], pts[k])
    return centre, radius


@dataclass(frozen=True, eq=False)
class Group:
    """One connected group of sheep.

    members: indices into the observation's sheep ``(n,)``; centre: enclosing-circle centre C
    ``(2,)`` px; exact_radius: its radius; radius: ``max(exact_radius, min_radius)``, the R used
    for steering; velocity: mean member velocity ``(2,)`` px/s (zeros when not given).
    """

    members: np.ndarray
    centre: np.ndarray
    exact_radius: float
    radius: float
    velocity: np.ndarray

    @property
    def size(self) -> int:
        return int(self.members.shape[0])


def find_groups(positions: np.ndarray, link_radius: float, min_radius: float = 0.0,
                velocities: np.ndarray | None = None,
                visible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                space=None) -> list[Group]:
    """Groups of ``positions (N, 2)`` px linked within ``link_radius`` px (see module docstring;
    ``visible`` / ``space``: the sight test, as for :func:`connected_groups`);
    ``velocities (N, 2)`` px/s give each group's mean velocity."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    vel = np.zeros_like(pos) if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    out = []
    for members in connected_groups(pos, link_radius, visible, space):
        centre, radius = enclosing_circle(pos[members])
        # The mean as np.mean computes it (sum, then divide), without its wrapper's overhead.
        velocity = np.add.reduce(vel[members], axis=0) / members.shape[0]
        out.append(Group(members, centre, radius, max(radius, min_radius), velocity))
    return out


def largest_group(groups: list[Group], point: np.ndarray | None = None) -> Group:
    """The group with the most members; ties go to the one farthest from ``point`` (if given),
    then to the lowest member index. Raises ``ValueError`` for no groups."""
    if not groups:
        raise ValueError("largest_group needs at least one group")
    best = max(g.size for g in groups)
    tied = [g for g in groups if g.size == best]
    if point is not None and len(tied) > 1:
        p = np.asarray(point, dtype=np.float64)
        return max(tied, key=lambda g: float(np.hypot(*(g.centre - p))))
    return tied[0]


def nearest_group(groups: list[Group], point: np.ndarray, exclude: Group | None = None) -> Group:
    """The group whose enclosing circle is nearest ``point`` (distance to its centre minus its
    exact radius), other than ``exclude``. Raises ``ValueError`` when none is left."""
    p = np.asarray(point, dtype=np.float64)
    candidates = [g for g in groups if g is not exclude]
    if not candidates:
        raise ValueError("nearest_group: no group to choose from")
    return min(candidates, key=lambda g: float(np.hypot(*(g.centre - p))) - g.exact_radius)
