"""Groups and smallest enclosing circles: every point inside, minimal, selection rules."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from herd_baselines import group_kernel, grouping
from herd_baselines.grouping import (
    connected_groups,
    enclosing_circle,
    find_groups,
    largest_group,
    nearest_group,
)


def brute_force_circle(points: np.ndarray) -> float:
    """Radius of the smallest circle through 2 or 3 of the points that encloses all (exact)."""
    best = np.inf
    pts = np.asarray(points, dtype=np.float64)
    cands = []
    for a, b in itertools.combinations(pts, 2):
        cands.append(((a + b) / 2, np.hypot(*(a - b)) / 2))
    for a, b, c in itertools.combinations(pts, 3):
        d = 2 * ((b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0])
        if abs(d) < 1e-12:
            continue
        b2, c2 = np.dot(b - a, b - a), np.dot(c - a, c - a)
        ux = ((c - a)[1] * b2 - (b - a)[1] * c2) / d
        uy = ((b - a)[0] * c2 - (c - a)[0] * b2) / d
        cands.append((a + np.array([ux, uy]), np.hypot(ux, uy)))
    for centre, r in cands:
        if np.all(np.hypot(*(pts - centre).T) <= r + 1e-9):
            best = min(best, r)
    return best


def test_known_circles():
    c, r = enclosing_circle(np.array([[3.0, 4.0]]))
    assert r == 0.0 and np.allclose(c, [3, 4])
    c, r = enclosing_circle(np.array([[0.0, 0.0], [10.0, 0.0]]))
    assert np.allclose(c, [5, 0]) and r == pytest.approx(5.0)
    side = 6.0  # equilateral triangle: circumradius s / sqrt(3)
    tri = np.array([[0.0, 0.0], [side, 0.0], [side / 2, side * np.sqrt(3) / 2]])
    c, r = enclosing_circle(tri)
    assert r == pytest.approx(side / np.sqrt(3)) and np.allclose(c, [3.0, side / (2 * np.sqrt(3))])
    obtuse = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 1.0]])  # the longest side is a diameter
    c, r = enclosing_circle(obtuse)
    assert np.allclose(c, [5, 0]) and r == pytest.approx(5.0)
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0]])
    c, r = enclosing_circle(square)
    assert np.allclose(c, [1, 1]) and r == pytest.approx(np.sqrt(2))
    collinear = np.array([[0.0, 0.0], [1.0, 0.0], [4.0, 0.0], [2.0, 0.0]])
    c, r = enclosing_circle(collinear)
    assert np.allclose(c, [2, 0]) and r == pytest.approx(2.0)
    dup = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    c, r = enclosing_circle(dup)
    assert r == pytest.approx(0.0) and np.allclose(c, [1, 1])


@pytest.mark.parametrize("n", [2, 3, 4, 7, 12])
def test_random_circles_enclose_all_and_are_minimal(n):
    rng = np.random.default_rng(n)
    for _ in range(25):
        pts = rng.normal(0.0, 10.0, size=(n, 2)) + rng.uniform(0, 250, size=2)
        c, r = enclosing_circle(pts)
        assert np.all(np.hypot(*(pts - c).T) <= r + 1e-7)
        assert r == pytest.approx(brute_force_circle(pts), rel=1e-9, abs=1e-9)
        c2, r2 = enclosing_circle(pts, rng=np.random.default_rng(1))  # order does not matter
        assert r2 == pytest.approx(r, abs=1e-9) and np.allclose(c2, c, atol=1e-7)


@pytest.mark.skipif(not group_kernel.AVAILABLE, reason="numba not installed")
def test_the_compiled_circle_equals_the_python_one_bit_for_bit():
    rng = np.random.default_rng(11)
    cases = [rng.normal(0.0, s, size=(n, 2)) + rng.uniform(0, 250, size=2)
             for n in (1, 2, 3, 4, 5, 8, 15, 30) for s in (0.5, 5.0, 40.0) for _ in range(40)]
    cases += [np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]),  # collinear
              np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]]),  # one point thrice
              np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1e-13]])]  # nearly collinear
    for pts in cases:
        c, r = grouping._enclosing_circle_python(pts)
        ck, rk = group_kernel.enclosing_circle_xy(pts)
        assert r == rk and c.tolist() == ck.tolist()


@pytest.mark.skipif(not group_kernel.AVAILABLE, reason="numba not installed")
def test_compiled_groups_with_line_of_sight_are_the_python_ones():
    from herd_sim.scenarios import make_scene
    from herd_sim.worldmodel import FreeSpace

    rng = np.random.default_rng(5)
    for kind, options in (("filter-1", {}), ("fences-4", {"gaps": 2}), ("random", {"density": 0.3})):
        space = FreeSpace.from_world(make_scene(kind, 3, **options).world)
        for n in (1, 2, 3, 5, 8, 30):
            for _ in range(60):
                pts = rng.uniform(0.0, 250.0, size=2) + rng.normal(0.0, rng.choice([5.0, 15.0, 40.0]), size=(n, 2))
                python = connected_groups(pts, 25.0, visible=space.segment_free)
                compiled = connected_groups(pts, 25.0, space=space)
                assert [g.tolist() for g in compiled] == [g.tolist() for g in python]
                assert [g.tolist() for g in connected_groups(pts, 25.0)] == \
                    [g.tolist() for g in grouping.connected_groups(pts, 25.0, visible=lambda a, b: np.ones(len(a), bool))]
    with pytest.raises(ValueError):
        connected_groups(np.zeros((2, 2)), 25.0, visible=space.segment_free, space=space)


def test_enclosing_circle_rejects_bad_input():
    with pytest.raises(ValueError):
        enclosing_circle(np.zeros((0, 2)))
    with pytest.raises(ValueError):
        enclosing_circle(np.array([[0.0, np.nan]]))


def test_connected_groups_chain_strict_radius_and_visibility():
    # a - b 20 px, b - c 20 px, a - c 40 px: one group through b; d alone 25 px (strict <) from c.
    pts = np.array([[0.0, 0.0], [20.0, 0.0], [40.0, 0.0], [65.0, 0.0]])
    groups = connected_groups(pts, 25.0)
    assert [g.tolist() for g in groups] == [[0, 1, 2], [3]]
    assert connected_groups(np.zeros((0, 2)), 25.0) == []
    # A wall between a and b (visible() False for that pair) splits the chain.
    def visible(p, q):
        return ~((np.minimum(p[:, 0], q[:, 0]) < 10) & (np.maximum(p[:, 0], q[:, 0]) > 10))
    groups = connected_groups(pts, 25.0, visible)
    assert [g.tolist() for g in groups] == [[0], [1, 2], [3]]


def test_find_groups_floor_velocity_and_selection():
    pts = np.array([[0.0, 0.0], [4.0, 0.0], [100.0, 0.0], [104.0, 0.0], [108.0, 0.0], [200.0, 50.0]])
    vel = np.array([[1.0, 0.0], [3.0, 0.0], [0.0, 0.0], [0.0, 3.0], [0.0, 0.0], [0.0, 0.0]])
    groups = find_groups(pts, 25.0, min_radius=10.0, velocities=vel)
    assert [g.size for g in groups] == [2, 3, 1]
    assert groups[0].exact_radius == pytest.approx(2.0) and groups[0].radius == pytest.approx(10.0)
    assert np.allclose(groups[0].velocity, [2.0, 0.0]) and np.allclose(groups[1].velocity, [0.0, 1.0])
    assert largest_group(groups) is groups[1]
    shepherd = np.array([190.0, 50.0])
    assert nearest_group(groups, shepherd) is groups[2]
    assert nearest_group(groups, shepherd, exclude=groups[2]) is groups[1]
    # Ties for the largest go to the group farthest from the shepherd.
    twins = find_groups(np.array([[0.0, 0.0], [100.0, 0.0]]), 25.0)
    assert largest_group(twins, np.array([90.0, 0.0])) is twins[0]
    assert largest_group(twins, np.array([10.0, 0.0])) is twins[1]
    with pytest.raises(ValueError):
        largest_group([])
