"""Seeded episodes: termination rules, metrics, determinism, batched = single."""

import numpy as np
import pytest

from herd_sim.control import Observation, run_episodes
from herd_sim.episode import HerdSim, flock_radius, make_episode
from herd_sim.params import BehaviorRandomization, SimConfig


class PushBehind:
    """A minimal test controller: steer to a point behind the flock, away from the goal."""

    name = "push-behind"
    subgoal = None

    def reset(self, world, cfg, seed):
        self.max_force = cfg.shepherd.max_force

    def act(self, obs: Observation):
        c = obs.sheep_pos.mean(0)
        away = (c - obs.goal) / np.linalg.norm(c - obs.goal)
        target = c + away * 12.0
        d = target - obs.shepherd_pos
        dist = np.linalg.norm(d)
        # Arrive: full force far away, proportional within 20 px, so it does not orbit the point.
        return self.max_force * min(1.0, dist / 20.0) * d / max(dist, 1e-9)


def test_same_scenario_and_seed_give_identical_trajectories():
    cfg = SimConfig(randomization=BehaviorRandomization.paper()).replace(episode={"max_steps": 800})
    a, _ = run_episodes([make_episode("fences-3", 4, cfg)], PushBehind, cfg, record=True)
    b, _ = run_episodes([make_episode("fences-3", 4, cfg)], PushBehind, cfg, record=True)
    assert a == b
    e1, e2 = make_episode("fences-3", 4, cfg), make_episode("fences-3", 4, cfg)
    assert np.array_equal(e1.initial.sheep_pos, e2.initial.sheep_pos)
    assert e1.behavior.cohesion[0] == e2.behavior.cohesion[0]


def test_batched_episodes_equal_single_episodes():
    cfg = SimConfig(randomization=BehaviorRandomization.paper()).replace(episode={"max_steps": 600})
    episodes = [make_episode(k, s, cfg) for k, s in [("open", 1), ("filter-0", 2), ("random", 3), ("fences-4", 4)]]
    batched, traces_b = run_episodes(episodes, PushBehind, cfg, record=True)
    for i, e in enumerate(episodes):
        single, traces_s = run_episodes([e], PushBehind, cfg, record=True)
        assert single[0] == batched[i]
        assert np.array_equal(traces_s[0]["shepherd"], traces_b[i]["shepherd"])


def test_an_environment_that_ends_early_leaves_the_others_as_they_run_alone():
    # Once one environment ends only the running ones are stepped; that must not change them.
    cfg = SimConfig(randomization=BehaviorRandomization.paper())
    episodes = [make_episode(k, s, cfg) for k, s in [("filter-0", 2), ("random", 3), ("fences-4", 4)]]
    forces = np.random.default_rng(0).uniform(-15.0, 15.0, size=(40, 3, 2))
    batch = HerdSim(episodes, cfg)
    alone = [HerdSim([e], cfg) for e in episodes]
    for k, force in enumerate(forces):
        if k == 5:
            batch.abort(1, "controller_lost")
            frozen = batch.state.sheep_pos[1].copy()
        batch.step(force)
        for i, sim in enumerate(alone):
            if i != 1 or k < 5:
                sim.step(force[i:i + 1])
    assert np.array_equal(batch.state.sheep_pos[1], frozen)
    for i in (0, 2):
        assert np.array_equal(batch.state.sheep_pos[i], alone[i].state.sheep_pos[0])
        assert np.array_equal(batch.state.shepherd_vel[i], alone[i].state.shepherd_vel[0])
        assert batch.result(i) == alone[i].result(0)


def test_open_field_push_succeeds_and_reports_metrics():
    cfg = SimConfig()
    results, traces = run_episodes([make_episode("open", 1, cfg)], PushBehind, cfg, record=True)
    r = results[0]
    assert r.success and r.status == "success"
    assert 0 < r.steps < cfg.episode.max_steps
    path = np.sum(np.linalg.norm(np.diff(traces[0]["shepherd"], axis=0), axis=1)) / cfg.world.px_per_m
    assert r.shepherd_path_m == pytest.approx(path)
    assert r.flock_path_m > 10.0


def test_time_limit_ends_an_idle_episode():
    cfg = SimConfig().replace(episode={"max_steps": 52})
    sim = HerdSim([make_episode("open", 1, cfg)], cfg)
    while not sim.done.all():
        sim.step(np.zeros((1, 2)))
    assert sim.result(0).status == "timeout"
    assert sim.result(0).steps == 52


def test_violation_rule_ends_the_episode_only_when_enabled():
    cfg_on = SimConfig().replace(episode={"violations": True, "max_steps": 200})
    cfg_off = SimConfig().replace(episode={"max_steps": 200})
    for cfg, expected in [(cfg_on, "violation"), (cfg_off, "timeout")]:
        sim = HerdSim([make_episode("open", 1, cfg)], cfg)
        while not sim.done.all():
            # Run away from the flock: the shepherd-distance limit (60 px) is crossed.
            away = sim.state.shepherd_pos[0] - sim.state.sheep_pos[0].mean(0)
            sim.step((15.0 * away / np.linalg.norm(away))[None])
        assert sim.result(0).status == expected


def _run_away(cfg):
    """Steps until the episode ends when the shepherd runs from the flock; (status, steps, first step past a limit)."""
    sim = HerdSim([make_episode("open", 1, cfg)], cfg)
    first = None
    while not sim.done.all():
        away = sim.state.shepherd_pos[0] - sim.state.sheep_pos[0].mean(0)
        sim.step((15.0 * away / np.linalg.norm(away))[None])
        if first is None and sim.violating_steps[0] > 0:
            first = int(sim.steps[0]) - int(sim.violating_steps[0]) + 1
    return sim.result(0).status, sim.result(0).steps, first


def test_violation_patience_lets_a_crossed_limit_last_that_many_steps():
    status0, steps0, first0 = _run_away(SimConfig().replace(episode={"violations": True, "max_steps": 400}))
    assert status0 == "violation" and steps0 == first0  # patience 0: the first step past the limit ends it
    status, steps, first = _run_away(SimConfig().replace(episode={"violations": True, "max_steps": 400,
                                                                  "violation_patience": 12}))
    assert (status, first) == ("violation", first0)
    assert steps == first0 + 12  # the 13th consecutive step past the limit ends it
    with pytest.raises(ValueError, match="violation_patience"):
        SimConfig().replace(episode={"violation_patience": -1})


def test_a_step_back_within_the_limits_restarts_the_patience():
    cfg = SimConfig().replace(episode={"violations": True, "max_steps": 400, "violation_patience": 1000})
    sim = HerdSim([make_episode("open", 1, cfg)], cfg)
    while sim.violating_steps[0] == 0:
        away = sim.state.shepherd_pos[0] - sim.state.sheep_pos[0].mean(0)
        sim.step((15.0 * away / np.linalg.norm(away))[None])
    assert sim.status[0] == "running"
    sim.state.shepherd_pos[0] = sim.state.sheep_pos[0].mean(0) + [0.0, 20.0]  # back beside the flock
    sim.state.shepherd_vel[0] = 0.0
    sim.step(np.zeros((1, 2)))
    assert sim.violating_steps[0] == 0 and sim.status[0] == "running"


def test_non_finite_forces_are_counted_and_replaced_by_zero():
    cfg = SimConfig().replace(episode={"max_steps": 50})
    sim = HerdSim([make_episode("open", 1, cfg)] * 2, cfg)
    before = sim.state.shepherd_pos.copy()
    sim.step(np.array([[np.nan, 0.0], [np.inf, 1.0]]))
    assert sim.rejected.tolist() == [1, 1]
    assert np.all(np.isfinite(sim.state.sheep_pos)) and np.all(np.isfinite(sim.state.shepherd_pos))
    np.testing.assert_allclose(sim.state.shepherd_pos, before)  # zero force, at rest: stays


def test_flock_radius_is_the_max_distance_to_the_centre():
    pos = np.array([[[0.0, 0.0], [4.0, 0.0], [2.0, 3.0]]])
    c = pos[0].mean(0)
    assert flock_radius(pos)[0] == pytest.approx(max(np.linalg.norm(pos[0] - c, axis=1)))


def test_behavior_randomization_stays_in_the_paper_ranges():
    cfg = SimConfig(randomization=BehaviorRandomization.paper())
    draws = [make_episode("open", s, cfg).behavior for s in range(200)]
    sep = np.array([d.separation[0] for d in draws])
    fear = np.array([d.fear[0] for d in draws])
    assert sep.min() >= 0.5 and sep.max() <= 1.5 and sep.std() > 0.1
    assert fear.min() >= 13.0 and fear.max() <= 17.0
    fixed = make_episode("open", 3, SimConfig()).behavior
    assert fixed.fear[0] == 15.0 and fixed.separation[0] == 1.0


def test_replacing_a_slot_restarts_only_that_episode_exactly():
    cfg = SimConfig().replace(episode={"max_steps": 300})
    a, b, c = (make_episode("random", s, cfg) for s in (1, 2, 3))
    sim = HerdSim([a, b], cfg)
    for _ in range(10):
        sim.step(np.array([[5.0, 0.0], [0.0, 5.0]]))
    sim.replace(0, c)
    fresh = HerdSim([c, b], cfg)
    assert sim.steps.tolist() == [0, 50]
    np.testing.assert_array_equal(sim.state.sheep_pos[0], fresh.state.sheep_pos[0])
    for _ in range(20):
        sim.step(np.array([[5.0, 0.0], [0.0, 5.0]]))
        fresh.step(np.array([[5.0, 0.0], [0.0, 5.0]]))
    np.testing.assert_array_equal(sim.state.sheep_pos[0], fresh.state.sheep_pos[0])
