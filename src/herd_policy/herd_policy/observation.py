"""One observation pipeline: world + positions -> (geodesic distance, sub-goal, local view).

The trainer's environment (:class:`herd_policy.env.HerdVecEnv`, B environments) and the deployed
DQN (:class:`herd_policy.controller.DQNController`, in-process and in the policy node) observe
through :class:`Observer` and nothing else, so a trained network sees at deployment the frames and
sub-goals it was trained on.

The one input about obstacles is the world's 1 px occupancy raster, ``world.occupancy(1.0)``
(``(rows, cols)``, row 0 at y = 0, nonzero = blocked: the cell centre lies within 0 px of an
obstacle). It is what the simulator publishes on ``map`` (``herd_sim.messages.occupancy_grid``),
so a ``herd_sim.world.World`` in-process and the ``herd_sim.worldmodel.MapWorld`` that the
controller shell rebuilds from that OccupancyGrid give the same raster and hence the same
planner, static layer, sub-goals and frames, bit for bit (test_observation.py). The exact
obstacle polygons are never used. Rasters are taken with their lower-left corner at (0, 0), as
the simulator publishes them.

Per raster (keyed by its contents, so that worlds with the same obstacles share them: filter-0
and filter-1, or the node's MapWorld rebuilt every episode) this module caches, for the whole
process:

- the :class:`~herd_policy.render.StaticLayer` (obstacles and outside) of the local view;
- per planner parameter set, the herd_planner ``Planner`` on
  ``herd_planner.roadmap.FreeSpace.from_occupancy(raster, 1.0)``; its geodesic field per goal
  gives the flock centre's distance to the goal along the roadmap and the sub-goal (the goal,
  with distance inf, where the centre's distance is unknown, e.g. inside an obstacle).

The frame is :func:`herd_policy.render.render_batch` of the static layer, the shepherd, the flock,
the sub-goal and the world's goal. The frame stack stays with its user (environment, controller).

A world may instead be given its geodesic field from outside (:meth:`Observer.supply`: the
planner node's, rebuilt by ``herd_planner.field_io``): the observer then queries that field for
the world's goal and builds no planner for it. Built on the same raster with the same
parameters, it answers bit for bit as the in-process one.
"""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict
from typing import NamedTuple, Sequence

import numpy as np

from herd_planner.geodesic import RELAXED, Planner
from herd_planner.params import PlannerParams
from herd_planner.roadmap import FreeSpace
from herd_policy.render import SHEEP_MODES, StaticLayer, render_batch
from herd_sim.episode import flock_centre

RASTER_CACHE = 16
"""Rasters (static layer + planners) kept per process, least recently used dropped first."""


class Observed(NamedTuple):
    """What :meth:`Observer.observe` returns for B environments."""

    geodesic: np.ndarray
    """``(B,)`` px from the flock centre to the goal along the roadmap (inf: unknown)."""
    subgoal: np.ndarray
    """``(B, 2)`` px, the sub-goal of the flock centre (the goal where the distance is unknown)."""
    frames: np.ndarray
    """``(B, 84, 84)`` uint8 local views."""


class MapRaster:
    """One occupancy raster and what is derived from it: the static layer and the planners."""

    def __init__(self, blocked: np.ndarray):
        self.blocked = blocked
        self.layer = StaticLayer.from_occupancy(blocked)
        self._planners: dict[PlannerParams, Planner] = {}
        self._free: FreeSpace | None = None

    @property
    def free(self) -> FreeSpace:
        """The planner's FreeSpace of this raster (1 px cells, origin (0, 0); built on first use)."""
        if self._free is None:
            self._free = FreeSpace.from_occupancy(self.blocked, 1.0)
        return self._free

    def planner(self, params: PlannerParams) -> Planner:
        """The planner of this raster for ``params`` (built on first use)."""
        planner = self._planners.get(params)
        if planner is None:
            planner = self._planners[params] = Planner(self.free, params)
        return planner


_RASTERS: "OrderedDict[tuple, MapRaster]" = OrderedDict()
_OF_WORLD: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def map_raster(world) -> MapRaster:
    """The :class:`MapRaster` of ``world`` (a World, a MapWorld, anything with ``occupancy``),
    shared by every world whose ``occupancy(1.0)`` has the same contents."""
    try:
        key = _OF_WORLD.get(world)
    except TypeError:  # not weak-referenceable: look the raster up by its contents every time
        key = None
    if key is not None and key in _RASTERS:
        _RASTERS.move_to_end(key)
        return _RASTERS[key]
    blocked = np.asarray(world.occupancy(1.0)) != 0
    key = (blocked.shape, hashlib.sha1(np.packbits(blocked).tobytes()).hexdigest())
    raster = _RASTERS.get(key)
    if raster is None:
        blocked = blocked.astype(np.uint8)
        blocked.setflags(write=False)
        raster = _RASTERS[key] = MapRaster(blocked)
        while len(_RASTERS) > RASTER_CACHE:
            _RASTERS.popitem(last=False)
    else:
        _RASTERS.move_to_end(key)
    try:
        _OF_WORLD[world] = key
    except TypeError:
        pass
    return raster


class Observer:
    """Geodesic distance, sub-goal and local view of B environments (see the module docstring).

    planner: the planner parameters (training's ``EnvConfig.planner``, a model's ``meta["planner"]``);
    sheep_mode: the view's flock representation (:data:`herd_policy.render.SHEEP_MODES`);
    centre: what the frame is centred on: ``shepherd`` (the paper's local view) or ``flock``
    (the flock centre; the shepherd drawn where it is, the frame then moving with the flock,
    as the steering-point actions do).
    Cheap to make: the caches are per process, not per observer.
    """

    CENTRES = ("shepherd", "flock")

    def __init__(self, planner: PlannerParams, sheep_mode: str = "circle", centre: str = "shepherd"):
        if sheep_mode not in SHEEP_MODES:
            raise ValueError(f"sheep_mode must be one of {SHEEP_MODES}, got {sheep_mode!r}")
        if centre not in self.CENTRES:
            raise ValueError(f"centre must be one of {self.CENTRES}, got {centre!r}")
        self.params = planner
        self.sheep_mode = sheep_mode
        self.centre = centre
        self._given: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()

    def layer(self, world) -> StaticLayer:
        return map_raster(world).layer

    def planner(self, world) -> Planner:
        return map_raster(world).planner(self.params)

    def free_space(self, world) -> FreeSpace:
        """The planner FreeSpace of ``world``'s raster (what a supplied field needs)."""
        return map_raster(world).free

    def supply(self, world, field) -> None:
        """Answer ``world``'s geodesic queries from ``field`` (a GeodesicField to ``world.goal``,
        e.g. the planner node's); None: back to this observer's own planner. Held as long as the
        world object lives."""
        if field is None:
            self._given.pop(world, None)
            return
        if tuple(np.asarray(field.goal, dtype=np.float64)) != tuple(np.asarray(world.goal, dtype=np.float64)):
            raise ValueError(f"the field leads to {np.asarray(field.goal).tolist()}, the world's goal is "
                             f"{np.asarray(world.goal).tolist()}")
        self._given[world] = field

    def field(self, world):
        """The geodesic field of ``world``'s goal: the supplied one, else this observer's planner's."""
        given = self._given.get(world) if self._given else None
        return given if given is not None else self.planner(world).field(world.goal)

    def geodesic(self, worlds: Sequence, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance ``(B,)`` px (inf when unknown) and sub-goal ``(B, 2)`` (the goal when unknown)
        of flock centres ``(B, 2)``, centre k in ``worlds[k]``."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        if len(worlds) != centres.shape[0]:
            raise ValueError(f"need one world per centre, got {len(worlds)} worlds for {centres.shape[0]} centres")
        dist = np.empty(centres.shape[0])
        sub = np.empty((centres.shape[0], 2))
        groups: dict[int, list[int]] = {}
        for k, world in enumerate(worlds):
            groups.setdefault(id(world), []).append(k)
        for rows in groups.values():
            world = worlds[rows[0]]
            d, s, status = self.field(world).query_batch(centres[rows])
            unknown = status < RELAXED
            dist[rows] = np.where(unknown, np.inf, d)
            sub[rows] = np.where(unknown[:, None], np.asarray(world.goal, dtype=np.float64)[None], s)
        return dist, sub

    def frames(self, worlds: Sequence, shepherd_pos, sheep_pos, subgoal) -> np.ndarray:
        """``(B, 84, 84)`` uint8 local views: shepherd ``(B, 2)``, sheep ``(B, N, 2)``, sub-goal
        ``(B, 2)`` px, each in its world (static layer and goal)."""
        goals = np.stack([np.asarray(w.goal, dtype=np.float64) for w in worlds])
        centre = flock_centre(np.asarray(sheep_pos, dtype=np.float64)) if self.centre == "flock" else None
        return render_batch([self.layer(w) for w in worlds], shepherd_pos, sheep_pos, goals, subgoal,
                            sheep_mode=self.sheep_mode, centre_pos=centre)

    def observe(self, worlds: Sequence, shepherd_pos, sheep_pos) -> Observed:
        """Everything at once: the flock centres' geodesic distances and sub-goals, then the views."""
        sheep = np.asarray(sheep_pos, dtype=np.float64)
        dist, sub = self.geodesic(worlds, flock_centre(sheep))
        return Observed(dist, sub, self.frames(worlds, shepherd_pos, sheep, sub))
