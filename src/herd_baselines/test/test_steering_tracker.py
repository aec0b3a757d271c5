"""The complex rule's tracker (complex-steering): for the rule's own plan target it gives exactly
the rule's force; as a controller it is the complex rule."""

from __future__ import annotations

import logging

import numpy as np

from herd_baselines.complex_rule import ComplexRule
from herd_baselines.steering_tracker import ComplexSteering
from herd_sim.control import Controller, Observation, observe
from herd_sim.controllers import make_controller
from herd_sim.episode import HerdSim, make_episode
from herd_sim.params import SimConfig


def _lockstep(kind: str, seed: int, decisions: int):
    """A complex rule and a tracker side by side on one episode: (rule force, tracker force, mode)
    per decision, the tracker fed the rule's plan target through steering_target + track."""
    cfg = SimConfig()
    spec = make_episode(kind, seed, cfg)
    sim = HerdSim([spec], cfg)
    rule, tracker = ComplexRule(), ComplexSteering()
    rule.reset(spec.scene.world, cfg, spec.seed)
    tracker.reset(spec.scene.world, cfg, spec.seed)
    out = []
    for _ in range(decisions):
        if sim.done[0]:
            break
        obs = observe(sim, 0)
        force = rule.act(obs)
        target = tracker.steering_target(obs)
        np.testing.assert_array_equal(target, rule.target)
        assert tracker.mode == rule.mode
        out.append((force, tracker.track(obs, target), rule.mode, rule.subgoal, tracker.subgoal))
        sim.step(force[None])
    return out


def test_track_of_the_rules_own_target_is_the_rules_force():
    modes = set()
    checked = 0
    for kind, seed in (("filter-0", 3), ("filter-1", 4)):
        for force, tracked, mode, sub_rule, sub_tracker in _lockstep(kind, seed, 300):
            modes.add(mode)
            if mode == "stop_turn":  # its zone is 0.1 % smaller (module docstring)
                continue
            np.testing.assert_array_equal(tracked, force)
            np.testing.assert_array_equal(sub_tracker, sub_rule)
            checked += 1
    assert checked > 300
    assert "drive" in modes


def test_complex_steering_is_the_complex_rule_as_a_controller():
    c = make_controller("complex-steering")
    assert isinstance(c, ComplexSteering) and isinstance(c, Controller)
    cfg = SimConfig()
    spec = make_episode("filter-1", 7, cfg)
    sims = [HerdSim([spec], cfg), HerdSim([spec], cfg)]
    a, b = ComplexRule(), c
    for ctrl in (a, b):
        ctrl.reset(spec.scene.world, cfg, spec.seed)
    for _ in range(60):
        fa, fb = a.act(observe(sims[0], 0)), b.act(observe(sims[1], 0))
        np.testing.assert_array_equal(fa, fb)
        sims[0].step(fa[None])
        sims[1].step(fb[None])


def test_track_is_memoryless_apart_from_the_rules_plan():
    """Tracking some other point never changes what the rule plans next."""
    cfg = SimConfig()
    spec = make_episode("filter-0", 9, cfg)
    sim = HerdSim([spec], cfg)
    rule, tracker = ComplexRule(), ComplexSteering()
    rule.reset(spec.scene.world, cfg, spec.seed)
    tracker.reset(spec.scene.world, cfg, spec.seed)
    for _ in range(40):
        obs = observe(sim, 0)
        force = rule.act(obs)
        target = tracker.steering_target(obs)
        np.testing.assert_array_equal(target, rule.target)
        elsewhere = tracker.track(obs, target + np.array([30.0, -20.0]))
        assert np.all(np.isfinite(elsewhere)) and np.hypot(*elsewhere) <= cfg.shepherd.max_force + 1e-9
        sim.step(force[None])


def test_unusable_observations_give_zero_force(caplog):
    t = ComplexSteering()
    empty = Observation(np.zeros((0, 2)), np.zeros((0, 2)), np.array([10.0, 10.0]), np.zeros(2),
                        np.array([200.0, 200.0]), 25.0, 0)
    with caplog.at_level(logging.WARNING):
        assert t.steering_target(empty) is None
        np.testing.assert_array_equal(t.track(empty, np.array([50.0, 50.0])), np.zeros(2))
    ok = Observation(np.array([[100.0, 100.0], [105.0, 100.0]]), np.zeros((2, 2)), np.array([60.0, 60.0]),
                     np.zeros(2), np.array([200.0, 200.0]), 25.0, 0)
    np.testing.assert_array_equal(t.track(ok, np.array([np.nan, 1.0])), np.zeros(2))
    assert np.hypot(*t.track(ok, np.array([90.0, 90.0]))) > 0  # before reset: an open world
