"""The geodesic field as published by the planner node: tables and messages back to a field that
answers every query bit for bit as the planner's own (herd_planner.field_io, GeodesicField.from_tables)."""

from __future__ import annotations

import numpy as np
import pytest

from herd_planner.errors import PlannerError
from herd_planner.field_io import (field_from_published, field_key, field_messages, params_differences,
                                   params_from_info, field_info)
from herd_planner.geodesic import BLOCKED, UNREACHABLE, GeodesicField, Planner
from herd_planner.params import PlannerParams, load_params
from herd_planner.roadmap import FreeSpace
from herd_sim.messages import status_values
from herd_sim.planning import FieldAssembler, raster_key
from herd_sim.scenarios import make_scene
from herd_sim.world import World

WALLED = World(250.0, 250.0, (np.array([[150.0, 150.0], [250.0, 150.0], [250.0, 160.0], [150.0, 160.0]]),
                              np.array([[150.0, 150.0], [160.0, 150.0], [160.0, 250.0], [150.0, 250.0]])),
               goal=np.array([205.0, 205.0]), goal_radius=20.0)
"""The goal walled off in the top-right corner (walls 10 px thick): unreachable from the rest."""


def _published(world):
    """(planner's field, the field rebuilt from the planner node's three messages, raster key)."""
    blocked = world.occupancy(1.0) != 0
    free = FreeSpace.from_occupancy(blocked, 1.0)
    field = Planner(free, load_params()).field(world.goal)
    raster = raster_key(blocked)
    *clouds, info = field_messages(field, raster)
    asm = FieldAssembler()
    assert asm.add_info(status_values(info)) is None
    assert asm.add_cloud("lattice", clouds[0]) is None and asm.add_cloud("explicit", clouds[2]) is None
    published = asm.add_cloud("chain", clouds[1])
    assert published is not None and published.answers(raster, world.goal)
    # what travels is small: 6 bytes a lattice point plus the rows sent by value
    assert len(clouds[0].data) == 6 * field.shape[0] * field.shape[1] and clouds[2].width < 0.02 * len(field.status)
    remote = field_from_published(published, FreeSpace.from_occupancy(blocked, 1.0))
    # the tables themselves arrive bit for bit
    mine, theirs = field.tables(), remote.tables()
    for name in ("first", "rest", "sub", "status", "node", "via", "nodes", "node_distance", "pred", "goal", "origin",
                 "extent"):
        a, b = np.asarray(getattr(mine, name)), np.asarray(getattr(theirs, name))
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    return field, remote, raster


def _points(world, rng, n):
    """Uniform points over the map and a margin outside it, some NaN, some on lattice points."""
    p = rng.uniform(-5.0, world.width + 5.0, size=(n, 2))
    p[: n // 20] = np.round(p[: n // 20])
    p[n // 20: n // 20 + 5] = np.nan
    return p


def _same(a, b):
    """Equal answers or the same error (type and message)."""
    return (type(a) is type(b) and str(a) == str(b)) if isinstance(a, Exception) else np.array_equal(a, b, equal_nan=True)


def _call(f, *args):
    try:
        out = f(*args)
    except PlannerError as err:
        return err
    return out


@pytest.mark.parametrize("kind,seed", [("filter-0", 0), ("filter-1", 0), ("random", 5), ("fences-4", 3), ("walled", 0)])
def test_the_published_field_answers_bit_for_bit_as_the_planners(kind, seed):
    world = WALLED if kind == "walled" else make_scene(kind, seed).world
    field, remote, _ = _published(world)
    rng = np.random.default_rng(seed + 11)
    pts = _points(world, rng, 4000)
    d0, s0, st0 = field.query_batch(pts)
    d1, s1, st1 = remote.query_batch(pts)
    assert np.array_equal(d0, d1, equal_nan=True) and np.array_equal(s0, s1, equal_nan=True)
    assert np.array_equal(st0, st1)
    assert (st0 == BLOCKED).sum() > 50
    if kind == "walled":
        assert (st0 == UNREACHABLE).sum() > 1000
    for p in pts[:: 8]:  # single queries, paths and milestones: values or the same error
        for name in ("query", "distance", "path", "milestones", "goal_visible", "status_at", "lead_legs"):
            a, b = _call(getattr(field, name), p), _call(getattr(remote, name), p)
            if name in ("query", "milestones") and not isinstance(a, Exception):
                assert all(_same(x, y) for x, y in zip(a, b)), (name, p)
            else:
                assert _same(a, b), (name, p, a, b)
    assert np.array_equal(field.node_distance, remote.node_distance)
    assert remote.params == field.params and np.array_equal(remote.goal, field.goal)
    assert remote.certified_clearance == field.certified_clearance
    assert remote.stats["unreachable"] == field.stats["unreachable"]


def test_the_walled_goal_is_unreachable_from_everywhere_outside_its_walls():
    _, remote, _ = _published(WALLED)
    d, s, st = remote.query_batch([[50.0, 50.0], [100.0, 200.0], [205.0, 180.0]])
    assert list(st[:2]) == [UNREACHABLE, UNREACHABLE] and np.all(np.isinf(d[:2])) and np.all(np.isnan(s[:2]))
    assert st[2] > UNREACHABLE and d[2] == pytest.approx(25.0)


def test_a_field_needs_the_free_space_of_its_own_extent():
    world = make_scene("filter-1", 0).world
    field, _, _ = _published(world)
    other = FreeSpace.from_occupancy(np.zeros((200, 250), dtype=np.uint8), 1.0)
    with pytest.raises(ValueError, match="spans"):
        GeodesicField.from_tables(field.tables(), other)


def test_key_and_parameters_travel_exactly():
    world = make_scene("open", 1).world
    blocked = world.occupancy(1.0) != 0
    params = PlannerParams(n_nodes=120, lookahead=37.25, uniform_fraction=0.3333333333333333)
    field = Planner(FreeSpace.from_occupancy(blocked, 1.0), params).field(world.goal)
    info = field_info(field, raster_key(blocked))
    assert params_from_info(info) == params
    assert float(info["goal_x"]) == world.goal[0] and float(info["goal_y"]) == world.goal[1]
    key = field_key(raster_key(blocked), world.goal, params)
    assert info["key"] == key
    assert field_key(raster_key(blocked), world.goal, params.replace(field_cache=9)) == key  # cache size only
    assert field_key(raster_key(blocked), world.goal + [0.0, 1e-9], params) != key
    assert field_key(raster_key(blocked), world.goal, params.replace(seed=1)) != key
    assert field_key(raster_key(~blocked), world.goal, params) != key
    assert params_differences(params, params.replace(field_cache=1)) == {}
    assert params_differences(params, PlannerParams()) == {"n_nodes": (120, 500), "lookahead": (37.25, 40.0)}
