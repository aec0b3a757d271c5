"""Geodesic distance to a goal over the roadmap, paths, sub-goals and rule-based milestones.

No rclpy. Units: px (1 m = 5 px), origin bottom-left, y up.

Per goal, ``GeodesicField`` runs one dijkstra from the goal over the roadmap (the goal joined to
every milestone it sees at the clearance) and then precomputes, on a square lattice of spacing
``field_resolution`` covering the map, each lattice point's *anchor*: the milestone (or the goal)
``a`` minimising ``|x - a| + dist(a)`` among those within ``visibility_radius`` that ``x`` sees
(the goal from any distance). A query point ``q`` reads its nearest lattice point and returns

    distance(q) = |q - a| + dist(a)        path(q) = [q, a, next(a), ..., goal]

so the distance is the length of the returned path, never less than the Euclidean distance to
the goal, and exactly the Euclidean distance when the lattice point's anchor is the goal (the goal
in line of sight, as the paper prescribes). A query costs a few list lookups (~2-5 us); a batch
``(M, 2)`` is vectorized.

How "sees" is decided: each milestone's visibility polygon is traced by sphere-traced rays on the
clearance raster and filled on the lattice (a fast, approximate filter); the chosen anchor is then
verified exactly (a sphere-traced segment check) with the clearance required to rise from ``c`` at
the anchor to ``c + h sqrt(2)/2`` at the lattice point, h the lattice spacing. That margin covers
every query point whose nearest lattice point this is, so the whole returned path of such a point
keeps the clearance ``c`` (status CERTIFIED). Lattice points the filter misses try their nearest
milestones and the goal with exact checks; points closer than the margin to an obstacle get their
first leg checked at their own clearance only (status RELAXED), or, failing every direct
connection, a first leg to the nearest connected lattice point (a "via" point).

Sub-goal (for the DQN reward and the local view): let a be q's anchor. If ``|q - a| > lookahead``
the sub-goal is the point at ``lookahead`` along q -> a. Otherwise it is the farthest vertex of
the path, walking a, next(a), ... while each vertex lies within ``lookahead`` of the lattice point
and is seen from it (verified like the anchor), so it is visible from q (CERTIFIED points: at the
clearance) and at most ``lookahead + h sqrt(2)`` away (the lattice point answering for q is
within ``h sqrt(2)`` of it).

Milestones (rule-based controllers, FACTS.md): walking the path's vertices after q in order,
M1 = the first vertex farther than ``milestone_distance`` (25 px = 5 m) from q, the goal if none;
M2 = the first vertex after M1 farther than ``milestone_distance`` from M1, the goal if none.
Distances here are Euclidean (straight-line from q, resp. M1), which keeps M1 at least 5 m away.

Serialisation: ``field.tables()`` gives everything the queries read as plain arrays
(:class:`FieldTables`: the lattice tables and the roadmap chain), and
``GeodesicField.from_tables(tables, free)`` rebuilds a read-only field from them that answers
every query with the same code on the same float64 tables, hence bit for bit as the original.
The planner node publishes these tables (``herd_planner.field_io``) so that controllers query
locally what the node computed.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from herd_planner.errors import InvalidPointError, NoPathError
from herd_planner.params import PlannerParams
from herd_planner.roadmap import FreeSpace, Roadmap, build_roadmap

# Lattice point status (``query_batch`` returns it per point).
BLOCKED = 0  #: inside an obstacle or outside the map: InvalidPointError
UNREACHABLE = 1  #: no path to the goal at the clearance: NoPathError
RELAXED = 2  #: path found; its first leg keeps only the point's own (smaller) clearance
CERTIFIED = 3  #: the whole path keeps the clearance for every query point of this lattice cell

_FILL_SHIFT = 4  # cv2.fillPoly sub-pixel bits
_RAY_MAX_ITER = 48  # visibility-polygon rays still undecided stop there (conservative)


@dataclass(frozen=True, eq=False)
class FieldTables:
    """A geodesic field as plain arrays and numbers: what its queries read (``GeodesicField.tables``,
    ``GeodesicField.from_tables``). Lattice tables are flat, row-major over ``shape`` (rows along
    y), lattice point ``(i, j)`` at ``origin + (j, i) * resolution``; the chain tables are indexed
    by roadmap node, the last entry being the goal."""

    goal: np.ndarray  #: (2,) px
    params: PlannerParams  #: of the field (lookahead, milestone_distance are read)
    clearance: float  #: px (error messages, certified_clearance)
    resolution: float  #: lattice spacing px
    shape: tuple  #: (rows, cols) of the lattice
    origin: np.ndarray  #: (2,) px, lattice point (0, 0) = the free space's origin
    extent: np.ndarray  #: (2,) px, the free space's width and height
    first: np.ndarray  #: (M, 2) first path point after the query point (anchor or via point); NaN if none
    rest: np.ndarray  #: (M,) px path length from ``first`` to the goal; inf if none
    sub: np.ndarray  #: (M, 2) sub-goal of the lattice point
    status: np.ndarray  #: (M,) int8 BLOCKED, UNREACHABLE, RELAXED, CERTIFIED
    node: np.ndarray  #: (M,) int64 anchor roadmap node (index N = the goal; -1 none)
    via: np.ndarray  #: (M,) bool: ``first`` is a via lattice point
    nodes: np.ndarray  #: (N + 1, 2) roadmap node coordinates, the goal last
    node_distance: np.ndarray  #: (N + 1,) px geodesic distance of each node to the goal
    pred: np.ndarray  #: (N + 1,) int64 next node towards the goal (negative: none)
    build_time_s: float = 0.0


class GeodesicField:
    """Geodesic distance, path, sub-goal and milestones to one goal (see the module docstring).

    Build: ``GeodesicField(roadmap, goal)``; ~0.1-0.3 s for 500 milestones on a 250 px map at
    1 px spacing. Raises InvalidPointError when the goal is NaN, outside or inside an obstacle.

    Attributes:
        goal ``(2,)`` px; roadmap; params; node_distance ``(N + 1,)`` px (index N = the goal,
        inf = not connected); lattice ``(rows, cols)`` shape; resolution px; build_time_s; stats.
    """

    def __init__(self, roadmap: Roadmap, goal, params: PlannerParams | None = None):
        t0 = time.perf_counter()
        self.roadmap = roadmap
        self.params = params or roadmap.params
        free = roadmap.free
        self.free = free
        g = free.check_point(goal, "goal")
        if free.clearance_tight(g)[0] <= free.start_margin:
            raise InvalidPointError(f"goal ({g[0]:.3f}, {g[1]:.3f}) is within the map resolution of an obstacle",
                                    "goal", "in_obstacle")
        self.goal = g
        c = roadmap.clearance
        self.clearance = c
        self.lookahead = self.params.lookahead
        self.milestone_distance = self.params.milestone_distance
        h = self.params.field_resolution
        self.resolution = h
        self.margin = h * math.sqrt(0.5)
        self.stats: dict = {}

        # 1. the goal joined to every milestone it sees; one dijkstra from the goal.
        n = roadmap.n_nodes
        self._n = n
        c_goal = roadmap.own_clearance(g)
        self._c_goal = c_goal
        nodes = np.vstack([roadmap.points, g[None]])  # index n = the goal
        self._nodes = nodes
        sees = free.segments_clear(np.broadcast_to(g, (n, 2)), roadmap.points, c_goal, c)
        gi = np.flatnonzero(sees)
        gd = np.hypot(*(roadmap.points[gi] - g).T)
        extra = sparse.csr_matrix((np.concatenate([gd, gd]), (np.concatenate([np.full(gi.size, n), gi]),
                                                              np.concatenate([gi, np.full(gi.size, n)]))),
                                  shape=(n + 1, n + 1))
        graph = sparse.block_diag([roadmap.graph, sparse.csr_matrix((1, 1))], format="csr") + extra
        dist, pred = csgraph.dijkstra(graph, directed=True, indices=n, return_predecessors=True)
        self.node_distance = dist
        self._pred = pred
        self._pred_list = pred.tolist()
        node_c = np.append(np.full(n, c), c_goal)  # required clearance at each node's end of a leg
        self._node_c = node_c
        self.stats["goal_edges"] = int(gi.size)
        self.stats["reachable_nodes"] = int(np.isfinite(dist[:n]).sum())

        # 2. the lattice: points, their own clearance, the start clearance of their first leg.
        ox, oy = free.origin
        cols = int(math.ceil(free.width / h)) + 1
        rows = int(math.ceil(free.height / h)) + 1
        self.shape = (rows, cols)
        self._rows, self._cols = rows, cols
        self._ox, self._oy, self._inv = float(ox), float(oy), 1.0 / h
        jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
        lat = np.stack([ox + jj.ravel() * h, oy + ii.ravel() * h], axis=1)
        self._lattice = lat
        inside = free.inside(lat)
        value = np.where(inside, free.value_at(lat), -np.inf)
        lb = free.clearance_tight(lat)
        # First legs start at c + margin (certified) or at the point's own clearance (relaxed).
        c_start = np.minimum(c + self.margin, lb - free.start_margin)
        certifiable = lb - free.start_margin >= c + self.margin
        usable = inside & (value > 0.0)
        m = lat.shape[0]
        status = np.where(usable, UNREACHABLE, BLOCKED).astype(np.int8)
        anchor = np.full(m, -1, dtype=np.int64)
        best = np.full(m, np.inf)

        # 3. visibility polygons (filter), milestones then the goal, on the lattice.
        reach = np.flatnonzero(np.isfinite(dist[:n]))
        win_half = int(math.ceil(self.params.visibility_radius / h)) + 1
        self._win = 2 * win_half + 1
        masks = np.zeros((n, self._win, self._win), dtype=np.uint8)
        win_origin = np.zeros((n, 2), dtype=np.int64)  # (row, col) of each window's corner
        t_rays = time.perf_counter()
        if reach.size:
            k = self.params.node_rays
            ang = 2.0 * np.pi * np.arange(k) / k
            dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            # A filter only (exact checks follow): the cheaper bound and a short iteration cap.
            lens = free.trace(np.repeat(nodes[reach], k, axis=0), np.tile(dirs, (reach.size, 1)),
                              self.params.visibility_radius, c, max_iter=_RAY_MAX_ITER,
                              tight=False).reshape(reach.size, k)
            self.stats["rays_s"] = time.perf_counter() - t_rays
            t_fill = time.perf_counter()
            shrink = 0.5 * h  # rasterisation slop; exact checks follow
            # Selection cost |x - a| + dist(a), exact, over each milestone's window.
            pad = 1  # keep window writes inside a padded copy of the lattice
            big = win_half + pad
            best_p = np.full((rows + 2 * big, cols + 2 * big), np.inf)
            best_p[big:big + rows, big:big + cols] = np.where(usable.reshape(rows, cols), np.inf, -np.inf)
            anchor_p = np.full(best_p.shape, -1, dtype=np.int64)
            off = (np.arange(self._win) - win_half) * h
            scale = float(1 << _FILL_SHIFT)
            for r, lengths in zip(reach, lens):
                px, py = nodes[r]
                ci, cj = int(round((py - oy) / h)), int(round((px - ox) / h))
                i0, j0 = ci - win_half, cj - win_half
                win_origin[r] = (i0, j0)
                rr = np.maximum(lengths - shrink, 0.0)
                poly = np.stack([(px - ox) / h - j0 + rr * dirs[:, 0] / h, (py - oy) / h - i0 + rr * dirs[:, 1] / h], 1)
                cv2.fillPoly(masks[r], [np.round(poly * scale).astype(np.int32)], 1, cv2.LINE_8, _FILL_SHIFT)
                sl = (slice(i0 + big, i0 + big + self._win), slice(j0 + big, j0 + big + self._win))
                ddx = off + (ox + cj * h - px)
                ddy = off + (oy + ci * h - py)
                cost = np.sqrt(ddy[:, None] ** 2 + ddx[None, :] ** 2) + dist[r]
                better = masks[r].view(bool) & (cost < best_p[sl])
                np.copyto(best_p[sl], cost, where=better)
                np.copyto(anchor_p[sl], r, where=better)
            best2d = best.reshape(rows, cols)
            best2d[...] = best_p[big:big + rows, big:big + cols]
            best2d[~usable.reshape(rows, cols)] = np.inf
            anchor[...] = anchor_p[big:big + rows, big:big + cols].ravel()
            self.stats["fill_s"] = time.perf_counter() - t_fill
        self._masks = masks
        self._win_origin = win_origin
        # The goal: seen from anywhere; its straight distance always wins where it is seen.
        kg = self.params.goal_rays
        ang = 2.0 * np.pi * np.arange(kg) / kg
        gdirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        diag = float(np.hypot(free.width, free.height))
        glen = free.trace(np.broadcast_to(g, (kg, 2)), gdirs, diag, c_goal, c_goal)
        gmask = np.zeros((rows, cols), dtype=np.uint8)
        rr = np.maximum(glen - 0.5 * h, 0.0)
        poly = np.stack([(g[0] - ox) / h + rr * gdirs[:, 0] / h, (g[1] - oy) / h + rr * gdirs[:, 1] / h], 1)
        cv2.fillPoly(gmask, [np.round(poly * float(1 << _FILL_SHIFT)).astype(np.int32)], 1, cv2.LINE_8, _FILL_SHIFT)
        self._goal_mask = gmask.ravel().astype(bool)
        seen = self._goal_mask & usable
        anchor[seen] = n
        best[seen] = np.hypot(*(lat[seen] - g).T)

        # 4. exact check of each anchor; misses try their nearest milestones and the goal.
        t_ver = time.perf_counter()
        cand = np.flatnonzero(anchor >= 0)
        ok = free.segments_clear(lat[cand], nodes[anchor[cand]], c_start[cand], node_c[anchor[cand]])
        anchor[cand[~ok]] = -1
        best[cand[~ok]] = np.inf
        self.stats["filter_hits"] = int(ok.sum())
        self.stats["filter_misses"] = int((~ok).sum())
        todo = np.flatnonzero(usable & (anchor < 0))
        if todo.size:
            self._fallback_direct(todo, reach, lat, c_start, anchor, best)
        self.stats["verify_s"] = time.perf_counter() - t_ver
        direct = anchor >= 0
        status[direct] = np.where(certifiable[direct], CERTIFIED, RELAXED)

        # 5. still unconnected usable points: a first leg to the nearest connected lattice point.
        first = np.full((m, 2), np.nan)
        rest = np.full(m, np.inf)
        node = np.full(m, -1, dtype=np.int64)
        first[direct] = nodes[anchor[direct]]
        rest[direct] = dist[anchor[direct]]
        node[direct] = anchor[direct]
        via = np.zeros(m, dtype=bool)
        todo = np.flatnonzero(usable & ~direct)
        if todo.size and direct.any():
            near = ndimage.distance_transform_edt(~direct.reshape(rows, cols), return_distances=False,
                                                  return_indices=True)
            y = near[0].ravel()[todo] * cols + near[1].ravel()[todo]
            ok = free.segments_clear(lat[todo], lat[y], c_start[todo], np.minimum(c_start[y], c_start[todo]))
            x_ok, y_ok = todo[ok], y[ok]
            first[x_ok] = lat[y_ok]
            node[x_ok] = anchor[y_ok]
            rest[x_ok] = np.hypot(*(lat[y_ok] - nodes[anchor[y_ok]]).T) + dist[anchor[y_ok]]
            status[x_ok] = RELAXED
            via[x_ok] = True
            self._via_source = (x_ok, y_ok)
        else:
            self._via_source = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

        # 6. sub-goals.
        t_sub = time.perf_counter()
        sub = first.copy()
        self._subgoals(np.flatnonzero(direct), lat, c_start, node, sub)
        x_ok, y_ok = self._via_source
        if x_ok.size:
            target = sub[y_ok]
            leg = first[y_ok] - lat[y_ok]
            leg_len = np.hypot(*leg.T)
            far = leg_len > self.lookahead
            target[far] = lat[y_ok][far] + leg[far] * (self.lookahead / leg_len[far])[:, None]
            beyond = np.hypot(*(target - lat[x_ok]).T) > self.lookahead  # keep it within reach of x
            target[beyond] = lat[y_ok][beyond]
            ok = free.segments_clear(lat[x_ok], target, c_start[x_ok], np.minimum(c_start[x_ok], c_start[y_ok]))
            sub[x_ok] = np.where(ok[:, None], target, lat[y_ok])
        self.stats["subgoal_s"] = time.perf_counter() - t_sub

        self._install(status, first, rest, sub, node, via)
        del self._masks, self._win_origin, self._goal_mask, self._lattice, self._via_source
        counts = np.bincount(status, minlength=4)
        self.stats.update({"blocked": int(counts[BLOCKED]), "unreachable": int(counts[UNREACHABLE]),
                           "relaxed": int(counts[RELAXED]), "certified": int(counts[CERTIFIED]),
                           "via": int(via.sum())})
        self.build_time_s = time.perf_counter() - t0

    def _install(self, status, first, rest, sub, node, via) -> None:
        """The query tables, all that the queries read besides the roadmap chain and the free
        space: numpy for batches, memoryviews of the same buffers for single queries
        (list-speed scalar reads without a per-field copy as Python objects)."""
        self.status = status
        self._first = first
        self._rest = rest
        self._sub = sub
        self._node = node
        self._via = via
        table = np.ascontiguousarray(np.column_stack([first, rest, sub]))  # fx fy rest sx sy
        self._table = table
        self._tbl = memoryview(table.reshape(-1))
        self._status_mv = memoryview(status)
        self._node_mv = memoryview(node)
        self._via_mv = memoryview(via.view(np.int8))
        self._chains: dict[int, np.ndarray] = {}

    # -- serialisation --------------------------------------------------------------------
    def tables(self) -> "FieldTables":
        """Everything the queries (``query_batch``, ``query``, ``distance``, ``path``,
        ``milestones``, ...) read, as plain arrays and numbers (no copies: do not modify)."""
        return FieldTables(
            goal=self.goal, params=self.params, clearance=float(self.clearance), resolution=float(self.resolution),
            shape=(int(self._rows), int(self._cols)), origin=np.array([self._ox, self._oy]),
            extent=np.array([float(self.free.width), float(self.free.height)]),
            first=self._first, rest=self._rest, sub=self._sub, status=self.status, node=self._node, via=self._via,
            nodes=self._nodes, node_distance=self.node_distance, pred=np.asarray(self._pred_list, dtype=np.int64),
            build_time_s=float(getattr(self, "build_time_s", 0.0)))

    @classmethod
    def from_tables(cls, tables: "FieldTables", free: FreeSpace) -> "GeodesicField":
        """A read-only field answering from ``tables`` (another field's :meth:`tables`, e.g. as
        published by the planner node): the same query code on the same float64 tables, so every
        answer is bit-identical to the original's. ``free`` is the FreeSpace of the raster the
        field was built on (the queries read only its extent and which of its cells are free);
        ValueError when its extent differs from the field's or the tables are inconsistent.
        ``roadmap`` is None and nothing can be rebuilt from it."""
        t = tables
        rows, cols = (int(v) for v in t.shape)
        m, n1 = rows * cols, int(np.shape(t.nodes)[0])
        extent = (float(free.origin[0]), float(free.origin[1]), float(free.width), float(free.height))
        want = (float(t.origin[0]), float(t.origin[1]), float(t.extent[0]), float(t.extent[1]))
        if extent != want:
            raise ValueError(f"the free space spans (x, y, width, height) = {extent}, the field {want}")
        for name, arr, shape in (("first", t.first, (m, 2)), ("rest", t.rest, (m,)), ("sub", t.sub, (m, 2)),
                                 ("status", t.status, (m,)), ("node", t.node, (m,)), ("via", t.via, (m,)),
                                 ("nodes", t.nodes, (n1, 2)), ("node_distance", t.node_distance, (n1,)),
                                 ("pred", t.pred, (n1,))):
            if np.shape(arr) != shape:
                raise ValueError(f"field table {name} has shape {np.shape(arr)}, expected {shape}")
        if n1 < 1:
            raise ValueError("field tables have no roadmap chain (at least the goal)")
        node = np.ascontiguousarray(t.node, dtype=np.int64)
        pred = np.ascontiguousarray(t.pred, dtype=np.int64)
        if np.any(node >= n1) or np.any(pred >= n1):
            raise ValueError(f"field tables name roadmap nodes beyond the chain's {n1}")
        self = cls.__new__(cls)
        self.roadmap = None
        self.params = t.params
        self.free = free
        self.goal = np.array(t.goal, dtype=np.float64).reshape(2)
        self.clearance = float(t.clearance)
        self.lookahead = self.params.lookahead
        self.milestone_distance = self.params.milestone_distance
        self.resolution = float(t.resolution)
        self.margin = self.resolution * math.sqrt(0.5)
        self.stats = {}
        self._n = n1 - 1
        self._nodes = np.ascontiguousarray(t.nodes, dtype=np.float64)
        self.node_distance = np.ascontiguousarray(t.node_distance, dtype=np.float64)
        self._pred = pred
        self._pred_list = pred.tolist()
        self.shape = (rows, cols)
        self._rows, self._cols = rows, cols
        self._ox, self._oy, self._inv = float(t.origin[0]), float(t.origin[1]), 1.0 / self.resolution
        self._install(np.ascontiguousarray(t.status, dtype=np.int8), np.ascontiguousarray(t.first, dtype=np.float64),
                      np.ascontiguousarray(t.rest, dtype=np.float64), np.ascontiguousarray(t.sub, dtype=np.float64),
                      node, np.ascontiguousarray(t.via, dtype=bool))
        counts = np.bincount(self.status, minlength=4)
        self.stats.update({"blocked": int(counts[BLOCKED]), "unreachable": int(counts[UNREACHABLE]),
                           "relaxed": int(counts[RELAXED]), "certified": int(counts[CERTIFIED]),
                           "via": int(self._via.sum())})
        self.build_time_s = float(t.build_time_s)
        return self

    # -- build helpers --------------------------------------------------------------------
    def _fallback_direct(self, todo, reach, lat, c_start, anchor, best) -> None:
        """Lattice points without a verified anchor: the goal and the nearest reachable
        milestones, cheapest first, each checked exactly; the first that passes wins."""
        n, nodes, dist = self._n, self._nodes, self.node_distance
        k = min(self.params.fallback_neighbors, reach.size)
        cand = np.full((todo.size, k + 1), n, dtype=np.int64)  # column 0: the goal
        if k:
            _, idx = cKDTree(nodes[reach]).query(lat[todo], k=k)
            cand[:, 1:] = reach[np.asarray(idx).reshape(todo.size, k)]
        cost = np.hypot(*(lat[todo][:, None, :] - nodes[cand]).transpose(2, 0, 1)) + dist[cand]
        order = np.argsort(cost, axis=1, kind="stable")
        cand = np.take_along_axis(cand, order, axis=1)
        cost = np.take_along_axis(cost, order, axis=1)
        rows = np.arange(todo.size)
        for col in range(k + 1):
            if rows.size == 0:
                break
            x = todo[rows]
            a = cand[rows, col]
            ok = self.free.segments_clear(lat[x], nodes[a], c_start[x], self._node_c[a])
            anchor[x[ok]] = a[ok]
            best[x[ok]] = cost[rows[ok], col]
            rows = rows[~ok]
        self.stats["fallback_points"] = int(todo.size)
        self.stats["fallback_failed"] = int(rows.size)

    def _seen_filter(self, vertex: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Visibility-polygon test (approximate): lattice points x in the polygon of vertex."""
        out = np.zeros(x.size, dtype=bool)
        is_goal = vertex == self._n
        out[is_goal] = self._goal_mask[x[is_goal]]
        sel = np.flatnonzero(~is_goal)
        if sel.size:
            v = vertex[sel]
            i, j = np.divmod(x[sel], self._cols)
            wi = i - self._win_origin[v, 0]
            wj = j - self._win_origin[v, 1]
            inwin = (wi >= 0) & (wi < self._win) & (wj >= 0) & (wj < self._win)
            hit = np.zeros(sel.size, dtype=bool)
            hit[inwin] = self._masks[v[inwin], wi[inwin], wj[inwin]].astype(bool)
            out[sel] = hit
        return out

    def _subgoals(self, pts_idx, lat, c_start, node, sub) -> None:
        """Per lattice point: the farthest chain vertex within lookahead that it sees."""
        if pts_idx.size == 0:
            return
        pred, nodes, L = self._pred, self._nodes, self.lookahead
        a = node[pts_idx]
        near = np.hypot(*(lat[pts_idx] - nodes[a]).T) <= L
        x = pts_idx[near]
        hist = [a[near]]  # hist[s][r]: chain vertex reached after s steps
        steps = np.zeros(x.size, dtype=np.int64)
        rows = np.arange(x.size)
        cur = hist[0].copy()
        while rows.size:
            nxt = pred[cur[rows]]
            nxt_ok = nxt >= 0
            rows, nxt = rows[nxt_ok], nxt[nxt_ok]
            close = np.hypot(*(lat[x[rows]] - nodes[nxt]).T) <= L
            rows, nxt = rows[close], nxt[close]
            seen = self._seen_filter(nxt, x[rows])
            rows, nxt = rows[seen], nxt[seen]
            if rows.size == 0:
                break
            layer = hist[-1].copy()
            layer[rows] = nxt
            hist.append(layer)
            cur[rows] = nxt
            steps[rows] += 1
        # Exact check; step back along the chain where it fails (step 0, the anchor, is verified).
        todo = np.flatnonzero(steps > 0)
        chosen = cur.copy()
        stacked = np.stack(hist)
        while todo.size:
            v = stacked[steps[todo], todo]
            ok = self.free.segments_clear(lat[x[todo]], nodes[v], c_start[x[todo]], self._node_c[v])
            chosen[todo[ok]] = v[ok]
            todo = todo[~ok]
            steps[todo] -= 1
            done = steps[todo] == 0
            chosen[todo[done]] = hist[0][todo[done]]
            todo = todo[~done]
        sub[x] = nodes[chosen]

    @property
    def certified_clearance(self) -> float:
        """Points whose true clearance exceeds this (px) get CERTIFIED answers as a rule: their
        lattice point can start a first leg at ``clearance + margin``."""
        return self.clearance + self.margin + self.free.start_margin + self.free.slack

    # -- queries --------------------------------------------------------------------------
    def _cell(self, x: float, y: float, role: str) -> int:
        """Flat lattice index of the usable lattice point answering for (x, y); raises
        InvalidPointError / NoPathError with the point in the message."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InvalidPointError(f"{role} ({x}, {y}) is not finite", role, "not_finite")
        free = self.free
        ox, oy = self._ox, self._oy
        if not (ox <= x <= ox + free.width and oy <= y <= oy + free.height):
            raise InvalidPointError(f"{role} ({x:.3f}, {y:.3f}) is outside the map [{ox:.3f}, {ox + free.width:.3f}] x "
                                    f"[{oy:.3f}, {oy + free.height:.3f}]", role, "outside_map")
        u, v = (x - ox) * self._inv, (y - oy) * self._inv
        k = int(v + 0.5) * self._cols + int(u + 0.5)
        st = self._status_mv[k]
        if st >= RELAXED:
            return k
        if free.lb_scalar(x, y) + free.slack <= 0.0:
            raise InvalidPointError(f"{role} ({x:.3f}, {y:.3f}) is inside an obstacle", role, "in_obstacle")
        # The point is free but its nearest lattice point is not: try the other 3 around it.
        j0, i0 = int(u), int(v)
        best, best_d = -1, math.inf
        for di in (0, 1):
            for dj in (0, 1):
                i, j = min(i0 + di, self._rows - 1), min(j0 + dj, self._cols - 1)
                kk = i * self._cols + j
                if self._status_mv[kk] >= RELAXED:
                    d = (u - j) ** 2 + (v - i) ** 2
                    if d < best_d:
                        best, best_d = kk, d
        if best >= 0:
            return best
        if st == BLOCKED:
            raise InvalidPointError(f"{role} ({x:.3f}, {y:.3f}) is inside an obstacle (at the field resolution "
                                    f"{self.resolution} px)", role, "in_obstacle")
        raise NoPathError(f"no path at clearance {self.clearance} px from {role} ({x:.3f}, {y:.3f}) to the goal "
                          f"({self.goal[0]:.3f}, {self.goal[1]:.3f})")

    def distance(self, point) -> float:
        """Geodesic distance (px) from ``point`` ``(2,)`` to the goal; raises InvalidPointError
        or NoPathError."""
        x, y = float(point[0]), float(point[1])
        k = 5 * self._cell(x, y, "query")
        t = self._tbl
        return math.hypot(x - t[k], y - t[k + 1]) + t[k + 2]

    def query(self, point) -> tuple[float, np.ndarray]:
        """``(distance px, sub-goal (2,) px)`` for one point: the DQN reward's call."""
        x, y = float(point[0]), float(point[1])
        k = 5 * self._cell(x, y, "query")
        t = self._tbl
        fx, fy = t[k], t[k + 1]
        d = math.hypot(x - fx, y - fy)
        L = self.lookahead
        if d > L:
            s = L / d
            return d + t[k + 2], np.array([x + (fx - x) * s, y + (fy - y) * s])
        return d + t[k + 2], np.array([t[k + 3], t[k + 4]])

    def subgoal(self, point) -> np.ndarray:
        """Sub-goal ``(2,)`` px for ``point`` (see the module docstring)."""
        return self.query(point)[1]

    def goal_visible(self, point) -> bool:
        """True when the answer for ``point`` is the straight segment to the goal."""
        k = self._cell(float(point[0]), float(point[1]), "query")
        return self._node_mv[k] == self._n and not self._via_mv[k]

    def query_batch(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorized query of points ``(M, 2)`` px (batched environments).

        Returns distance ``(M,)`` px, sub-goal ``(M, 2)`` px and status ``(M,)`` int8 (BLOCKED,
        UNREACHABLE, RELAXED, CERTIFIED). Never raises for bad points: BLOCKED (NaN, outside,
        inside an obstacle) and UNREACHABLE entries get distance inf and sub-goal NaN.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        free = self.free
        with np.errstate(invalid="ignore"):
            ok = (np.isfinite(p).all(axis=1) & (p[:, 0] >= self._ox) & (p[:, 0] <= self._ox + free.width)
                  & (p[:, 1] >= self._oy) & (p[:, 1] <= self._oy + free.height))
        u = np.where(ok, (p[:, 0] - self._ox) * self._inv, 0.0)
        v = np.where(ok, (p[:, 1] - self._oy) * self._inv, 0.0)
        k = np.floor(v + 0.5).astype(np.int64) * self._cols + np.floor(u + 0.5).astype(np.int64)
        st = np.where(ok, self.status[k], BLOCKED).astype(np.int8)
        bad = np.flatnonzero(ok & (st < RELAXED))
        if bad.size:  # free points whose nearest lattice point is not usable: the other 3 corners
            pfree = free.value_at(p[bad]) > 0.0
            bad = bad[pfree]
            j0, i0 = np.floor(u[bad]).astype(np.int64), np.floor(v[bad]).astype(np.int64)
            best_d = np.full(bad.size, np.inf)
            for di in (0, 1):
                for dj in (0, 1):
                    i = np.minimum(i0 + di, self._rows - 1)
                    j = np.minimum(j0 + dj, self._cols - 1)
                    kk = i * self._cols + j
                    good = self.status[kk] >= RELAXED
                    d = (u[bad] - j) ** 2 + (v[bad] - i) ** 2
                    take = good & (d < best_d)
                    best_d[take] = d[take]
                    k[bad[take]] = kk[take]
                    st[bad[take]] = self.status[kk[take]]
        good = st >= RELAXED
        first = self._first[k]
        vec = first - p
        d = np.sqrt(np.sum(vec * vec, axis=1))
        dist = np.where(good, d + self._rest[k], np.inf)
        L = self.lookahead
        far = d > L
        scale = np.where(far, L / np.where(far, d, 1.0), 0.0)
        sub = np.where(far[:, None], p + vec * scale[:, None], self._sub[k])
        sub[~good] = np.nan
        return dist, sub, st

    def status_at(self, point) -> int:
        """Status of the answer for ``point`` (CERTIFIED, RELAXED; raises otherwise)."""
        return self._status_mv[self._cell(float(point[0]), float(point[1]), "query")]

    def lead_legs(self, point) -> int:
        """Legs of ``path(point)`` before its first roadmap vertex (1, or 2 with a via point);
        the legs after it are roadmap edges or the goal's connections, clear at the clearance."""
        return 2 if self._via_mv[self._cell(float(point[0]), float(point[1]), "query")] else 1

    def _chain(self, node: int) -> np.ndarray:
        chain = self._chains.get(node)
        if chain is None:
            seq = [node]
            while seq[-1] != self._n:
                seq.append(self._pred_list[seq[-1]])
            chain = self._nodes[seq]
            if len(self._chains) < 4096:
                self._chains[node] = chain
        return chain

    def path(self, point, role: str = "query") -> np.ndarray:
        """Path ``(K, 2)`` px: the point, [a via point,] the anchor, ... the goal.

        Its length equals ``distance(point)``. ``role`` names the point in error messages."""
        x, y = float(point[0]), float(point[1])
        k = self._cell(x, y, role)
        head = [(x, y), (self._tbl[5 * k], self._tbl[5 * k + 1])] if self._via_mv[k] else [(x, y)]
        return np.vstack([np.array(head), self._chain(self._node_mv[k])])

    def milestones(self, point, distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rule-based milestones ``(M1 (2,), M2 (2,))`` px for ``point`` (module docstring);
        ``distance`` px overrides ``milestone_distance``."""
        pts = self.path(point)
        q, rest = pts[0], pts[1:]
        md2 = (self.milestone_distance if distance is None else float(distance)) ** 2
        d1 = np.sum((rest - q) ** 2, axis=1)
        hit = np.flatnonzero(d1 > md2)
        if hit.size == 0:
            return self.goal.copy(), self.goal.copy()
        i1 = int(hit[0])
        m1 = rest[i1]
        after = rest[i1 + 1:]
        hit2 = np.flatnonzero(np.sum((after - m1) ** 2, axis=1) > md2)
        m2 = after[int(hit2[0])] if hit2.size else self.goal
        return m1.copy(), m2.copy()


class Planner:
    """A roadmap over one map plus geodesic fields for the goals asked (LRU cache).

    ``Planner.from_world(world, params)`` or ``Planner(free_space, params)``; then
    ``planner.field(goal)`` (GeodesicField) and ``planner.plan(start, goal)`` (path ``(K, 2)``).
    """

    def __init__(self, free: FreeSpace, params: PlannerParams | None = None):
        self.params = params or PlannerParams()
        self.free = free
        self.roadmap = build_roadmap(free, self.params)
        self._fields: OrderedDict[tuple, GeodesicField] = OrderedDict()

    @classmethod
    def from_world(cls, world, params: PlannerParams | None = None) -> "Planner":
        return cls(FreeSpace.from_world(world), params)

    def field(self, goal) -> GeodesicField:
        g = np.asarray(goal, dtype=np.float64).reshape(-1)
        key = tuple(g.tolist())
        f = self._fields.get(key)
        if f is None:
            f = GeodesicField(self.roadmap, g, self.params)
            self._fields[key] = f
            while len(self._fields) > self.params.field_cache:
                self._fields.popitem(last=False)
        else:
            self._fields.move_to_end(key)
        return f

    def plan(self, start, goal) -> np.ndarray:
        """Path ``(K, 2)`` px from ``start`` to ``goal`` (InvalidPointError, NoPathError)."""
        s = np.asarray(start, dtype=np.float64).reshape(-1)
        if s.shape != (2,):
            raise InvalidPointError(f"start must be an (x, y) pair, got shape {np.shape(start)}", "start", "not_finite")
        self.free.check_point(s, "start")  # cheap, before a field for a new goal is built
        return self.field(goal).path(s, role="start")

    # The rule controllers' RoadmapQuery protocol (their navigation module): its two calls.
    def path(self, start, goal) -> np.ndarray | None:
        """Path ``(K, 2)`` px from ``start`` to ``goal`` inclusive, or None when there is none
        (unreachable, or a point inside an obstacle / outside / NaN)."""
        try:
            return self.plan(start, goal)
        except (InvalidPointError, NoPathError):
            return None

    def milestones(self, point, goal, distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(M1, M2), each ``(2,)`` px, on the path ``point -> goal`` (GeodesicField.milestones);
        ``distance`` overrides params.milestone_distance. Raises InvalidPointError/NoPathError."""
        return self.field(goal).milestones(point, distance)
