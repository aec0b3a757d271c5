"""Demonstrations (DQfD): configuration, collection in the training environment, mixed batches."""

import numpy as np
import pytest

from herd_policy.demos import DemoConfig, collect_demos, expert_agreement, mix
from herd_policy.env import HerdVecEnv
from herd_policy.expert import SnappedRule
from herd_policy.replay import PrioritizedReplay, ReplayConfig
from herd_sim.control import observe
from herd_sim.params import SimConfig

SIM = SimConfig().replace(episode={"violations": True, "max_steps": 200})


def test_demo_config_validation():
    assert not DemoConfig().enabled and DemoConfig(expert="complex").enabled
    for bad in ({"expert": 3}, {"decisions": -1}, {"expert": "complex", "decisions": 0},
                {"batch_fraction": 1.0}, {"batch_fraction": -0.1}, {"pretrain_updates": 1.5},
                {"expert": "no-such-rule"}):
        with pytest.raises(ValueError):
            DemoConfig(**bad)


def test_collect_stores_the_experts_decisions_in_the_training_environment():
    env = HerdVecEnv(3, SIM, seed=4)
    replay = PrioritizedReplay(ReplayConfig(capacity=100), rng=0)
    # The same expert, followed by hand on an identical environment, picks the same actions.
    twin = HerdVecEnv(3, SIM, seed=4)
    experts = [SnappedRule("complex") for _ in range(3)]
    for i, e in enumerate(experts):
        e.reset(twin.sim.episodes[i].scene.world, SIM, twin.sim.episodes[i].seed)
    first = np.array([e.rule_action(observe(twin.sim, i)) for i, e in enumerate(experts)])
    collect_demos(env, "complex", 40, replay, log=lambda *_: None)
    assert len(replay) == 40 and replay.added == 40
    assert replay.action[:3].tolist() == first.tolist()
    assert (replay.label[:40] == replay.action[:40]).all()  # demonstrations are their own labels
    assert set(np.unique(replay.action[:40])) <= set(range(8))


def test_collect_stops_at_the_requested_count_mid_batch():
    env = HerdVecEnv(4, SIM, seed=1)
    replay = PrioritizedReplay(ReplayConfig(capacity=50), rng=0)
    collect_demos(env, "simple", 10, replay, log=lambda *_: None)
    assert replay.added == 10


def test_mix_concatenates_agent_first_and_flags_demonstrations():
    replay = PrioritizedReplay(ReplayConfig(capacity=64), rng=1)
    obs = np.random.default_rng(0).integers(0, 255, size=(8, 4, 84, 84), dtype=np.uint8)
    replay.add(obs, np.arange(8), np.ones(8), obs, np.zeros(8, bool))
    a, d = replay.sample(5), replay.sample(3)
    m = mix(a, d)
    assert m.obs.shape == (8, 4, 84, 84) and m.n_agent == 5
    # Nothing was stored with labels: agent rows get none, demonstration rows their own action.
    assert m.label.tolist() == [-1] * 5 + d.action.tolist()
    assert m.action.tolist() == a.action.tolist() + d.action.tolist()
    assert (mix(a, None).label == -1).all()
    labelled = PrioritizedReplay(ReplayConfig(capacity=64), rng=1)
    labelled.add(obs, np.arange(8), np.ones(8), obs, np.zeros(8, bool), labels=7 - np.arange(8))
    b = labelled.sample(4)
    assert mix(b, None).label.tolist() == (7 - b.action).tolist()
    with pytest.raises(ValueError):
        mix(None, None)


def test_expert_agreement():
    q = np.array([[0.0, 1.0], [2.0, 1.0], [0.0, 3.0]])
    assert expert_agreement(q, [1, 0, 0]) == pytest.approx(2 / 3)
