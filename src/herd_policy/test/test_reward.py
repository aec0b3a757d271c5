import dataclasses
"""Algorithm 1 branch by branch with hand-computed numbers, and the other reward parts."""

import numpy as np
import pytest

from herd_policy.reward import (PATH_CLOSER, PATH_FARTHER, PATH_SKIPPED, PATH_SMALL, PROJ_BACKWARD, PROJ_FORWARD,
                                PROJ_SMALL, PROJ_STILL, RewardParams, decision_reward, flock_violation,
                                goal_reached, goal_reward, moving_reward, pixel_moving_reward, violation)
from herd_sim.params import EpisodeParams

R_GOAL = 25.0
SUB = (10.0, 0.0)  # sub-goal along +x from the old centre (0, 0)

# (new centre, old geodesic, new geodesic) -> (r1, r2, r3, proj branch, path branch), by hand:
CASES = [
    # |v| = 0.5 < d_min: r1 = -2, nothing else
    (((0.5, 0.0), 100.0, 99.5), (-2.0, 0.0, 0.0, PROJ_STILL, PATH_SKIPPED)),
    # D_proj = 3 > 1: r2 = 2 * 3; d = 100 - 97 = 3 > 1: r3 = 2 * 3
    (((3.0, 0.0), 100.0, 97.0), (0.0, 6.0, 6.0, PROJ_FORWARD, PATH_CLOSER)),
    # D_proj = -3 < -1: r2 = 4 * -3; d = -3: r3 = 4 * -3
    (((-3.0, 0.0), 100.0, 103.0), (0.0, -12.0, -12.0, PROJ_BACKWARD, PATH_FARTHER)),
    # |v| = sqrt(4.25) >= 1 but D_proj = 0.5: r2 = -4 * 1; d = 0.5: r3 = -4 * 1
    (((0.5, 2.0), 100.0, 99.5), (0.0, -4.0, -4.0, PROJ_SMALL, PATH_SMALL)),
    # forward projection, farther on the path: 2 * 3 + 4 * (-2)
    (((3.0, 0.0), 100.0, 102.0), (0.0, 6.0, -8.0, PROJ_FORWARD, PATH_FARTHER)),
    # new geodesic inside the goal radius: no path reward
    (((3.0, 0.0), 27.0, 24.0), (0.0, 6.0, 0.0, PROJ_FORWARD, PATH_SKIPPED)),
    # old geodesic inside the goal radius: no path reward
    (((-3.0, 0.0), 20.0, 30.0), (0.0, -12.0, 0.0, PROJ_BACKWARD, PATH_SKIPPED)),
    # exactly d_min projection is "small" (strict inequalities): r2 = -4
    (((1.0, 0.5), 100.0, 98.5), (0.0, -4.0, 3.0, PROJ_SMALL, PATH_CLOSER)),
]


@pytest.mark.parametrize("inputs, expected", CASES)
def test_algorithm1_each_branch(inputs, expected):
    (new, d_old, d_new), (r1, r2, r3, pb, qb) = inputs, expected
    m = moving_reward(np.zeros((1, 2)), np.array([new]), np.array([d_old]), np.array([d_new]),
                      np.array([SUB]), R_GOAL)
    assert m.r_still[0] == pytest.approx(r1) and m.r_proj[0] == pytest.approx(r2) and m.r_path[0] == pytest.approx(r3)
    assert m.r_move[0] == pytest.approx(r1 + r2 + r3)
    assert m.proj_branch[0] == pb and m.path_branch[0] == qb


def test_algorithm1_vectorized_matches_cases():
    new = np.array([c[0][0] for c in CASES])
    d_old = np.array([c[0][1] for c in CASES])
    d_new = np.array([c[0][2] for c in CASES])
    m = moving_reward(np.zeros((len(CASES), 2)), new, d_old, d_new, np.tile(SUB, (len(CASES), 1)),
                      np.full(len(CASES), R_GOAL))
    assert np.allclose(m.r_move, [sum(c[1][:3]) for c in CASES])


def test_projection_on_oblique_subgoal():
    # u = (3, 4), |u| = 5, v = (2, 1): D_proj = (6 + 4) / 5 = 2 -> r2 = 4; path 50 -> 49.5: -4
    m = moving_reward(np.array([[10.0, 10.0]]), np.array([[12.0, 11.0]]), np.array([50.0]), np.array([49.5]),
                      np.array([[13.0, 14.0]]), R_GOAL)
    assert m.r_proj[0] == pytest.approx(4.0) and m.r_path[0] == pytest.approx(-4.0)


def test_centre_on_subgoal_counts_as_zero_projection():
    m = moving_reward(np.zeros((1, 2)), np.array([[2.0, 0.0]]), np.array([100.0]), np.array([98.0]),
                      np.zeros((1, 2)), R_GOAL)
    assert m.proj_branch[0] == PROJ_SMALL and m.r_proj[0] == -4.0 and m.r_path[0] == 4.0


def test_custom_scales():
    p = RewardParams(forward_scale=1.0, backward_scale=3.0, d_min=0.5)
    m = moving_reward(np.zeros((2, 2)), np.array([[3.0, 0.0], [-3.0, 0.0]]), np.array([100.0, 100.0]),
                      np.array([97.0, 103.0]), np.tile(SUB, (2, 1)), R_GOAL, p)
    assert np.allclose(m.r_move, [3.0 + 3.0, -9.0 - 9.0])


def test_pixel_variant_sums_projection_per_sheep():
    old = np.array([[[0.0, 0.0], [0.0, 5.0], [1.0, 1.0]]])
    new = np.array([[[3.0, 0.0], [0.2, 5.0], [-1.0, 1.0]]])  # forward 3; still; backward 2
    r, branch = pixel_moving_reward(old, new, np.array([[10.0, 0.0]]))
    # sheep 0: +2*3; sheep 1: -2 (still); sheep 2: u = (9, -1), v = (-2, 0): D_proj = -18/sqrt(82)
    d2 = -18.0 / np.sqrt(82.0)
    assert r[0] == pytest.approx(6.0 - 2.0 + 4.0 * d2)
    assert branch.tolist() == [[PROJ_FORWARD, PROJ_STILL, PROJ_BACKWARD]]
    per_sheep = pixel_moving_reward(old, new, np.tile([10.0, 0.0], (1, 3, 1)))[0]
    assert per_sheep[0] == pytest.approx(r[0])


def test_violation_penalties_and_termination():
    radius = np.array([10.0, 25.0, 26.0, 26.0, 31.0, 10.0, 10.0])
    dist = np.array([20.0, 50.0, 20.0, 55.0, 20.0, 61.0, 51.0])
    v = violation(radius, dist)
    assert v.reward.tolist() == [0.0, 0.0, -10.0, -20.0, -50.0, -50.0, -10.0]
    assert v.terminate.tolist() == [False, False, False, False, True, True, False]
    assert v.radius_over.tolist() == [False, False, True, True, True, False, False]
    assert v.distance_over.tolist() == [False, False, False, True, False, True, True]


def test_flock_violation_from_positions():
    sheep = np.array([[[0.0, 0.0], [20.0, 0.0]], [[0.0, 0.0], [62.0, 0.0]]])  # radius 10; radius 31
    shepherd = np.array([[10.0, 55.0], [31.0, 0.0]])  # 55 px from the centre; 0 px
    v = flock_violation(sheep, shepherd)
    assert v.reward.tolist() == [-10.0, -50.0] and v.terminate.tolist() == [False, True]


def test_goal_reached_and_reward():
    sheep = np.array([[[100.0, 100.0], [110.0, 100.0]], [[100.0, 100.0], [125.0, 100.0]]])
    goal = np.array([[100.0, 100.0], [100.0, 100.0]])
    reached = goal_reached(sheep, goal, 25.0)
    assert reached.tolist() == [True, False]  # 25 px is on the circle: not strictly inside
    assert goal_reward(reached).tolist() == [100.0, 0.0]


def test_decision_reward_combines_parts():
    sheep = np.array([[[100.0, 100.0], [110.0, 100.0]], [[100.0, 100.0], [110.0, 100.0]],
                      [[150.0, 150.0], [160.0, 150.0]]])
    shepherd = np.array([[105.0, 155.0], [105.0, 161.0], [155.0, 211.0]])  # 55 px; 61 px; 61 px
    goal = np.array([[100.0, 100.0]] * 3)
    d = decision_reward(np.array([3.5, 3.5, -2.0]), sheep, shepherd, goal, 25.0)
    # success: +100 and no violation reward (success takes precedence); far: -50 and terminate
    assert d.reward.tolist() == pytest.approx([103.5, 103.5, -52.0])
    assert d.reached.tolist() == [True, True, False] and d.terminated.tolist() == [True, True, True]
    assert d.violation.terminate.tolist() == [False, False, True]


def test_the_violation_thresholds_are_the_simulators_episode_parameters():
    """One home: RewardParams has no thresholds; the reward reads the episode's, so a YAML value
    for them changes the reward and the simulator's termination alike."""
    assert not {"flock_radius_penalty", "flock_radius_limit", "shepherd_distance_penalty",
                "shepherd_distance_limit"} & {f.name for f in dataclasses.fields(RewardParams)}
    ep = EpisodeParams()
    assert (ep.flock_radius_penalty, ep.flock_radius_limit, ep.shepherd_distance_penalty,
            ep.shepherd_distance_limit) == (25.0, 30.0, 50.0, 60.0)
    radius, dist = np.array([22.0, 27.0]), np.array([10.0, 10.0])
    assert violation(radius, dist).reward.tolist() == [0.0, -10.0]
    tight = EpisodeParams(flock_radius_penalty=20.0, flock_radius_limit=26.0)
    v = violation(radius, dist, episode=tight)
    assert v.reward.tolist() == [-10.0, -50.0] and v.terminate.tolist() == [False, True]
    with pytest.raises(ValueError, match="flock_radius_limit"):
        EpisodeParams(flock_radius_limit=20.0)
