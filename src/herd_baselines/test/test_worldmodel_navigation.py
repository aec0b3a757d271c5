"""The raster world model and the roadmap: same behaviour from a World and from its grid."""

from __future__ import annotations

import numpy as np
import pytest

from herd_sim import raster_kernel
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


def test_a_segment_alone_gets_the_answer_of_its_samples():
    # One segment takes a shortcut when an end's clearance proves the answer; two are sampled.
    rng = np.random.default_rng(3)
    for kind, options in (("filter-0", {}), ("random", {"density": 0.3}), ("fences-4", {"gaps": 2})):
        space = FreeSpace.from_world(make_scene(kind, 1, **options).world)
        a = rng.uniform(-10.0, 260.0, size=(3000, 2))
        b = a + rng.normal(0.0, 1.0, size=(3000, 1)) * rng.choice([2.0, 10.0, 40.0, 300.0], size=(3000, 1))
        for clearance in (0.0, 1.5, 4.0):
            sampled = [space.segment_free(np.stack([p, p]), np.stack([q, q]), clearance)[0] for p, q in zip(a, b)]
            alone = [space.segment_free(p, q, clearance)[0] for p, q in zip(a, b)]
            assert alone == sampled
            assert [space.clearance(p)[0] for p in a[:200]] == space.clearance(a[:200]).tolist()


@pytest.mark.skipif(not raster_kernel.AVAILABLE, reason="numba not installed")
def test_the_compiled_segment_test_answers_as_the_numpy_one():
    # linspace's values, which the kernel computes as i * (1 / (n - 1)) with the last one 1.
    for n in range(2, 3000):
        step = 1.0 / (n - 1)
        assert np.array_equal(np.linspace(0.0, 1.0, n), [1.0 if i == n - 1 else i * step for i in range(n)])
    rng = np.random.default_rng(7)
    for kind, options in (("filter-1", {}), ("random", {"density": 0.3}), ("fences-3", {"gaps": 1})):
        space = FreeSpace.from_world(make_scene(kind, 2, **options).world)
        a = rng.uniform(-10.0, 260.0, size=(4000, 2))
        b = a + rng.normal(0.0, 1.0, size=(4000, 1)) * rng.choice([1.0, 5.0, 25.0, 120.0, 400.0], size=(4000, 1))
        a[::97, 0] = np.nan
        b[::89, 1] = np.inf
        for clearance in (0.0, 1.5, 4.0):
            for k in range(0, 4000, 40):  # batches of mixed lengths: n is set by the longest finite one
                p, q = a[k:k + 40], b[k:k + 40]
                assert space.segment_free(p, q, clearance).tolist() == space._segments_free_numpy(p, q, clearance).tolist()
            for p, q in zip(a[:600], b[:600]):
                args = (float(p[0]), float(p[1]), float(q[0]), float(q[1]), clearance)
                assert space._one_segment_free(*args) == space._one_segment_free_numpy(*args)


def test_roadmaps_are_built_once_per_raster_and_parameters(filter_world):
    from herd_baselines.simple_rule import SimpleRule
    from herd_baselines.strombom import Strombom

    space = FreeSpace.from_world(filter_world)
    params = NavigationParams(roadmap="lattice")
    assert roadmap_for(space, params) is roadmap_for(space, NavigationParams(roadmap="lattice"))
    assert roadmap_for(space, NavigationParams(roadmap="lattice", roadmap_spacing=7.0)) is not roadmap_for(space, params)
    other = FreeSpace(space.blocked.copy())  # the same cells, another raster object
    assert roadmap_for(other, params) is not roadmap_for(space, params)
    # Every controller run on one world shares its world model and its roadmaps, even after the
    # geometry cache has moved on (a batch of more random scenes than it holds).
    world = make_scene("random", 5, density=0.2).world
    a, b = SimpleRule(), Strombom()
    a.reset(world, None, 0)
    for seed in range(40):
        FreeSpace.from_world(make_scene("random", 100 + seed, density=0.2).world)
    b.reset(world, None, 0)
    assert b.space is a.space and b.roadmap is a.roadmap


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
