"""Double DQN on the compact state with a clone as a fixed prior (herd_policy.state_dqn)."""

import json

import numpy as np
import pytest

from herd_policy.state_dqn import (NStep, PriorGreedy, Replay, StateDQNConfig, load_policy, main, q_network,
                                   train)
from herd_policy.state_view import state_dim


def test_the_policy_starts_as_the_clone_greedy_action_for_greedy_action(tiny_state_clone):
    import torch

    from herd_policy.state_realizability import load_student

    prior, _ = load_student(tiny_state_clone)
    q = q_network(state_dim(3), 64, 32)
    x = torch.from_numpy(np.random.default_rng(0).normal(size=(500, state_dim(3))).astype(np.float32))
    with torch.no_grad():
        assert torch.equal(q(x), torch.zeros(500, 64))
        for tau in (0.1, 1.0, 3.0):
            assert torch.equal(PriorGreedy(q, prior, tau)(x).argmax(1), prior(x).argmax(1))


def test_n_step_rows_carry_discounted_returns_and_bootstrap_only_where_the_episode_goes_on():
    g = 0.5
    ns = NStep(2, g)
    lp = np.zeros(4, np.float32)
    ns.push("s0", lp, 0, 1.0)
    assert ns.ready("s1", lp) == []
    ns.push("s1", lp, 1, 2.0)
    (row,) = ns.ready("s2", lp)
    assert row[0] == "s0" and row[2] == 0 and row[3] == pytest.approx(1.0 + g * 2.0)
    assert row[4] == "s2" and row[6] == pytest.approx(g ** 2)
    ns.push("s2", lp, 2, 4.0)
    # a success: the remaining rows end (no bootstrap)
    rows = ns.flush(None, None, terminal=True)
    assert [r[0] for r in rows] == ["s1", "s2"]
    assert rows[0][3] == pytest.approx(2.0 + g * 4.0) and rows[1][3] == pytest.approx(4.0)
    assert all(r[4] is None and r[6] == 0.0 for r in rows)
    # a timeout: the remaining rows bootstrap from the last state, discounted by their length
    ns.push("t0", lp, 0, 1.0)
    ns.push("t1", lp, 0, 1.0)
    ns.push("t2", lp, 0, 1.0)
    assert len(ns.ready("t3", lp)) == 2
    (row,) = ns.flush("t3", lp, terminal=False)
    assert row[0] == "t2" and row[4] == "t3" and row[6] == pytest.approx(g)


def test_the_replay_ring_keeps_the_newest_rows_and_round_trips_its_state():
    r = Replay(3, 2, 4)
    for k in range(5):
        r.add(np.full(2, k), np.full(4, -k), k % 4, float(k), None if k == 4 else np.full(2, k + 1), None, 0.9)
    assert r.size == 3 and sorted(r.ret.tolist()) == [2.0, 3.0, 4.0]
    assert np.all(r.xn[r.ret == 4.0] == 0.0)
    other = Replay(3, 2, 4)
    other.load(r.state())
    for name in Replay.FIELDS:
        assert np.array_equal(getattr(other, name), getattr(r, name))
    batch = r.sample(np.random.default_rng(0), 8)
    assert len(batch) == 7 and batch[0].shape == (8, 2) and batch[1].shape == (8, 4)
    with pytest.raises(ValueError, match="capacity"):
        Replay(2, 2, 4).load(r.state())


@pytest.mark.parametrize("field,value", [("tau", -1.0), ("tau", float("nan")), ("gamma", 0.0), ("explore", 1.5),
                                         ("decisions", 0), ("n_step", 0), ("lr", 0.0), ("batch", 10 ** 7),
                                         ("warmup", -1)])
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        StateDQNConfig(**{field: value})


def _tiny(tiny_state_clone, **kw):
    base = dict(prior=str(tiny_state_clone), decisions=64, envs=4, eval_episodes=1, eval_every=32, max_steps=60,
                learn_start=16, batch=8, replay=500, warmup=16, hidden=16, target_every=5, n_step=3)
    base.update(kw)
    return StateDQNConfig(**base)


def test_a_tiny_run_trains_checkpoints_resumes_and_writes_a_policy_the_controller_runs(tiny_state_clone, tmp_path):
    import torch

    from herd_policy.state_policy import StateDQNController
    from herd_policy.state_realizability import StateRealizabilityConfig, run
    from herd_sim.control import run_batch
    from herd_sim.controllers import available
    from herd_sim.episode import make_episode

    out = tmp_path / "run"
    s = train(_tiny(tiny_state_clone, decisions=32), out, log=lambda m: None)
    assert [r["decisions"] for r in s["curve"]] == [0, 32]
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ck["counters"]["decisions"] == 32 and ck["replay"]["size"] > 0 and ck["updates"] > 0
    # resume with a longer run: the curve goes on from the checkpoint; other changes are refused
    with pytest.raises(ValueError, match="another config"):
        train(_tiny(tiny_state_clone, decisions=32, tau=2.0), out, resume=True, log=lambda m: None)
    s = train(_tiny(tiny_state_clone, decisions=64), out, resume=True, log=lambda m: None)
    assert [r["decisions"] for r in s["curve"]] == [0, 32, 64]
    policy, frame = load_policy(out / "policy.pt")
    assert frame == "milestone" and policy.tau == 0.3
    # the controller acts as the trainer's evaluation does, episode for episode
    assert "state-dqn" in available()
    sc = StateRealizabilityConfig(max_steps=120, envs=4)
    cfg = sc.sim_config()
    episodes = [make_episode(k, 2_000_000 + j, cfg) for k in sc.scenarios for j in range(2)]
    _, _, measured = run(episodes, cfg, sc, net=policy)
    ctrls = [StateDQNController(model=str(out / "policy.pt")) for _ in episodes]
    assert ctrls[0].name == "state-dqn"
    results, _ = run_batch(episodes, ctrls, cfg)
    assert sorted((r["scenario"], r["seed"], r["status"], r["steps"]) for r in measured) == \
        sorted((r.scenario, r.seed, r.status, r.steps) for r in results)
    shipped = StateDQNController()  # the shipped policy, from the installed share folder
    assert shipped.model_path.name == "state-dqn-filter.pt" and shipped.frame == "milestone"
    assert shipped.net.tau == 0.3


def test_resume_continues_where_the_checkpoint_stopped(tiny_state_clone, tmp_path):
    out = tmp_path / "run"
    train(_tiny(tiny_state_clone), out, log=lambda m: None)
    whole = json.loads((out / "summary.json").read_text())
    assert [r["decisions"] for r in whole["curve"]] == [0, 32, 64]
    logs = []
    again = train(_tiny(tiny_state_clone), out, resume=True, log=logs.append)
    assert logs[0] == "resumed at 64 decisions"
    assert again["curve"] == whole["curve"]  # nothing left to do: the same curve, no new rows


def test_the_command_line_refuses_a_missing_or_foreign_prior(tmp_path, capsys, tiny_state_clone):
    assert main(["--out", str(tmp_path / "x"), "--prior", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not a state-dqn policy file"):
        load_policy(tiny_state_clone)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not torch")
    with pytest.raises(ValueError, match="bad.pt"):
        load_policy(bad)


def test_the_defaults_are_the_shipped_models_regime():
    """state-dqn-filter.md's config hash: `state_dqn` with no flags trains the shipped regime."""
    from herd_policy.state_dqn import config_sha256

    assert config_sha256(StateDQNConfig()).startswith("b2d7ff1441ce5fab")
