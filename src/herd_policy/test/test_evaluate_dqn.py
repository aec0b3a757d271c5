"""`herd_sim evaluate --controller dqn`: the model file and the acting epsilon reach the
controller, and bad values are refused before anything runs."""

import csv
import json

import numpy as np
import pytest
import torch

from herd_sim.evaluate import main
from herd_policy.controller import DQNController
from herd_policy.env import EnvConfig
from herd_policy.model import save_model
from herd_policy.network import QNetwork
from herd_sim.control import Observation
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


@pytest.fixture
def model(tmp_path):
    torch.manual_seed(0)
    return save_model(tmp_path / "m.pt", QNetwork(), EnvConfig(), {"regime": "test"}, "abc", 1)


def _forces(ctrl, n=40):
    """The controller's forces at one fixed state, decided ``n`` times."""
    sim = SimConfig()
    spec = make_episode("filter-0", 2, sim)
    ctrl.reset(spec.scene.world, sim, seed=2)
    s = spec.initial
    obs = Observation(sheep_pos=s.sheep_pos[0], sheep_vel=s.sheep_vel[0], shepherd_pos=s.shepherd_pos[0],
                      shepherd_vel=s.shepherd_vel[0], goal=spec.scene.world.goal, goal_radius=10.0, step=0)
    forces, actions = [], []
    for _ in range(n):
        forces.append(ctrl.act(obs))
        actions.append(int(np.argmax(ctrl.last_q)))
    return np.array(forces), actions


def test_epsilon_one_acts_at_random_and_zero_is_greedy(model):
    forces, _ = _forces(DQNController(str(model)))
    angles = np.degrees(np.arctan2(forces[:, 1], forces[:, 0]))
    spread = np.ptp((angles - angles[0] + 180) % 360 - 180)
    assert spread <= 45.0  # one greedy direction, +-22.5 deg of angle noise
    forces, _ = _forces(DQNController(str(model), epsilon=1.0))
    angles = np.degrees(np.arctan2(forces[:, 1], forces[:, 0]))
    assert np.ptp((angles - angles[0] + 180) % 360 - 180) > 90.0  # random directions


@pytest.mark.parametrize("eps", ["-0.1", "1.5", "nan"])
def test_a_bad_epsilon_is_refused(model, eps, capsys):
    assert main(["--controller", "dqn", "--model", str(model), "--epsilon", eps, "--episodes", "1"]) == 2
    assert "--epsilon" in capsys.readouterr().err


def test_the_cli_runs_a_dqn_model_with_epsilon(model, tmp_path):
    out = tmp_path / "eval"
    assert main(["--controller", "dqn", "--model", str(model), "--epsilon", "0.5", "--scenario", "filter-0",
                 "--episodes", "1", "--max-steps", "20", "--workers", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [(r["controller"], r["steps"]) for r in rows] == [("dqn", "20")]
    used = json.loads((out / "summary.json").read_text())["controller_params"]["dqn"]
    assert used["epsilon"] == 0.5 and used["model"].endswith("m.pt")


def test_without_a_model_the_dqn_is_the_shipped_default(capsys):
    from herd_policy.model import DEFAULT_MODEL, resolve_model_path

    ctrl = DQNController()
    assert ctrl.meta == DQNController(str(resolve_model_path(DEFAULT_MODEL))).meta
    assert main(["--controller", "dqn", "--scenario", "open", "--episodes", "1", "--max-steps", "10",
                 "--workers", "1"]) == 0
    assert "| open | dqn | 1 |" in capsys.readouterr().out


def test_a_missing_model_is_refused_naming_the_file(tmp_path, capsys):
    assert main(["--controller", "dqn", "--model", str(tmp_path / "gone.pt"), "--episodes", "1"]) == 2
    assert "gone.pt" in capsys.readouterr().err


def test_a_model_knows_the_scenes_it_was_trained_on(model):
    """The experiment suites run a learned model only on its training scenes."""
    assert DQNController(str(model)).trained_scenarios == tuple(EnvConfig().scenarios) == ("filter-0", "filter-1")
    assert DQNController().trained_scenarios == ("filter-0", "filter-1")  # the shipped model (from its training config)
