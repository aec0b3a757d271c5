"""Roadmap queries the rule controllers need, and a lattice roadmap that answers them.

The controllers depend only on the small :class:`RoadmapQuery` protocol:

- ``path(start, goal) -> (K, 2)``: a collision-free polyline from ``start`` to ``goal``
  (both included; ``[start, goal]`` when the straight segment is free), or ``None``;
- ``milestones(point, goal, distance) -> (M1, M2)``: on the path ``point -> goal``, M1 is the
  first path node farther than ``distance`` px from ``point`` and M2 the next node farther
  than ``distance`` beyond M1; each is ``goal`` when there is none (FACTS.md).

:class:`LatticeRoadmap` is this package's implementation on the :class:`FreeSpace` raster
(deterministic, no time limit, identical for a World and for the OccupancyGrid it publishes):
nodes on a square lattice (``roadmap_spacing`` px) with ``node_clearance`` px of free space,
16-connected (the 8 neighbours and the 8 knight moves) by edges with ``edge_clearance`` px of
free space, costed by length x (1 + clearance_cost x shortfall below ``preferred_clearance``).
A query attaches its end points to the nearest visible nodes within two lattice cells (widening
once to four); ``path`` runs Dijkstra from the target's nodes (rows cached per node, LRU),
``milestones`` uses one distance field per (fixed) goal, computed once.

:class:`PlannerRoadmap` (the default, parameter ``roadmap: planner``) takes the milestones from
``herd_planner``'s OMPL PRM and geodesic field instead, built from the same raster, and keeps
the lattice for point-to-point paths. ``roadmap_for`` builds and caches either.

In the node stack the milestones' field is the planner node's (``PlannerRoadmap.with_field``:
the flock's route to the goal, M1/M2, comes from the planner in the graph), while the lattice
routing stays local: it is the shepherd's own navigation (going round the flock, collecting a
straggler towards a moving group centre), point to point, which no per-goal field answers.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from herd_baselines.params import NavigationParams
from herd_sim.worldmodel import FreeSpace

_OFFSETS = ((1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2))
_ROW_CACHE = 4096
_CANDIDATES = 4


@runtime_checkable
class RoadmapQuery(Protocol):
    """What a rule controller asks a roadmap (positions in px)."""

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """Polyline ``(K, 2)`` from start to goal inclusive, or None when unreachable."""

    def milestones(self, point: np.ndarray, goal: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """(M1, M2), each ``(2,)``, on the path point -> goal."""


def milestones_on_path(path: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """M1, M2 of a polyline ``path (K, 2)`` starting at the query point (see module docstring)."""
    start, goal = path[0], path[-1]
    d1 = np.hypot(*(path - start).T)
    far = np.flatnonzero(d1 > distance)
    if far.size == 0:
        return goal.copy(), goal.copy()
    i1 = int(far[0])
    m1 = path[i1]
    d2 = np.hypot(*(path[i1 + 1:] - m1).T)
    far2 = np.flatnonzero(d2 > distance)
    m2 = path[i1 + 1 + int(far2[0])] if far2.size else goal
    return m1.copy(), m2.copy()


class LatticeRoadmap:
    """Lattice roadmap on a FreeSpace raster; implements :class:`RoadmapQuery`."""

    def __init__(self, space: FreeSpace, params: NavigationParams | None = None):
        self.space = space
        self.params = params or NavigationParams()
        p = self.params
        h = p.roadmap_spacing
        nx = int(np.floor(space.width / h))
        ny = int(np.floor(space.height / h))
        xs = space.origin[0] + h * (np.arange(nx) + 0.5)
        ys = space.origin[1] + h * (np.arange(ny) + 0.5)
        gx, gy = np.meshgrid(xs, ys)
        lattice = np.stack([gx.ravel(), gy.ravel()], axis=1)
        valid = space.clearance(lattice) >= p.node_clearance
        self.ids = np.full(ny * nx, -1, dtype=np.int64)
        self.ids[valid] = np.arange(int(valid.sum()))
        self.ids = self.ids.reshape(ny, nx)
        self.nodes = lattice[valid]
        self._nx, self._ny, self._h = nx, ny, h
        rows, cols, costs = [], [], []
        iy, ix = np.nonzero(self.ids >= 0)
        for dx, dy in _OFFSETS:
            jx, jy = ix + dx, iy + dy
            inside = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
            a = self.ids[iy[inside], ix[inside]]
            b = self.ids[jy[inside], jx[inside]]
            keep = b >= 0
            a, b = a[keep], b[keep]
            if a.size == 0:
                continue
            clear = self._edge_clearance(self.nodes[a], self.nodes[b])
            ok = clear >= p.edge_clearance
            a, b, clear = a[ok], b[ok], clear[ok]
            length = np.hypot(*(self.nodes[b] - self.nodes[a]).T)
            short = np.clip((p.preferred_clearance - clear) / max(p.preferred_clearance, 1e-9), 0.0, 1.0)
            cost = length * (1.0 + p.clearance_cost * short)
            rows += [a, b]
            cols += [b, a]
            costs += [cost, cost]
        n = self.nodes.shape[0]
        if rows:
            self.graph = csr_matrix((np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        else:
            self.graph = csr_matrix((n, n))
        self._rows: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._fields: dict[tuple, tuple[np.ndarray, np.ndarray, int]] = {}
        self._seen: dict[tuple, np.ndarray] = {}

    # -- internals -------------------------------------------------------------------------
    def _edge_clearance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Smallest clearance ``(E,)`` sampled every half cell along segments a -> b."""
        length = float(np.max(np.hypot(*(b - a).T), initial=0.0))
        m = max(2, int(np.ceil(length / (0.5 * self.space.resolution))) + 1)
        t = np.linspace(0.0, 1.0, m)
        pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
        return self.space.clearance(pts.reshape(-1, 2)).reshape(a.shape[0], m).min(axis=1)

    def _near(self, point: np.ndarray, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``_CANDIDATES`` nodes seen from ``point`` and their distances from it.

        Which nodes a point sees is decided once per raster cell, from the cell's centre (so the
        answer never depends on the order of queries: batched and single runs agree), with the
        clearance lowered to what the centre has; the distances are the point's own."""
        cell = self._cell_of(point)
        key = (cell, float(clearance))
        ids = self._seen.get(key)
        if ids is None:
            ids = self._seen_from(cell, clearance)
            self._seen[key] = ids
        return ids, np.hypot(*(self.nodes[ids] - point).T) if ids.size else np.zeros(0)

    def _cell_of(self, point: np.ndarray) -> tuple[int, int]:
        res = self.space.resolution
        rows, cols = self.space.shape
        x = (float(point[0]) - float(self.space.origin[0])) / res
        y = (float(point[1]) - float(self.space.origin[1])) / res
        if not (math.isfinite(x) and math.isfinite(y)):  # numpy's clip of inf (NaN raises either way)
            return (int(np.clip(np.floor(y), 0, rows - 1)), int(np.clip(np.floor(x), 0, cols - 1)))
        return min(max(math.floor(y), 0), rows - 1), min(max(math.floor(x), 0), cols - 1)

    def _seen_from(self, cell: tuple[int, int], clearance: float) -> np.ndarray:
        res = self.space.resolution
        centre = self.space.origin + res * (np.array([cell[1], cell[0]], dtype=np.float64) + 0.5)
        clearance = min(clearance, max(float(self.space.clearance(centre)[0]) - 0.05, 0.0))
        col = int(np.floor((centre[0] - self.space.origin[0]) / self._h))
        row = int(np.floor((centre[1] - self.space.origin[1]) / self._h))
        for reach in (2, 4):
            r0, r1 = max(row - reach, 0), min(row + reach + 1, self._ny)
            c0, c1 = max(col - reach, 0), min(col + reach + 1, self._nx)
            if r0 >= r1 or c0 >= c1:
                continue
            ids = self.ids[r0:r1, c0:c1].ravel()
            ids = ids[ids >= 0]
            if ids.size == 0:
                continue
            dist = np.hypot(*(self.nodes[ids] - centre).T)
            ids = ids[np.argsort(dist, kind="stable")]
            visible = self.space.segment_free(centre[None], self.nodes[ids], clearance)
            if np.any(visible):
                return ids[visible][:_CANDIDATES]
        if self.nodes.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        # Sees no node (a corner, or inside an obstacle): the 4 nearest nodes.
        return np.argsort(np.hypot(*(self.nodes - centre).T), kind="stable")[:4]

    def _row(self, node: int) -> tuple[np.ndarray, np.ndarray]:
        """Dijkstra distances and predecessors from ``node`` (cached; the oldest row goes first
        when full: an exact answer either way, and cheaper to keep than least-recently-used)."""
        hit = self._rows.get(node)
        if hit is not None:
            return hit
        dist, pred = dijkstra(self.graph, directed=False, indices=node, return_predecessors=True)
        self._rows[node] = (dist, pred)
        while len(self._rows) > _ROW_CACHE:
            self._rows.popitem(last=False)
        return dist, pred

    def _field(self, goal: np.ndarray, clearance: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Distance-to-``goal`` field over the nodes: Dijkstra from a virtual node (index n)
        joined to the goal's visible nodes. Returns (dist (n+1,), pred (n+1,), n); cached."""
        key = (float(goal[0]), float(goal[1]), float(clearance))
        hit = self._fields.get(key)
        if hit is not None:
            return hit
        n = self.nodes.shape[0]
        ib, db = self._near(goal, clearance)
        graph = self.graph.tocoo()
        rows = np.concatenate([graph.row, np.full(ib.size, n)])
        cols = np.concatenate([graph.col, ib])
        vals = np.concatenate([graph.data, np.maximum(db, 1e-6)])
        aug = csr_matrix((vals, (rows, cols)), shape=(n + 1, n + 1))
        dist, pred = dijkstra(aug, directed=True, indices=n, return_predecessors=True)
        if len(self._fields) >= 8:
            self._fields.pop(next(iter(self._fields)))
        self._fields[key] = (dist, pred, n)
        return dist, pred, n

    # -- RoadmapQuery ----------------------------------------------------------------------
    def path(self, start, goal, clearance: float | None = None) -> np.ndarray | None:
        """Polyline ``(K, 2)`` start -> goal (px), ``[start, goal]`` when the segment is free with
        ``clearance`` (default ``edge_clearance``) px; None when no roadmap route exists."""
        a = np.asarray(start, dtype=np.float64).reshape(2)
        b = np.asarray(goal, dtype=np.float64).reshape(2)
        c = self.params.edge_clearance if clearance is None else clearance
        if self.space.segment_free(a, b, c)[0]:
            return np.stack([a, b])
        ia, da = self._near(a, c)
        ib, db = self._near(b, c)
        if ia.size == 0 or ib.size == 0:
            return None
        # The first (j, i) pair, in candidate order, of the least start + roadmap + goal length;
        # on Python floats (a few candidates each: numpy's per-call cost would be the work).
        best, i, j = math.inf, -1, -1
        starts = list(zip(ia.tolist(), da.tolist()))
        for goal_node, dj in zip(ib.tolist(), db.tolist()):
            dist = self._row(goal_node)[0]
            for start_node, di in starts:
                total = di + float(dist[start_node]) + dj
                if total < best:
                    best, i, j = total, start_node, goal_node
        if not math.isfinite(best):
            return None
        _, pred = self._row(j)
        return self._chain(a, b, i, j, pred)

    def _chain(self, a: np.ndarray, b: np.ndarray, i: int, j: int, pred: np.ndarray) -> np.ndarray | None:
        chain = [i]
        for _ in range(self.nodes.shape[0] + 1):
            if chain[-1] == j:
                break
            nxt = int(pred[chain[-1]])
            if nxt < 0:
                return None
            chain.append(nxt)
        if chain[-1] == self.nodes.shape[0]:  # the virtual goal node of a field
            chain.pop()
        return np.vstack([a[None], self.nodes[chain], b[None]])

    def path_to(self, start, goal, clearance: float | None = None) -> np.ndarray | None:
        """Like :meth:`path` for a fixed ``goal``: uses the cached distance field of the goal."""
        a = np.asarray(start, dtype=np.float64).reshape(2)
        b = np.asarray(goal, dtype=np.float64).reshape(2)
        c = self.params.edge_clearance if clearance is None else clearance
        if self.space.segment_free(a, b, c)[0]:
            return np.stack([a, b])
        dist, pred, virtual = self._field(b, c)
        ia, da = self._near(a, c)
        if ia.size == 0:
            return None
        total = da + dist[ia]
        k = int(np.argmin(total))
        if not np.isfinite(total[k]):
            return None
        return self._chain(a, b, int(ia[k]), virtual, pred)

    def milestones(self, point, goal, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """(M1, M2) on the path point -> goal (via the goal's cached distance field: meant for a
        fixed goal); both ``goal`` when there is no route."""
        path = self.path_to(point, goal, self.params.edge_clearance)
        g = np.asarray(goal, dtype=np.float64).reshape(2)
        if path is None:
            return g.copy(), g.copy()
        return milestones_on_path(path, distance)


class PlannerRoadmap:
    """:class:`RoadmapQuery` whose milestones come from ``herd_planner`` (OMPL PRM + geodesic
    field of the goal, the paper's roadmap) and whose point-to-point paths (the shepherd's own
    routing, collecting towards a moving group centre) come from a :class:`LatticeRoadmap`:
    herd_planner builds one geodesic field per goal, which suits the fixed goal only.

    The planner is built from the same raster (``FreeSpace.blocked``) in-process and in the node
    (on first use, with ``herd_planner``'s planner.yaml parameters, ``planner_params``).
    A milestone query the planner refuses (a point inside an obstacle, no path at its clearance)
    falls back to the lattice. :meth:`with_field` gives a copy that answers the milestones of one
    goal from the planner node's field instead.
    """

    def __init__(self, space: FreeSpace, lattice: LatticeRoadmap):
        from herd_planner.errors import InvalidPointError, NoPathError
        from herd_planner.params import load_params

        self.space = space
        self.lattice = lattice
        self.planner_params = load_params()
        self._shared: dict = {"planner": None, "free": None}  # built on first use, shared with copies
        self._errors = (InvalidPointError, NoPathError)
        self._fields: dict[tuple, object] = {}  # goal -> GeodesicField (the planner keeps only a few)

    @property
    def planner_space(self):
        """herd_planner's FreeSpace of the raster."""
        if self._shared["free"] is None:
            from herd_planner.roadmap import FreeSpace as PlannerSpace

            self._shared["free"] = PlannerSpace.from_occupancy(self.space.blocked.astype(np.uint8),
                                                               self.space.resolution, self.space.origin)
        return self._shared["free"]

    @property
    def planner(self):
        """The in-process herd_planner Planner of the raster (built on first use)."""
        if self._shared["planner"] is None:
            from herd_planner.geodesic import Planner

            self._shared["planner"] = Planner(self.planner_space, self.planner_params)
        return self._shared["planner"]

    def with_field(self, published) -> "PlannerRoadmap":
        """A copy whose milestones to ``published``'s goal come from that field (a
        herd_sim.planning.PlannerField of this raster, the planner node's); ValueError naming both
        parameter sets when its planner parameters differ from ``planner_params``, or when it
        does not fit this raster."""
        from herd_planner.field_io import field_from_published, params_differences, params_from_info

        diff = params_differences(params_from_info(published.info), self.planner_params)
        if diff:
            raise ValueError("the planner node's field has other planner parameters than this rule's (herd_planner "
                             "planner.yaml): " + ", ".join(f"{k} = {a!r} (planner node) vs {b!r} (planner.yaml)"
                                                          for k, (a, b) in diff.items()))
        field = field_from_published(published, self.planner_space)
        copy = object.__new__(PlannerRoadmap)
        copy.__dict__.update(self.__dict__)
        copy._fields = {(float(field.goal[0]), float(field.goal[1])): field}
        return copy

    def path(self, start, goal) -> np.ndarray | None:
        return self.lattice.path(start, goal)

    def milestones(self, point, goal, distance: float) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(point, dtype=np.float64).reshape(2)
        g = np.asarray(goal, dtype=np.float64).reshape(2)
        if self.space.segment_free(p, g, self.lattice.params.edge_clearance)[0]:
            return g.copy(), g.copy()  # the goal in sight: the path is [point, goal]
        key = (float(g[0]), float(g[1]))
        field = self._fields.get(key)
        if field is None:
            field = self._fields[key] = self.planner.field(g)
            while len(self._fields) > 64:
                self._fields.pop(next(iter(self._fields)))
        try:
            m1, m2 = field.milestones(p, distance)
            return np.asarray(m1, dtype=np.float64), np.asarray(m2, dtype=np.float64)
        except self._errors:
            return self.lattice.milestones(p, g, distance)


ROADMAPS = ("planner", "lattice")


def roadmap_for(space: FreeSpace, params: NavigationParams) -> RoadmapQuery:
    """The roadmap ``params.roadmap`` for ``space``, built once per raster object and parameters
    and kept as long as the raster (``FreeSpace.derived``): a fixed scene is built once per
    process, a random one once for every controller run on it, whatever the number of episodes."""
    lkey = (params.roadmap_spacing, params.node_clearance, params.edge_clearance,
            params.preferred_clearance, params.clearance_cost)
    lattice = space.derived(("lattice",) + lkey, lambda: LatticeRoadmap(space, params))
    if params.roadmap == "lattice":
        return lattice
    return space.derived(("planner",) + lkey, lambda: PlannerRoadmap(space, lattice))
