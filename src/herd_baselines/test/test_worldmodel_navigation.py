"""The raster world model and the roadmap: same behaviour from a World and from its grid."""

from __future__ import annotations

import numpy as np
import pytest

from herd_sim.scenarios import make_scene
from herd_sim.world import World
from herd_baselines.navigation import LatticeRoadmap, milestones_on_path, roadmap_for
from herd_baselines.params import NavigationParams
from herd_sim.worldmodel import FreeSpace, MapWorld, free_space_of


@pytest.fixture(scope="module")
def filter_world() -> World:
    return make_scene("filter-0", 0).world


def test_world_and_grid_give_the_same_model(filter_world):
    space = FreeSpace.from_world(filter_world)
    occ = filter_world.occupancy(1.0)
    # What the map topic carries: row-major int8 0/100.
    grid = FreeSpace.from_occupancy((occ.astype(np.int8) * 100).ravel(), occ.shape[0], occ.shape[1], 1.0)
    assert np.array_equal(space.blocked, grid.blocked)
    pts = np.random.default_rng(0).uniform(-5, 255, size=(500, 2))
    assert np.array_equal(space.clearance(pts), grid.clearance(pts))
    mw = MapWorld(grid, filter_world.goal, filter_world.goal_radius)
    assert free_space_of(mw) is grid and free_space_of(filter_world) is space
    assert FreeSpace.from_world(filter_world) is space  # cached by geometry


def test_clearance_and_segments_match_the_exact_geometry(filter_world):
    space = FreeSpace.from_world(filter_world)
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 250, size=(2000, 2))
    exact = filter_world.signed_distance(pts)
    est = space.clearance(pts)
    far = np.abs(exact) > 1.5
    assert np.all(np.sign(est[far]) == np.sign(exact[far]))
    outside = (exact > 1.5) & (exact < 30)  # inside obstacles the model says only "blocked"
    assert np.all(np.abs(est[outside] - exact[outside]) < 1.25)  # cell quantization + half a cell
    a, b = rng.uniform(0, 250, size=(300, 2)), rng.uniform(0, 250, size=(300, 2))
    mine = space.segment_free(a, b, 2.0)
    truth = filter_world.segment_free(a, b)
    assert not np.any(mine & ~truth)  # with 2 px clearance, never accepts a blocked segment
    assert space.segment_free(a, b).tolist() == [bool(x) for x in space.segment_free(a, b)]
    assert not space.is_free(np.array([[np.nan, 3.0], [-1.0, 5.0], [251.0, 5.0]])).any()
    assert not space.segment_free(np.array([np.nan, 1.0]), np.array([5.0, 5.0]))[0]


def test_lattice_paths_avoid_obstacles_and_milestones(filter_world):
    space = FreeSpace.from_world(filter_world)
    rm = LatticeRoadmap(space, NavigationParams())
    start, goal = np.array([212.5, 30.0]), filter_world.goal
    path = rm.path(start, goal)
    assert path is not None and np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert np.all(filter_world.segment_free(path[:-1], path[1:]))
    m1, m2 = rm.milestones(start, goal, 25.0)
    assert np.hypot(*(m1 - start)) > 25.0 and np.hypot(*(m2 - m1)) > 25.0
    # Visible goal: the path is the straight segment and M1 = M2 = goal.
    near = goal + np.array([0.0, -20.0])
    assert len(rm.path(near, goal)) == 2
    assert np.allclose(rm.milestones(near, goal, 25.0)[0], goal)
    # The planner adapter gives milestones on a collision-free route too.
    planner = roadmap_for(space, NavigationParams(roadmap="planner"))
    p1, _ = planner.milestones(start, goal, 25.0)
    assert np.hypot(*(p1 - start)) > 25.0 and filter_world.is_free(p1)[0]


def test_milestones_on_path_definition():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0], [40.0, 0.0], [60.0, 0.0], [100.0, 0.0]])
    m1, m2 = milestones_on_path(path, 25.0)
    assert np.allclose(m1, [30, 0]) and np.allclose(m2, [60, 0])
    m1, m2 = milestones_on_path(np.array([[0.0, 0.0], [10.0, 0.0]]), 25.0)
    assert np.allclose(m1, [10, 0]) and np.allclose(m2, [10, 0])
