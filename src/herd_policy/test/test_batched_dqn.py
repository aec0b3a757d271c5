"""DQN controllers acting on a batch of environments (herd_sim.control's batch protocol): the
rows are the per-episode path's, bit for bit; controllers from one model file share one network;
a rule and DQNs mix in one run_batch."""

import os

import numpy as np
import pytest
import torch

import herd_policy.controller as ctl
from herd_policy.controller import DQNController
from herd_policy.fallback import DQNWithFallback
from herd_sim.control import run_batch
from herd_sim.controllers import make_controller
from herd_sim.episode import make_episode
from herd_sim.evaluate import run_chunk
from herd_sim.params import SimConfig


def _rows(tiny_model, batch_act: bool, controllers=("dqn", "dqn-fallback", "simple")):
    job = dict(scenario="filter-0", options={}, sim=dict(max_steps=200), seeds=[0, 1, 2, 3],
               controllers=list(controllers), quiet=True, batch_act=batch_act,
               params={"dqn": {"model": str(tiny_model), "epsilon": 0.3},
                       "dqn-fallback": {"model": str(tiny_model), "stall_decisions": 5}})
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in run_chunk(job)]


def test_the_batched_path_gives_the_per_episode_rows(tiny_model, monkeypatch):
    calls = []
    original = DQNController.q_batch

    def counting(net, stacked, margin=None):
        calls.append(stacked.shape[0])
        return original(net, stacked, margin)

    per_episode = _rows(tiny_model, batch_act=False)
    monkeypatch.setattr(DQNController, "q_batch", staticmethod(counting))
    batched = _rows(tiny_model, batch_act=True)
    assert calls and max(calls) == 4  # one pass per decision for the four episodes of a controller
    assert batched == per_episode
    assert {r["controller"] for r in batched} == {"dqn", "dqn-fallback", "simple"}
    assert any(r["modes"].get("fallback") for r in batched if r["controller"] == "dqn-fallback")


def test_the_guard_recomputes_close_rows_as_a_batch_of_one(tiny_model):
    ctrl = DQNController(str(tiny_model))
    torch.manual_seed(3)
    stacked = torch.randint(0, 256, (6, 4, 84, 84), dtype=torch.uint8).numpy()
    with torch.inference_mode():
        alone = np.concatenate([ctrl.net(torch.from_numpy(stacked[k:k + 1].copy())).numpy() for k in range(6)])
    assert np.array_equal(DQNController.q_batch(ctrl.net, stacked, margin=np.inf), alone)  # every row recomputed
    assert np.array_equal(DQNController.q_batch(ctrl.net, stacked).argmax(1), alone.argmax(1))


def test_controllers_of_one_model_file_share_one_network(tiny_model, tmp_path):
    a, b = DQNController(str(tiny_model)), DQNController(str(tiny_model))
    assert a.net is b.net and a.meta is not b.meta
    copy = tmp_path / "copy.pt"
    copy.write_bytes(tiny_model.read_bytes())
    c = DQNController(str(copy))
    assert c.net is not a.net
    os.utime(copy, ns=(1, 1))  # a changed file is loaded again
    assert DQNController(str(copy)).net is not c.net


def test_a_rule_and_dqns_mix_in_one_batch(tiny_model):
    cfg = SimConfig().replace(episode={"max_steps": 150})
    episodes = [make_episode("filter-1", s, cfg) for s in range(3)]
    made = lambda: [DQNController(str(tiny_model)), make_controller("simple"), DQNController(str(tiny_model)),
                    DQNWithFallback(model=str(tiny_model)), DQNWithFallback(model=str(tiny_model))]
    specs = [episodes[0], episodes[0], episodes[1], episodes[2], episodes[1]]
    batched, _ = run_batch(specs, made(), cfg)
    alone = [run_batch([e], [c], cfg)[0][0] for e, c in zip(specs, made())]
    assert [(r.status, r.steps, r.shepherd_path_m, r.flock_path_m) for r in batched] == \
        [(r.status, r.steps, r.shepherd_path_m, r.flock_path_m) for r in alone]


@pytest.fixture(autouse=True)
def _fresh_cache():
    ctl.clear_model_cache()
    yield
    ctl.clear_model_cache()


def test_warming_up_changes_no_decision(tiny_model):
    """The nodes' start-up pass (``warm_up``) keeps no state: an episode is the same after it."""
    cfg = SimConfig().replace(episode={"max_steps": 150})
    episode = make_episode("filter-1", 5, cfg)
    cold = run_batch([episode], [DQNWithFallback(model=str(tiny_model))], cfg)[0][0]
    ctl.clear_model_cache()
    warm = DQNWithFallback(model=str(tiny_model))
    warm.warm_up()
    (again,), _ = run_batch([episode], [warm], cfg)
    assert (again.status, again.steps, again.shepherd_path_m) == (cold.status, cold.steps, cold.shepherd_path_m)
