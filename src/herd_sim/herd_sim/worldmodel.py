"""The controllers' world model: a free-space raster with a clearance field.

The rule controllers never look at obstacle polygons. They query one raster model,
:class:`FreeSpace`, built either from a ``herd_sim.world.World`` in-process
(``World.occupancy(1.0)``: 1 px cells, blocked when the cell centre is inside an obstacle) or
from the ``map`` topic's OccupancyGrid in the node (the same raster, published by the simulator),
so that both paths see the same obstacles and behave the same.

Raster conventions (those of ``World.occupancy`` and nav_msgs/OccupancyGrid): ``blocked`` is
``(rows, cols)`` bool, row 0 at the bottom (y = origin y), cell ``(r, c)`` has its centre at
``origin + ((c + 0.5) res, (r + 0.5) res)``. Everything outside the raster is blocked (walls).

Clearance of a point = Euclidean distance from the centre of its cell to the nearest blocked
cell centre, minus half a cell (an estimate of the distance to the obstacle boundary, within
about half a cell of ``World.signed_distance``); negative inside obstacles and outside the map.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from herd_sim import raster_kernel

_CACHE: "OrderedDict[tuple, FreeSpace]" = OrderedDict()
_STEPS: dict[int, np.ndarray] = {}


def _unit_steps(n: int) -> np.ndarray:
    """``linspace(0, 1, n)``, cached."""
    t = _STEPS.get(n)
    if t is None:
        t = _STEPS[n] = np.linspace(0.0, 1.0, n)
    return t

_CACHE_SIZE = 16


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """Raster free-space model (see the module docstring for the conventions).

    Attributes:
        blocked: ``(rows, cols)`` bool, True = obstacle.
        resolution: cell side in px.
        origin: world position ``(2,)`` of the raster's lower-left corner, px.
    """

    blocked: np.ndarray
    resolution: float = 1.0
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        blocked = np.asarray(self.blocked, dtype=bool)
        if blocked.ndim != 2 or min(blocked.shape) < 1:
            raise ValueError(f"blocked must be a non-empty 2-D raster, got shape {blocked.shape}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be positive, got {self.resolution}")
        origin = np.asarray(self.origin, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(origin)):
            raise ValueError(f"origin must be finite, got {origin.tolist()}")
        object.__setattr__(self, "blocked", blocked)
        object.__setattr__(self, "origin", origin)
        # Distance field on the raster padded by one blocked ring (the walls).
        padded = np.ones((blocked.shape[0] + 2, blocked.shape[1] + 2), dtype=bool)
        padded[1:-1, 1:-1] = blocked
        dist = ndimage.distance_transform_edt(~padded)[1:-1, 1:-1] * self.resolution
        clearance = np.where(blocked, -0.5 * self.resolution, dist - 0.5 * self.resolution)
        object.__setattr__(self, "_clearance", clearance)

    # -- constructors ----------------------------------------------------------------------
    @staticmethod
    def from_world(world, resolution: float = 1.0) -> "FreeSpace":
        """The raster of a ``herd_sim`` World (``World.occupancy(resolution)``), cached by geometry."""
        digest = hashlib.sha1()
        for poly in getattr(world, "obstacles", ()):
            digest.update(np.ascontiguousarray(poly, dtype=np.float64).tobytes())
        key = (float(world.width), float(world.height), float(resolution), digest.hexdigest())
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
        # Also kept by the world itself: a batch of more worlds than the cache holds (every
        # controller's episodes of a random scene) still builds each raster, and what is
        # derived from it (roadmaps), once.
        own = getattr(world, "__dict__", {}).setdefault("_free_spaces", {})
        space = own.get(float(resolution))
        if space is None:
            space = own[float(resolution)] = FreeSpace(world.occupancy(resolution) > 0, resolution, np.zeros(2))
        _CACHE[key] = space
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
        return space

    @staticmethod
    def from_occupancy(data, rows: int, cols: int, resolution: float, origin=(0.0, 0.0),
                       threshold: int = 50, unknown_blocked: bool = True) -> "FreeSpace":
        """From OccupancyGrid-style row-major values (0..100, -1 unknown), ``rows x cols``."""
        values = np.asarray(data, dtype=np.int16).reshape(rows, cols)
        blocked = values >= threshold
        if unknown_blocked:
            blocked |= values < 0
        return FreeSpace(blocked, float(resolution), np.asarray(origin, dtype=np.float64))

    def derived(self, key: tuple, build):
        """``build()``, computed once per ``key`` for this raster and kept as long as it lives
        (the controllers' roadmaps of it)."""
        own = self.__dict__.setdefault("_derived", {})
        value = own.get(key)
        if value is None:
            value = own[key] = build()
        return value

    def release_derived(self) -> None:
        """Drop what :meth:`derived` keeps. A roadmap refers to its raster and the raster keeps
        the roadmap: only Python's cyclic collector would free the pair (many MB), episodes
        later; a holder that replaces this raster for good (the controller shell, on a new map)
        calls this so that they go as soon as nothing else uses them."""
        self.__dict__.pop("_derived", None)

    # -- geometry --------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    @property
    def width(self) -> float:
        return self.blocked.shape[1] * self.resolution

    @property
    def height(self) -> float:
        return self.blocked.shape[0] * self.resolution

    @property
    def key(self) -> int:
        """Identity of this raster (for caches keyed by geometry)."""
        return id(self)

    def clearance(self, points) -> np.ndarray:
        """Clearance ``(M,)`` px of points ``(M, 2)`` (or ``(2,)``); negative when blocked/outside/NaN."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 1:  # the controllers' usual query: scalar arithmetic, same values
            return np.array([self.clearance_at(float(pts[0, 0]), float(pts[0, 1]))])
        return self._clearance_xy(pts[:, 0], pts[:, 1])

    def clearance_at(self, x: float, y: float) -> float:
        """Clearance px of the point ``(x, y)`` (what :meth:`clearance` gives for it)."""
        inv = 1.0 / self.resolution
        cx = (x - float(self.origin[0])) * inv
        cy = (y - float(self.origin[1])) * inv
        rows, cols = self.blocked.shape
        if 0.0 <= cx < cols and 0.0 <= cy < rows:  # False for NaN
            return float(self._clearance[int(cy), int(cx)])
        return -self.resolution

    def _clearance_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Clearance at points given as coordinate arrays (any one shape)."""
        inv = 1.0 / self.resolution
        cx = (x - self.origin[0]) * inv
        cy = (y - self.origin[1]) * inv
        rows, cols = self.blocked.shape
        inside = (cx >= 0.0) & (cx < cols) & (cy >= 0.0) & (cy < rows)  # False for NaN
        if inside.all():
            return self._clearance[cy.astype(np.int64), cx.astype(np.int64)]
        out = np.full(cx.shape, -self.resolution)
        out[inside] = self._clearance[cy[inside].astype(np.int64), cx[inside].astype(np.int64)]
        return out

    def is_free(self, points, clearance: float = 0.0) -> np.ndarray:
        """Boolean ``(M,)``: clearance of each point above ``clearance`` px (0 = not blocked)."""
        c = self.clearance(points)
        return c > clearance if clearance > 0 else c >= 0.0

    def segment_free(self, p0, p1, clearance: float = 0.0) -> np.ndarray:
        """Boolean ``(M,)``: every sample (every half cell) of each segment ``p0 -> p1`` is free.

        p0, p1: ``(M, 2)`` or ``(2,)`` px (broadcast against each other). Non-finite ends: False.
        """
        a = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
        if a.shape[0] == 1 and b.shape[0] == 1:
            return np.array([self._one_segment_free(float(a[0, 0]), float(a[0, 1]), float(b[0, 0]),
                                                    float(b[0, 1]), clearance)])
        if a.shape[0] != b.shape[0]:
            a, b = np.broadcast_arrays(a, b)
        if raster_kernel.AVAILABLE:  # the same samples and answers, compiled (raster_kernel)
            return raster_kernel.segments_free(self._clearance, self.origin, self.resolution,
                                               np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
                                               np.ascontiguousarray(b[:, 0]), np.ascontiguousarray(b[:, 1]),
                                               float(clearance))
        return self._segments_free_numpy(a, b, clearance)

    def _segments_free_numpy(self, a: np.ndarray, b: np.ndarray, clearance: float) -> np.ndarray:
        """:meth:`segment_free` of ``(M, 2)`` ends in numpy (without numba, and the reference
        the compiled path is tested against)."""
        d = b - a
        longest = float(np.sqrt(np.max(np.sum(d * d, axis=1))))
        if not np.isfinite(longest):
            ok = np.zeros(a.shape[0], dtype=bool)
            good = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
            if np.any(good):
                ok[good] = self._segments_free_numpy(a[good], b[good], clearance)
            return ok
        n = max(int(longest / (0.5 * self.resolution)) + 2, 2)
        # Segments an end's clearance proves free (see _one_segment_free) need no samples; the
        # others are sampled n times, n set by the longest segment of all, as always.
        lengths = np.sqrt(np.sum(d * d, axis=1))
        floor = max(clearance, 0.0) + lengths + 2.0 * self.resolution
        proven = (self._clearance_xy(a[:, 0], a[:, 1]) > floor) | (self._clearance_xy(b[:, 0], b[:, 1]) > floor)
        if proven.all():
            return proven
        todo = np.flatnonzero(~proven)
        a, d = a[todo], d[todo]
        t = _unit_steps(n)
        # Samples a + t d, x and y apart (the same products and sums as on (M, n, 2) arrays).
        xs = a[:, 0:1] + t * d[:, 0:1]
        ys = a[:, 1:2] + t * d[:, 1:2]
        c = self._clearance_xy(xs, ys)
        # Every sample above the clearance <=> the smallest one is (the values are finite).
        least = c.min(axis=1)
        proven[todo] = least > clearance if clearance > 0 else least >= 0.0
        return proven

    def _one_segment_free(self, ax: float, ay: float, bx: float, by: float, clearance: float) -> bool:
        """:meth:`segment_free` of one segment, the controllers' usual query (same samples, same
        answer), with a shortcut that samples nothing when an end's clearance proves the answer."""
        if raster_kernel.AVAILABLE:
            return raster_kernel.one_segment_free(self._clearance, float(self.origin[0]), float(self.origin[1]),
                                                  float(self.resolution), ax, ay, bx, by, float(clearance))
        return self._one_segment_free_numpy(ax, ay, bx, by, clearance)

    def _one_segment_free_numpy(self, ax: float, ay: float, bx: float, by: float, clearance: float) -> bool:
        dx, dy = bx - ax, by - ay
        length = math.sqrt(dx * dx + dy * dy)
        if not math.isfinite(length):  # a non-finite end
            return False
        # The clearance is a distance between cell centres (minus half a cell): 1-Lipschitz over
        # them, and a sample's cell centre lies within length + sqrt(2) cells of an end's. So an
        # end with more clearance than the floor + length + 2 cells frees every sample (and
        # keeps them all inside the raster, whose outside ring counts as blocked).
        floor = max(clearance, 0.0) + length + 2.0 * self.resolution
        if self.clearance_at(ax, ay) > floor or self.clearance_at(bx, by) > floor:
            return True
        n = max(int(length / (0.5 * self.resolution)) + 2, 2)
        t = _unit_steps(n)
        c = self._clearance_xy(ax + t * dx, ay + t * dy)  # the general path's sample arithmetic
        least = float(c.min())
        return least > clearance if clearance > 0 else least >= 0.0

    def pull_free(self, point: np.ndarray, towards: np.ndarray, clearance: float = 0.0,
                  samples: int = 32) -> np.ndarray:
        """``point`` if free, else the first free sample on the segment ``point -> towards``
        (``towards`` itself when none is free). Both ``(2,)`` px."""
        p = np.asarray(point, dtype=np.float64)
        q = np.asarray(towards, dtype=np.float64)
        c = self.clearance_at(float(p[0]), float(p[1]))
        if (c > clearance) if clearance > 0 else (c >= 0.0):
            return p
        t = np.linspace(0.0, 1.0, samples + 1)[1:]
        pts = p[None] + t[:, None] * (q - p)[None]
        free = np.flatnonzero(self.is_free(pts, clearance))
        return pts[free[0]] if free.size else q.copy()


@dataclass(frozen=True, eq=False)
class MapWorld:
    """A World-like scene rebuilt from messages (the ROS node's counterpart of ``World``).

    Duck-types the parts of ``herd_sim.world.World`` a controller may query (``width``,
    ``height``, ``goal``, ``goal_radius``, ``obstacles`` (empty: no polygons), ``is_free``,
    ``segment_free``, ``occupancy``) and carries the raster as ``space``; the rule controllers
    use ``space`` directly, so a MapWorld built from ``World.occupancy(1.0)`` gives exactly the
    behaviour of the World itself.
    """

    space: FreeSpace
    goal: np.ndarray
    goal_radius: float
    obstacles: tuple = ()

    def __post_init__(self) -> None:
        goal = np.asarray(self.goal, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be finite, got {goal.tolist()}")
        if not (np.isfinite(self.goal_radius) and self.goal_radius > 0):
            raise ValueError(f"goal_radius must be positive, got {self.goal_radius}")
        object.__setattr__(self, "goal", goal)

    @property
    def width(self) -> float:
        return self.space.width

    @property
    def height(self) -> float:
        return self.space.height

    def is_free(self, points, clearance: float = 0.0) -> np.ndarray:
        return self.space.is_free(points, clearance)

    def segment_free(self, p0, p1) -> np.ndarray:
        return self.space.segment_free(p0, p1)

    def signed_distance(self, points) -> np.ndarray:
        return self.space.clearance(points)

    def occupancy(self, resolution: float = 1.0, clearance: float = 0.0) -> np.ndarray:
        """The raster (only at its own resolution), blocked within ``clearance`` px."""
        if not np.isclose(resolution, self.space.resolution):
            raise ValueError(f"MapWorld has resolution {self.space.resolution}, asked for {resolution}")
        return (self.space._clearance <= clearance).astype(np.uint8) if clearance > 0 \
            else self.space.blocked.astype(np.uint8)


def free_space_of(world) -> FreeSpace:
    """The raster model of a World or MapWorld."""
    space = getattr(world, "space", None)
    if isinstance(space, FreeSpace):
        return space
    return FreeSpace.from_world(world)
