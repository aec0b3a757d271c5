"""Fuzzed scene generators: every seed (and every valid option) gives a solvable scene.

Property: for any seed of every scenario (``filter-0``/``-1``, ``fences-3``/``-4`` with any
``gaps``, ``fences-4-fixed``, ``random`` with any ``density``, ``open``), the flock start and
the shepherd start are in free space and the goal centre is reachable from the flock start
through free space. Reachability is checked independently of the generator's own
``scenarios.solvable`` (8-connected labels on the integer lattice at 3 px): a 4-connected
flood fill over the 1 px cells of ``World.occupancy`` whose centres are more than the agents'
contact clearance (``WorldParams.clearance``, 1 px) plus one px from every obstacle and wall.
Invalid options are refused with a ScenarioError naming the option.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from herd_sim.params import WorldParams
from herd_sim.scenarios import ScenarioError, make_scene

EXAMPLES = settings().max_examples
SEED = st.integers(0, 2**32 - 1)
ROUTE_CLEARANCE = WorldParams().clearance + 1.0  # px: an agent fits through with a px to spare


def _cell(p, occ) -> tuple[int, int]:
    rows, cols = occ.shape
    return min(max(int(np.floor(p[1])), 0), rows - 1), min(max(int(np.floor(p[0])), 0), cols - 1)


def _assert_solvable(scene) -> None:
    world = scene.world
    assert world.is_free(scene.flock_start, ROUTE_CLEARANCE)[0], f"flock start {scene.flock_start} not free"
    assert world.is_free(scene.shepherd_start, ROUTE_CLEARANCE)[0], f"shepherd start {scene.shepherd_start} not free"
    assert world.is_free(world.goal, ROUTE_CLEARANCE)[0], f"goal centre {world.goal} not free"
    free = world.occupancy(1.0, ROUTE_CLEARANCE) == 0  # cell centres with the clearance to spare
    labels, _ = ndimage.label(free)  # 4-connected: no squeezing between diagonal cells
    start, goal = labels[_cell(scene.flock_start, free)], labels[_cell(world.goal, free)]
    assert start != 0 and start == goal, (
        f"{scene.kind} seed {scene.seed} {scene.options}: goal {world.goal.tolist()} not reachable from "
        f"flock start {scene.flock_start.tolist()}")
    assert labels[_cell(scene.shepherd_start, free)] == start, "shepherd cut off from the flock"


@settings(max_examples=max(5, EXAMPLES // 3))
@given(kind=st.sampled_from(["filter-0", "filter-1", "fences-4-fixed", "open"]), seed=SEED,
       direction=st.none() | st.integers(0, 7))
def test_fixed_and_open_scenes_are_solvable_for_every_seed(kind, seed, direction):
    """Fixed layouts (any seed: shepherd side and noise) and the open field are solvable."""
    options = {} if direction is None else {"shepherd_direction": direction}
    try:
        scene = make_scene(kind, seed, **options)
    except ScenarioError as err:  # a forced shepherd side may be blocked: refused, clearly
        assert direction is not None and "shepherd" in str(err) or "solvable" in str(err)
        return
    _assert_solvable(scene)


@settings(max_examples=max(5, EXAMPLES * 2 // 3))
@given(layers=st.sampled_from([3, 4]), seed=SEED, gaps=st.none() | st.integers(0, 4))
@example(layers=4, seed=0, gaps=4)
@example(layers=3, seed=0, gaps=0)
def test_fence_scenes_are_solvable_for_every_seed_and_gap_count(layers, seed, gaps):
    """``fences-L`` with any seed and any ``gaps`` in 0..L (None: random gaps) is solvable."""
    options = {} if gaps is None else {"gaps": gaps}
    if gaps is not None and gaps > layers:
        with pytest.raises(ScenarioError, match="gaps"):
            make_scene(f"fences-{layers}", seed, **options)
        return
    _assert_solvable(make_scene(f"fences-{layers}", seed, **options))


@settings(max_examples=max(5, EXAMPLES * 2 // 3))
@given(seed=SEED, density=st.none() | st.floats(0.0, 1.0), goal_index=st.none() | st.integers(0, 8))
@example(seed=0, density=1.0, goal_index=8)
@example(seed=1, density=1.0, goal_index=0)
def test_random_scenes_are_solvable_for_every_seed_density_and_goal(seed, density, goal_index):
    """``random`` with any density in [0, 1] and any goal cell is solvable (or refused clearly
    when no solvable draw exists within the generator's bound)."""
    options = {k: v for k, v in (("density", density), ("goal_index", goal_index)) if v is not None}
    try:
        scene = make_scene("random", seed, **options)
    except ScenarioError as err:
        assert "solvable" in str(err) and str(seed) in str(err)
        return
    _assert_solvable(scene)


@given(density=st.floats(allow_nan=True, allow_infinity=True).filter(lambda d: not 0.0 <= d <= 1.0))
@example(density=float("nan"))
def test_an_invalid_density_is_refused_naming_it(density):
    """A density outside [0, 1] (NaN included) is a ScenarioError naming ``density``."""
    with pytest.raises(ScenarioError, match="density"):
        make_scene("random", 0, density=density)
