"""The rule controllers as a specification: they herd, the stop-turn fires, collecting reunites,
bad observations give zero force with a warning, bad parameters raise ValueError.

Budget: the open-field runs use a 3,000-step limit (the simple rule's slowest of these 30 seeds
needs ~2,100 steps; the paper's 5,000 would only make the batch wait longer).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from herd_sim.control import Controller, Observation, run_episodes
from herd_sim.dynamics import FlockState
from herd_sim.episode import EpisodeSpec, HerdSim, make_episode
from herd_sim.params import SimConfig
from herd_sim.world import World
from herd_baselines.base import safe_zone_waypoint
from herd_baselines.complex_rule import ComplexRule
from herd_baselines.grouping import find_groups
from herd_baselines.params import ComplexRuleParams, SimpleRuleParams, StrombomParams
from herd_sim.controllers import load_params
from herd_sim.controllers import available, controller_factory, default_params_file, make_controller
from herd_baselines.steering import Steering

NAMES = ("simple", "complex", "strombom")
OPEN_CFG = SimConfig().replace(episode={"max_steps": 3000})


@pytest.fixture(scope="module")
def open_runs() -> dict:
    """30 seeded open-field episodes per controller: {name: (results, controllers)}."""
    episodes = [make_episode("open", seed, OPEN_CFG) for seed in range(30)]
    out = {}
    for name in NAMES:
        made = []

        def factory():
            made.append(make_controller(name))
            return made[-1]

        results, _ = run_episodes(episodes, factory, OPEN_CFG)
        out[name] = (results, made)
    return out


@pytest.mark.parametrize("name", NAMES)
def test_each_rule_herds_three_sheep_in_open_fields(open_runs, name):
    results, made = open_runs[name]
    rate = sum(r.success for r in results) / len(results)
    assert rate >= 0.9, f"{name}: {rate:.2f} success, statuses {[r.status for r in results]}"
    assert all(isinstance(c, Controller) for c in made)
    assert sum(r.rejected_forces for r in results) == 0


def test_the_stop_turn_fires_during_herding(open_runs):
    _, made = open_runs["complex"]
    assert sum(c.stop_turns for c in made) > 0
    assert sum(c.mode_counts["stop_turn"] for c in made) > 0


def _open_world(goal=(230.0, 125.0)) -> World:
    return World(250.0, 250.0, (), np.array(goal), 25.0)


def _obs(sheep, vel, shepherd, goal=(230.0, 125.0)) -> Observation:
    sheep = np.asarray(sheep, dtype=np.float64)
    return Observation(sheep, np.broadcast_to(np.asarray(vel, dtype=np.float64), sheep.shape).copy(),
                       np.asarray(shepherd, dtype=np.float64), np.zeros(2), np.asarray(goal, dtype=np.float64), 25.0, 0)


FLOCK = [[100.0, 120.0], [110.0, 120.0], [105.0, 128.0]]


@pytest.mark.parametrize("heading_deg, expected", [(90.0, True), (-60.0, True), (30.0, False), (0.0, False)])
def test_stop_turn_triggers_when_the_flock_heads_more_than_45_degrees_off(heading_deg, expected):
    """Goal straight to the +x side; the flock runs at 10 px/s in the given heading."""
    c = ComplexRule()
    c.reset(_open_world(), SimConfig(), 0)
    a = np.radians(heading_deg)
    vel = 10.0 * np.array([np.cos(a), np.sin(a)])
    c.act(_obs(FLOCK, vel, [70.0, 124.0]))
    assert (c.mode == "stop_turn") is expected
    if expected:
        g = find_groups(np.array(FLOCK), 25.0, 10.0)[0]
        front = g.centre + np.array([np.cos(a), np.sin(a)]) * (g.radius + 12.5)
        assert np.allclose(c.target, front)  # C + unit(Vg) (R + 2.5 m), in front of the flock
        assert c.stop_turns == 1
    else:
        assert c.mode == "drive" and c.stop_turns == 0


def test_stop_turn_needs_a_moving_compact_flock_and_can_be_disabled():
    vel = [0.0, 10.0]
    for params, sheep, v in ((dict(stop_turn=False), FLOCK, vel),  # switched off
                             ({}, FLOCK, [0.0, 1.0]),  # too slow to have a heading
                             (dict(stop_turn_max_radius=5.0), FLOCK, vel)):  # R = 10 > 5
        c = ComplexRule(**params)
        c.reset(_open_world(), SimConfig(), 0)
        c.act(_obs(sheep, v, [70.0, 124.0]))
        assert c.mode == "drive" and c.stop_turns == 0
    # Once stopped (mean speed below the release speed) the stop-turn ends, then a cooldown.
    c = ComplexRule()
    c.reset(_open_world(), SimConfig(), 0)
    c.act(_obs(FLOCK, vel, [70.0, 124.0]))
    assert c.mode == "stop_turn"
    c.act(_obs(FLOCK, [0.0, 0.5], [105.0, 150.0]))
    assert c.mode == "drive"
    c.act(_obs(FLOCK, vel, [105.0, 150.0]))
    assert c.mode == "drive" and c.stop_turns == 1  # cooling down


def test_simple_steering_point_is_behind_the_flock_and_safe_zone_goes_round():
    c = make_controller("simple")
    c.reset(_open_world(), SimConfig(), 0)
    c.act(_obs(FLOCK, [0.0, 0.0], [70.0, 124.0]))
    g = find_groups(np.array(FLOCK), 25.0, 10.0)[0]
    away = (g.centre - np.array([230.0, 125.0])) / np.hypot(*(g.centre - np.array([230.0, 125.0])))
    assert np.allclose(c.target, g.centre + g.radius * away)  # C + R unit(C - M1), M1 = the goal in sight
    # From the wrong side (between the flock and the goal) the complex rule does not cross it.
    centre, radius = g.centre, g.radius + 12.5
    pos = centre + np.array([40.0, 3.0])
    target = centre + np.array([-10.0, 0.0])
    for _ in range(40):
        w = safe_zone_waypoint(pos, target, centre, radius, g.exact_radius + 2.0)
        t = np.linspace(0.0, 1.0, 50)[:, None]
        seg = pos + t * (w - pos)
        assert np.min(np.hypot(*(seg - centre).T)) >= g.exact_radius + 2.0 - 1e-9
        if np.allclose(w, target):
            break
        pos = w
    assert np.allclose(w, target)


def test_collecting_reunites_a_split_flock_in_an_open_field():
    cfg = SimConfig()
    base = make_episode("open", 3, cfg)
    world = World(250.0, 250.0, (), np.array([125.0, 220.0]), 25.0)
    scene = type(base.scene)("open", 3, world, np.array([80.0, 80.0]), np.array([200.0, 40.0]))
    sheep = np.array([[[60.0, 80.0], [70.0, 84.0], [160.0, 90.0]]])  # one sheep 90 px away
    for name in ("simple", "complex"):
        spec = EpisodeSpec(scene, FlockState(sheep.copy(), np.zeros_like(sheep), np.array([[200.0, 40.0]]),
                                             np.zeros((1, 2))), base.behavior)
        sim = HerdSim([spec], cfg)
        c = make_controller(name)
        c.reset(world, cfg, 0)
        from herd_sim.control import observe

        together = 0
        for _ in range(400):
            sim.step(c.act(observe(sim, 0))[None])
            together = together + 1 if len(find_groups(sim.state.sheep_pos[0], 25.0)) == 1 else 0
            if together >= 20 or sim.done[0]:
                break
        assert c.mode_counts["collect"] > 0, name
        assert together >= 20 or sim.status[0] == "success", f"{name}: flock not reunited"


@pytest.mark.parametrize("name", NAMES)
def test_bad_observations_give_zero_force_and_a_warning(name, caplog):
    c = make_controller(name)
    c.reset(_open_world(), SimConfig(), 0)
    bad = [
        _obs(np.zeros((0, 2)), [0.0, 0.0], [70.0, 124.0]),  # no sheep
        _obs([[np.nan, 1.0], [110.0, 120.0]], [0.0, 0.0], [70.0, 124.0]),  # NaN sheep
        _obs(FLOCK, [0.0, 0.0], [np.nan, 124.0]),  # NaN shepherd
        _obs(FLOCK, [0.0, 0.0], [70.0, 124.0], goal=(np.inf, 0.0)),  # non-finite goal
    ]
    for obs in bad:
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            force = c.act(obs)
        assert np.array_equal(force, np.zeros(2))
        assert any(r.levelno == logging.WARNING for r in caplog.records)
    # NaN velocities only: a warning, velocities taken as zero, a normal finite force.
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        force = c.act(_obs(FLOCK, [np.nan, 0.0], [70.0, 124.0]))
    assert np.all(np.isfinite(force)) and any("non-finite" in r.getMessage() for r in caplog.records)


def test_invalid_parameters_raise_value_error_naming_the_key(tmp_path):
    cases = [("simple", dict(min_radius=-1.0), "min_radius"), ("simple", dict(steering="bang"), "steering"),
             ("complex", dict(stop_turn_angle_deg=200.0), "stop_turn_angle_deg"),
             ("complex", dict(stop_turn_cooldown=1.5), "stop_turn_cooldown"),
             ("complex", dict(safe_zone="yes"), "safe_zone"),
             ("strombom", dict(r_a=0.0), "r_a"), ("strombom", dict(noise=float("nan")), "noise"),
             ("simple", dict(unknown_key=1), "unknown_key"), ("strombom", dict(roadmap="prm"), "roadmap")]
    for name, params, key in cases:
        with pytest.raises(ValueError, match=key):
            make_controller(name, **params)
    bad = tmp_path / "bad.yaml"
    bad.write_text("safe_margin: -3\n")
    with pytest.raises(ValueError, match="safe_margin"):
        load_params(ComplexRuleParams, bad)
    bad.write_text("no_such_key: 1\n")
    with pytest.raises(ValueError, match="no_such_key"):
        make_controller("complex", params_file=str(bad))
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("dqn-not-registered")


def test_shipped_yaml_files_are_the_defaults():
    for name, cls in (("simple", SimpleRuleParams), ("complex", ComplexRuleParams), ("strombom", StrombomParams)):
        path = default_params_file(name)
        assert path is not None and path.name == f"{name}.yaml"
        assert load_params(cls, path) == cls()


def test_an_unset_milestone_distance_is_the_planners():
    """One home: the rules' YAMLs leave it null, and null is herd_planner's PlannerParams value."""
    from herd_planner.params import PlannerParams

    for cls in (SimpleRuleParams, ComplexRuleParams, StrombomParams):
        assert cls().milestone_distance == PlannerParams().milestone_distance == 25.0
        assert cls(milestone_distance=40.0).milestone_distance == 40.0
        with pytest.raises(ValueError, match="milestone_distance"):
            cls(milestone_distance=0.0)


def test_the_rules_are_installed_under_their_names():
    """herd_baselines' setup.py declares them in the herd.controllers entry-point group."""
    assert set(NAMES) <= set(available())
    assert controller_factory("complex") is ComplexRule
    assert make_controller("simple", min_radius=5.0).params.min_radius == 5.0


def test_runs_are_deterministic_batched_or_single():
    cfg = SimConfig().replace(episode={"max_steps": 700})
    episodes = [make_episode("filter-1", s, cfg) for s in (0, 1)]
    for name in NAMES:
        batch, _ = run_episodes(episodes, lambda: make_controller(name), cfg)
        again, _ = run_episodes(episodes, lambda: make_controller(name), cfg)
        single, _ = run_episodes(episodes[1:], lambda: make_controller(name), cfg)
        key = [(r.status, r.steps, r.shepherd_path_m) for r in batch]
        assert key == [(r.status, r.steps, r.shepherd_path_m) for r in again]
        assert key[1] == (single[0].status, single[0].steps, single[0].shepherd_path_m)


def test_arrive_force_is_the_exact_inverse_of_the_shepherd_dynamics():
    cfg = SimConfig()
    st = Steering(cfg)
    v0 = np.array([20.0, -10.0])
    wanted = np.array([6.0, 4.0])
    force = st.displace(v0, wanted)
    assert np.hypot(*force) < cfg.shepherd.max_force
    p, v = np.zeros(2), v0.copy()
    sh, dt, ppm = cfg.shepherd, cfg.world.dt, cfg.world.px_per_m
    for _ in range(cfg.episode.frame_skip):  # herd_sim.dynamics' shepherd update
        v = v + dt * (force * ppm - sh.damping * v) / sh.mass
        p = p + v * dt
    assert np.allclose(p, wanted)


def test_a_memoryless_stop_turn_is_decided_afresh_at_every_decision():
    """stop_turn_memory=False: the trigger's test alone, each decision; no release, cooldown or
    stored direction (the front follows the current velocity)."""
    c = ComplexRule(stop_turn_memory=False)
    c.reset(_open_world(), SimConfig(), 0)
    c.act(_obs(FLOCK, [0.0, 10.0], [70.0, 124.0]))
    assert c.mode == "stop_turn" and c.stop_turns == 1
    # 2 px/s: the rule with memory keeps stopping (above its 1.5 px/s release); this one does
    # not (below the 3 px/s trigger), and it starts again at once (no cooldown).
    c.act(_obs(FLOCK, [0.0, 2.0], [105.0, 150.0]))
    assert c.mode == "drive"
    c.act(_obs(FLOCK, [0.0, -10.0], [105.0, 150.0]))
    assert c.mode == "stop_turn" and c.stop_turns == 2
    g = find_groups(np.array(FLOCK), 25.0, 10.0)[0]
    assert np.allclose(c.target, g.centre + np.array([0.0, -1.0]) * (g.radius + 12.5))
    kept = ComplexRule()
    kept.reset(_open_world(), SimConfig(), 0)
    kept.act(_obs(FLOCK, [0.0, 10.0], [70.0, 124.0]))
    kept.act(_obs(FLOCK, [0.0, 2.0], [105.0, 150.0]))
    assert kept.mode == "stop_turn" and kept.stop_turns == 1



def test_a_rule_compiles_its_kernels_when_it_resets_not_in_its_first_decision(monkeypatch):
    # A cold numba compile (~2 s) inside act would outlast the simulator's 2 s decision timeout.
    from herd_baselines import group_kernel

    calls = []
    monkeypatch.setattr(group_kernel, "warm_up", lambda: calls.append("warm"))
    c = ComplexRule()
    c.reset(_open_world(), SimConfig(), 0)
    assert calls == ["warm"]
    c.act(_obs(FLOCK, [0.0, 0.0], [70.0, 124.0]))
    assert calls == ["warm"]
