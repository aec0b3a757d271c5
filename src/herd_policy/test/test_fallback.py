"""The DQN with a rule-based recovery: the rule acts from a crossed termination limit until the
flock is back inside the penalty thresholds, the DQN sees every frame, bad parameters raise."""

import csv
import json

import numpy as np
import pytest
import torch

from herd_sim.evaluate import main
from herd_sim.controllers import make_controller
from herd_policy.env import EnvConfig
from herd_policy.fallback import DQNWithFallback, FallbackParams
from herd_policy.model import save_model
from herd_policy.network import QNetwork
from herd_sim.control import Controller, Observation
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


class RecordingDQN:
    """Stands in for the DQN: a fixed, recognisable force; counts the frames it was shown."""

    name = "dqn"
    subgoal = None
    FORCE = np.array([123.0, -45.0])

    def __init__(self, geodesics=()):
        self.frames = 0
        self.geodesics = list(geodesics)  # px, one per decision (then the last one again)
        self.last_geodesic = float("inf")

    def reset(self, world, cfg, seed):
        self.frames = 0

    def act(self, obs):
        self.frames += 1
        if self.geodesics:
            self.last_geodesic = self.geodesics.pop(0) if len(self.geodesics) > 1 else self.geodesics[0]
        return self.FORCE.copy()


@pytest.fixture
def scene():
    sim = SimConfig()
    spec = make_episode("filter-0", 2, sim)
    return spec, sim


def _obs(spec, sheep, shepherd):
    return Observation(sheep_pos=np.asarray(sheep, float), sheep_vel=np.zeros((len(sheep), 2)),
                       shepherd_pos=np.asarray(shepherd, float), shepherd_vel=np.zeros(2),
                       goal=spec.scene.world.goal, goal_radius=10.0, step=0)


def _flock(centre, radius):
    """Three sheep whose flock radius (largest distance to their mean) is ``radius`` px."""
    c = np.asarray(centre, float)
    return np.stack([c + [radius, 0.0], c + [-radius / 2, radius * 0.8], c + [-radius / 2, -radius * 0.8]])


def test_the_rule_acts_between_a_crossed_limit_and_the_penalty_thresholds(scene):
    spec, sim = scene
    dqn = RecordingDQN()
    ctrl = DQNWithFallback(dqn=dqn, stall_decisions=0)  # the limits alone
    assert isinstance(ctrl, Controller)
    ctrl.reset(spec.scene.world, sim, seed=2)
    centre = spec.initial.sheep_pos[0].mean(axis=0)
    shepherd = centre + [0.0, -20.0]
    steps = [(10.0, "dqn"),       # compact flock: the DQN
             (28.0, "dqn"),       # above the 25 px penalty, below the 30 px limit: still the DQN
             (35.0, "fallback"),  # past the termination limit: the rule
             (28.0, "fallback"),  # not yet back inside 25 px: the rule still (hysteresis)
             (20.0, "dqn")]       # back: the DQN again
    for radius, who in steps:
        force = ctrl.act(_obs(spec, _flock(centre, radius), shepherd))
        assert ctrl.mode == who, (radius, ctrl.mode)
        assert np.array_equal(force, RecordingDQN.FORCE) == (who == "dqn")
        assert np.all(np.isfinite(force))
    assert dqn.frames == len(steps)  # the DQN's frame stack saw the rule's decisions too
    assert ctrl.fallback_decisions == 2 and ctrl.mode_counts == {"dqn": 3, "fallback": 2, "limit": 2}


def test_a_shepherd_far_from_the_flock_hands_over_too(scene):
    spec, sim = scene
    ctrl = DQNWithFallback(dqn=RecordingDQN(), stall_decisions=0)
    ctrl.reset(spec.scene.world, sim, seed=2)
    centre = spec.initial.sheep_pos[0].mean(axis=0)
    ctrl.act(_obs(spec, _flock(centre, 5.0), centre + [0.0, -65.0]))
    assert ctrl.mode == "fallback"
    ctrl.act(_obs(spec, _flock(centre, 5.0), centre + [0.0, -55.0]))
    assert ctrl.mode == "fallback"  # 55 px > the 50 px exit threshold
    ctrl.act(_obs(spec, _flock(centre, 5.0), centre + [0.0, -45.0]))
    assert ctrl.mode == "dqn"
    ctrl.reset(spec.scene.world, sim, seed=3)
    assert ctrl.mode == "dqn" and ctrl.fallback_decisions == 0


def test_a_stalled_dqn_hands_over_until_the_rule_makes_progress(scene):
    spec, sim = scene
    # Geodesic distance of the flock centre per decision: progress to 100 px, then 3 decisions
    # within 5 px of that best (a stall at stall_decisions = 3), then the rule brings it to 96
    # (not yet 5 px better) and 94 (better: the DQN again).
    dqn = RecordingDQN([120.0, 110.0, 100.0, 99.0, 98.0, 97.0, 96.0, 94.0, 93.0])
    ctrl = DQNWithFallback(dqn=dqn, stall_decisions=3, stall_progress=5.0)
    ctrl.reset(spec.scene.world, sim, seed=2)
    centre = spec.initial.sheep_pos[0].mean(axis=0)
    obs = _obs(spec, _flock(centre, 5.0), centre + [0.0, -20.0])  # compact: no limit crossed
    modes = []
    for _ in range(9):
        ctrl.act(obs)
        modes.append(ctrl.mode)
    assert modes == ["dqn"] * 5 + ["fallback"] * 2 + ["dqn"] * 2
    assert ctrl.mode_counts["stall"] == 2 and ctrl.mode_counts["limit"] == 0
    # With the watchdog off the same run never hands over.
    quiet = DQNWithFallback(dqn=RecordingDQN([120.0, 110.0, 100.0, 99.0]), stall_decisions=0)
    quiet.reset(spec.scene.world, sim, seed=2)
    for _ in range(20):
        quiet.act(obs)
    assert quiet.fallback_decisions == 0


def test_a_broken_observation_gets_zero_force(scene, caplog):
    spec, sim = scene
    dqn = RecordingDQN()
    ctrl = DQNWithFallback(dqn=dqn)
    ctrl.reset(spec.scene.world, sim, seed=2)
    sheep = _flock(spec.initial.sheep_pos[0].mean(axis=0), 5.0)
    sheep[1, 0] = np.nan
    assert np.array_equal(ctrl.act(_obs(spec, sheep, [50.0, 50.0])), np.zeros(2))
    assert dqn.frames == 0


def test_the_shipped_yaml_is_the_defaults():
    from pathlib import Path

    from herd_sim.controllers import load_params

    path = Path(__file__).resolve().parents[1] / "config" / "fallback.yaml"
    assert load_params(FallbackParams, path) == FallbackParams()


@pytest.mark.parametrize("bad", [dict(exit_radius=31.0), dict(exit_distance=61.0), dict(enter_radius=float("nan")),
                                 dict(enter_distance=-1.0), dict(rule="dqn"), dict(rule=""),
                                 dict(stall_decisions=-1), dict(stall_decisions=2.5), dict(stall_progress=0.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        FallbackParams(**bad)


def test_an_unknown_rule_or_parameter_is_refused():
    with pytest.raises(ValueError, match="unknown controller"):
        DQNWithFallback(dqn=RecordingDQN(), rule="no_such_rule")
    with pytest.raises(ValueError, match="unknown fallback parameter.*stall_steps"):
        DQNWithFallback(dqn=RecordingDQN(), stall_steps=10)


def test_the_cli_runs_it_with_the_model_and_records_its_parameters(tmp_path):
    torch.manual_seed(0)
    model = save_model(tmp_path / "m.pt", QNetwork(), EnvConfig(), {"regime": "test"}, "abc", 1)
    assert isinstance(make_controller("dqn-fallback", model=str(model)), DQNWithFallback)
    # no --model: the shipped default drives (its loading is checked before any episode)
    assert main(["--controller", "dqn-fallback", "--episodes", "1", "--max-steps", "10", "--workers", "1"]) == 0
    out = tmp_path / "eval"
    assert main(["--controller", "dqn,dqn-fallback", "--model", str(model), "--scenario", "filter-0",
                 "--episodes", "1", "--max-steps", "20", "--workers", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [(r["controller"], r["steps"]) for r in rows] == [("dqn", "20"), ("dqn-fallback", "20")]
    used = json.loads((out / "summary.json").read_text())["controller_params"]["dqn-fallback"]
    assert used["rule"] == "simple" and used["enter_radius"] is None and used["stall_decisions"] == 50
    assert used["model"].endswith("m.pt")
