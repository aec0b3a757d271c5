"""The hand-over watchdog of dqn-fallback: who acts, decision by decision."""

import math

import pytest

from herd_policy.handover import FallbackParams, Handover


def test_a_crossed_limit_hands_over_until_the_flock_is_inside_the_exit_thresholds():
    h = Handover(FallbackParams(stall_decisions=0))
    assert h.update(10.0, 20.0, 500.0) == "dqn"
    assert h.update(30.5, 20.0, 500.0) == "fallback" and h.reason == "limit"
    assert h.update(27.0, 20.0, 500.0) == "fallback"  # below the enter limit, above the exit one
    assert h.update(24.0, 55.0, 500.0) == "fallback"  # radius back, distance not
    assert h.update(24.0, 45.0, 500.0) == "dqn" and h.reason == ""
    assert h.update(10.0, 61.0, 500.0) == "fallback"  # the distance limit too


def test_a_stall_hands_over_until_the_rule_has_made_progress():
    h = Handover(FallbackParams(stall_decisions=3, stall_progress=5.0))
    assert h.update(10.0, 20.0, 500.0) == "dqn"  # best 500
    assert [h.update(10.0, 20.0, 497.0) for _ in range(3)] == ["dqn", "dqn", "fallback"]
    assert h.reason == "stall"
    assert h.update(10.0, 20.0, 496.0) == "fallback"  # 4 px below the best: not yet
    assert h.update(10.0, 20.0, 494.0) == "dqn"
    # unknown distances neither count as progress nor as a stalled decision
    assert [h.update(10.0, 20.0, math.inf) for _ in range(5)] == ["dqn"] * 5


def test_reset_starts_a_new_episode_with_the_dqn():
    h = Handover()
    h.update(40.0, 20.0, 100.0)
    assert h.mode == "fallback"
    h.reset()
    assert h.mode == "dqn" and h.reason == ""


def test_bad_thresholds_are_refused():
    for bad in ({"enter_radius": -1.0}, {"exit_radius": 40.0}, {"stall_decisions": -2}, {"rule": "dqn"},
                {"stall_progress": math.nan}):
        with pytest.raises(ValueError):
            FallbackParams(**bad)


def test_unset_thresholds_are_the_episodes_violation_thresholds():
    """FallbackParams holds no copy of 25/30/50/60 px: the hand-over reads the episode's."""
    from herd_sim.params import EpisodeParams

    h = Handover(FallbackParams(stall_decisions=0))
    assert (h.enter_radius, h.enter_distance, h.exit_radius, h.exit_distance) == (30.0, 60.0, 25.0, 50.0)
    tight = EpisodeParams(flock_radius_penalty=15.0, flock_radius_limit=20.0)
    h = Handover(FallbackParams(stall_decisions=0), tight)
    assert h.update(21.0, 10.0, 100.0) == "fallback"  # past the episode's own 20 px limit
    assert h.update(16.0, 10.0, 100.0) == "fallback" and h.update(14.0, 10.0, 100.0) == "dqn"
    with pytest.raises(ValueError, match="exit thresholds"):
        Handover(FallbackParams(exit_radius=25.0), tight)  # a given exit above the episode's limit
