"""The training pipeline end to end on a tiny budget: collect -> update -> checkpoint -> resume
-> evaluate, and the refusals that protect a run."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from herd_policy.controller import DQNController
from herd_policy.model import ModelError, load_model
from herd_policy.train import CheckpointError, train
from herd_policy.train_config import config_from_mapping, load_train_config
from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig

TINY = {
    "regime": "smoke", "total_decisions": 192, "n_envs": 4, "learning_starts": 64, "eval_every": 128,
    "eval_episodes": 1, "eval_max_steps": 60, "checkpoint_every_s": 1000.0, "threads": 1,
    "sim": {"episode": {"max_steps": 150, "violations": True}},
    "replay": {"capacity": 256}, "epsilon": {"mid_step": 64, "end_step": 128},
    "learner": {"target_sync": 20},
}


def test_smoke_run_collects_updates_checkpoints_resumes_and_evaluates(tmp_path):
    cfg = config_from_mapping(TINY)
    run = train(cfg, tmp_path, log=lambda *_: None)
    for name in ("checkpoint.pt", "replay.npz", "model.pt", "train.csv", "eval.csv", "learning_curve.png", "config.yaml"):
        assert (run / name).is_file(), name
    import torch

    first = torch.load(run / "checkpoint.pt", weights_only=False)["counters"]
    assert first["decisions"] == 192
    assert first["updates"] == (192 - 64) // 4 + 1
    more = config_from_mapping({**TINY, "total_decisions": 256})
    train(more, tmp_path, log=lambda *_: None)
    second = torch.load(run / "checkpoint.pt", weights_only=False)["counters"]
    assert second["decisions"] == 256 and second["updates"] == (256 - 64) // 4 + 1
    assert len((run / "eval.csv").read_text().strip().splitlines()) == 1 + 2  # header + evals at 128, 256
    # every evaluated policy is kept as a snapshot, named by its decisions
    assert sorted(p.name for p in (run / "snapshots").iterdir()) == ["model_000000128.pt", "model_000000256.pt"]
    assert load_model(run / "snapshots" / "model_000000128.pt")[1]["decisions"] == 128

    # The shipped-model path: the file alone rebuilds the controller, which runs an episode.
    net, meta = load_model(run / "model.pt")
    assert meta["decisions"] == 256 and meta["config_hash"] == more.hash()
    sim = SimConfig().replace(episode={"max_steps": 50})
    results, _ = run_episodes([make_episode("filter-1", 3, sim)], lambda: DQNController(str(run / "model.pt")), sim)
    assert results[0].steps == 50 and results[0].status == "timeout"


def test_dqfd_run_collects_pretrains_mixes_and_resumes(tmp_path):
    dqfd = {**TINY, "regime": "smoke-dqfd", "total_decisions": 128,
            "demos": {"expert": "complex", "decisions": 48, "pretrain_updates": 6, "batch_fraction": 0.25,
                      "label_agent": True},
            "learner": {"target_sync": 20, "supervised": "softmax", "margin_weight": 10.0}}
    cfg = config_from_mapping(dqfd)
    assert cfg.hash() != config_from_mapping({**dqfd, "demos": {**dqfd["demos"], "expert": "simple"}}).hash()
    lines = []
    run = train(cfg, tmp_path, log=lines.append)
    import torch

    counters = torch.load(run / "checkpoint.pt", weights_only=False)["counters"]
    assert counters["pretrain_updates"] == 6 and counters["updates"] == (128 - 64) // 4 + 1
    assert (run / "demos.npz").is_file() and (run / "best_model.pt").is_file()
    from herd_policy.replay import PrioritizedReplay

    agent = PrioritizedReplay.load(run / "replay.npz")  # DAgger: the learner's transitions carry expert labels
    assert agent.added == 128 and (agent.label[:128] >= 0).all() and (agent.label[:128] < 8).all()
    assert any("48 demonstrations" in line for line in lines)
    # eval rows: after pre-training (decisions 0) and at 128
    assert [r.split(",")[0] for r in (run / "eval.csv").read_text().strip().splitlines()[1:]] == ["0", "128"]
    lines.clear()
    train(config_from_mapping({**dqfd, "total_decisions": 192}), tmp_path, log=lines.append)
    assert not any("demonstrations of snapped" in line for line in lines)  # kept, not collected again
    assert torch.load(run / "checkpoint.pt", weights_only=False)["counters"]["decisions"] == 192
    (run / "demos.npz").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="demos.npz"):
        train(config_from_mapping({**dqfd, "total_decisions": 256}), tmp_path, log=lambda *_: None)


def test_an_intervention_run_lets_the_expert_act_where_the_handover_says_and_labels_only_that(tmp_path):
    import torch

    from herd_policy.replay import PrioritizedReplay

    # stall after 2 decisions without 5 px of progress: in 48 decisions per env the expert acts
    cfg = config_from_mapping({**TINY, "regime": "smoke-intervene", "total_decisions": 192,
                               "sim": {"episode": {"max_steps": 150, "violations": True, "violation_patience": 50}},
                               "demos": {"expert": "simple", "decisions": 32, "pretrain_updates": 2,
                                         "intervene": True, "intervene_params": {"stall_decisions": 2}}})
    lines = []
    run = train(cfg, tmp_path, log=lines.append)
    counters = torch.load(run / "checkpoint.pt", weights_only=False)["counters"]
    agent = PrioritizedReplay.load(run / "replay.npz")
    labelled = agent.label[:agent.added] >= 0
    assert 0 < counters["intervened"] == labelled.sum() < agent.added  # no DAgger: the expert's rows only
    assert (agent.action[:agent.added][labelled] == agent.label[:agent.added][labelled]).all()  # it acted
    assert any("interventions" in line and "stall_decisions=2" in line for line in lines)
    # with a penalty, the learner's transition into each hand-over is terminal and pays it
    pen = {**cfg.to_dict(), "regime": "smoke-intervene-penalty"}
    pen["demos"] = {**pen["demos"], "intervention_penalty": -1000.0}
    run = train(config_from_mapping(pen), tmp_path, log=lambda *_: None)
    agent = PrioritizedReplay.load(run / "replay.npz")
    n = agent.added
    entering = agent.terminated[:n] & (agent.reward[:n] < -500)
    assert entering.any() and (agent.label[:n][entering] < 0).all()  # the learner's own decisions
    assert config_from_mapping(pen).hash() != cfg.hash()
    # beta 0: the hand-overs (and their penalties) happen, but the learner keeps acting in them
    mixed = {**pen, "regime": "smoke-intervene-beta0", "demos": {**pen["demos"], "intervene_beta": 0.0}}
    run = train(config_from_mapping(mixed), tmp_path, log=lambda *_: None)
    agent = PrioritizedReplay.load(run / "replay.npz")
    n = agent.added
    assert torch.load(run / "checkpoint.pt", weights_only=False)["counters"]["intervened"] == 0
    assert (agent.label[:n] < 0).all() and (agent.terminated[:n] & (agent.reward[:n] < -500)).any()
    # beta 0.5: the expert takes some of them; the draws resume where they stopped
    half = {**mixed, "regime": "smoke-intervene-beta", "demos": {**mixed["demos"], "intervene_beta": 0.5}}
    run = train(config_from_mapping(half), tmp_path, log=lambda *_: None)
    assert torch.load(run / "checkpoint.pt", weights_only=False)["counters"]["intervened"] > 0
    assert "mix" in torch.load(run / "checkpoint.pt", weights_only=False)["rngs"]
    assert len({config_from_mapping(c).hash() for c in (pen, mixed, half)}) == 3
    assert config_from_mapping({**pen, "demos": {**pen["demos"], "intervene_beta": 1.0}}).hash() == config_from_mapping(pen).hash()
    for bad in (1.5, -0.1, float("nan"), True):
        with pytest.raises(ValueError, match="intervene_beta"):
            config_from_mapping({**pen, "demos": {**pen["demos"], "intervene_beta": bad}})
    with pytest.raises(ValueError, match="intervene_beta needs demos.intervene"):
        config_from_mapping({**TINY, "demos": {"expert": "simple", "intervene_beta": 0.5}})
    with pytest.raises(ValueError, match="intervention_penalty"):
        config_from_mapping({**TINY, "demos": {"expert": "simple", "intervention_penalty": -50.0}})
    plain = config_from_mapping({**TINY, "demos": {"expert": "simple", "decisions": 32}})
    assert plain.hash() == config_from_mapping({**TINY, "demos": {"expert": "simple", "decisions": 32,
                                                                    "intervene": False}}).hash()
    assert plain.hash() != config_from_mapping({**TINY, "demos": {"expert": "simple", "decisions": 32,
                                                                    "intervene": True}}).hash()


def test_an_n_step_dqfd_run_links_its_transitions_and_resumes(tmp_path):
    import torch

    from herd_policy.replay import PrioritizedReplay

    nstep = {**TINY, "regime": "smoke-nstep", "total_decisions": 128, "replay": {"capacity": 256, "n_step": 3},
             "demos": {"expert": "simple", "decisions": 48, "pretrain_updates": 4, "batch_fraction": 0.25}}
    run = train(config_from_mapping(nstep), tmp_path, log=lambda *_: None)
    agent, demos = PrioritizedReplay.load(run / "replay.npz"), PrioritizedReplay.load(run / "demos.npz")
    for buf in (agent, demos):  # each environment's transitions are chained, episode by episode
        assert buf.config.n_step == 3 and (buf.succ[:buf.added] >= 0).sum() >= buf.added // 2
    _, last, _, disc = agent.n_step_returns(np.arange(64), 0.99)
    assert (disc <= 0.99 + 1e-6).all() and (disc < 0.98).any() and (last != np.arange(64)).any()
    train(config_from_mapping({**nstep, "total_decisions": 192}), tmp_path, log=lambda *_: None)
    assert torch.load(run / "checkpoint.pt", weights_only=False)["counters"]["decisions"] == 192


def test_resuming_with_a_different_config_is_refused(tmp_path):
    train(config_from_mapping({**TINY, "total_decisions": 64, "eval_every": 0}), tmp_path, log=lambda *_: None)
    other = config_from_mapping({**TINY, "total_decisions": 128, "eval_every": 0, "learner": {"lr": 3e-4}})
    with pytest.raises(CheckpointError, match="refusing to mix"):
        train(other, tmp_path, log=lambda *_: None)


def test_corrupt_checkpoint_names_the_file(tmp_path):
    cfg = config_from_mapping({**TINY, "total_decisions": 64, "eval_every": 0})
    run = train(cfg, tmp_path, log=lambda *_: None)
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="checkpoint.pt"):
        train(cfg, tmp_path, log=lambda *_: None)


def test_missing_and_corrupt_model_files_give_clear_errors(tmp_path):
    with pytest.raises(ModelError, match="not found: .*nope.pt"):
        load_model(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(ModelError, match="bad.pt"):
        load_model(bad)
    with pytest.raises(ModelError, match="bad.pt"):
        DQNController(str(bad))


def test_shipped_regimes_load_and_unknown_keys_are_refused(tmp_path):
    cfg = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter.yaml"))
    assert cfg.env.scenarios == ("filter-0", "filter-1")
    assert cfg.sim.episode.violations and cfg.sim.episode.max_steps == 6000
    assert cfg.sim.randomization.fear is None and cfg.sim.randomization.cohesion.low == 3.0
    dqfd = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd.yaml"))
    assert dqfd.demos.expert == "complex" and dqfd.env == cfg.env and dqfd.sim == cfg.sim
    assert not cfg.demos.enabled
    dagger = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dagger.yaml"))
    assert dagger.init_model == "filter-dqfd.pt"
    assert dagger.demos == dataclasses.replace(dqfd.demos, pretrain_updates=0)
    assert not dagger.sim.episode.violations and dagger.learner == dqfd.learner and dagger.env == dqfd.env
    # The bf16 learning-curve check is filter-dqfd with one switch flipped, nothing else.
    bf16 = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16.yaml"))
    assert bf16.learner.bf16 and not dqfd.learner.bf16
    assert dataclasses.replace(bf16, regime=dqfd.regime, learner=dataclasses.replace(bf16.learner, bf16=False)) == dqfd
    # The n-step check is the bf16 regime with 5-step returns, nothing else.
    nstep = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-nstep-bf16.yaml"))
    assert nstep.replay.n_step == 5 and bf16.replay.n_step == 1
    assert dataclasses.replace(nstep, regime=bf16.regime, replay=dataclasses.replace(nstep.replay, n_step=1)) == bf16
    # ... and the pixel check is the bf16 regime seeing sheep as pixels, rewards unchanged.
    pixels = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-pixels-bf16.yaml"))
    assert pixels.env.sheep_mode == "pixels" and bf16.env.sheep_mode == "circle"
    assert dataclasses.replace(pixels, regime=bf16.regime, env=dataclasses.replace(pixels.env, sheep_mode="circle")) == bf16
    # ... and the direct-expert check is the bf16 regime with the rule's steering law changed.
    direct = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-direct-bf16.yaml"))
    assert direct.demos.expert_params == {"steering": "direct"} and bf16.demos.expert_params == {}
    assert dataclasses.replace(direct, regime=bf16.regime, demos=dataclasses.replace(direct.demos, expert_params={})) == bf16
    assert direct.hash() != bf16.hash()
    # ... and the imitation-weight check fine-tunes the bf16 run with the supervised weight cut
    # to 1 and no pre-training, nothing else.
    w1 = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1.yaml"))
    assert w1.learner.margin_weight == 1.0 and bf16.learner.margin_weight == 10.0
    assert w1.init_model.endswith("model_002150000.pt") and not bf16.init_model
    assert dataclasses.replace(w1, regime=bf16.regime, init_model="",
                               learner=dataclasses.replace(w1.learner, margin_weight=10.0),
                               demos=dataclasses.replace(w1.demos, pretrain_updates=10000)) == bf16
    # ... and the free-episode check fine-tunes the w1 run where violations do not end episodes,
    # with the penalty past a termination limit bounded and exploration held at its end value.
    free = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-free.yaml"))
    assert not free.sim.episode.violations and w1.sim.episode.violations
    assert free.env.reward.termination_penalty == -10.0 and free.init_model.endswith("model_000900000.pt")
    assert dataclasses.replace(free, regime=w1.regime, init_model=w1.init_model,
                               sim=free.sim.replace(episode={"violations": True}),
                               env=dataclasses.replace(free.env, reward=w1.env.reward), epsilon=w1.epsilon) == w1
    # ... and the patience check differs from the free one only in ending episodes on violations
    # that last over 100 steps, with the termination penalty back at w1's -50.
    patience = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-patience.yaml"))
    assert patience.sim.episode.violations and patience.sim.episode.violation_patience == 100
    assert patience.env.reward == w1.env.reward and patience.init_model == free.init_model
    assert dataclasses.replace(patience, regime=free.regime, sim=free.sim, env=free.env) == free
    # ... and the intervention check is the patience one with the expert acting where the
    # dqn-fallback hand-over would (its default thresholds), a 500-step patience, and a later start.
    intervene = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-intervene.yaml"))
    assert intervene.demos.intervene and not patience.demos.intervene and intervene.demos.intervene_params == {}
    assert intervene.sim.episode.violation_patience == 500
    assert intervene.init_model.endswith("w1-patience__seed0/snapshots/model_000325008.pt")
    assert dataclasses.replace(intervene, regime=patience.regime, init_model=patience.init_model,
                               sim=patience.sim, demos=patience.demos) == patience
    penalty = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-intervene-penalty.yaml"))
    assert penalty.demos.intervention_penalty == -50.0 == penalty.env.reward.termination_penalty
    assert dataclasses.replace(penalty, regime=intervene.regime,
                               demos=dataclasses.replace(penalty.demos, intervention_penalty=None)) == intervene
    # ... and the dots check is the penalty one seeing each sheep over the circle, nothing else.
    dots = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-intervene-penalty-dots.yaml"))
    assert dots.env.sheep_mode == "circle+pixels" and penalty.env.sheep_mode == "circle"
    assert dataclasses.replace(dots, regime=penalty.regime, env=dataclasses.replace(dots.env, sheep_mode="circle")) == penalty
    # ... and the beta check is the dots one with the expert taking half of the hand-over decisions.
    beta = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-intervene-penalty-dots-beta.yaml"))
    assert beta.demos.intervene_beta == 0.5 and dots.demos.intervene_beta == 1.0
    assert dataclasses.replace(beta, regime=dots.regime, demos=dataclasses.replace(beta.demos, intervene_beta=1.0)) == dots
    with pytest.raises(ValueError, match="no_such_gain"):
        config_from_mapping({"demos": {"expert": "complex", "expert_params": {"no_such_gain": 1}}})
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"learning_rate": 1}))
    with pytest.raises(ValueError, match="unknown key"):
        load_train_config(str(bad))


def test_a_fine_tuning_run_starts_from_the_init_model_and_pins_it_by_content(tmp_path):
    import torch

    base = train(config_from_mapping({**TINY, "total_decisions": 64, "eval_every": 0}), tmp_path / "a",
                 log=lambda *_: None)
    init = tmp_path / "init.pt"
    init.write_bytes((base / "model.pt").read_bytes())
    # No update happens before learning_starts: the run's saved policy is the init model exactly.
    tune = config_from_mapping({**TINY, "regime": "tune", "total_decisions": 32, "learning_starts": 1000,
                                "eval_every": 0, "init_model": str(init)})
    lines = []
    run = train(tune, tmp_path / "b", log=lines.append)
    assert any("initialised from" in line and "init.pt" in line for line in lines)
    got, want = load_model(run / "model.pt")[0].state_dict(), load_model(init)[0].state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)
    # The hash follows the file's content, not its name: other weights, another run.
    h = tune.hash()
    copy = tmp_path / "copy.pt"
    copy.write_bytes(init.read_bytes())
    assert config_from_mapping({**TINY, "regime": "tune", "total_decisions": 32, "learning_starts": 1000,
                                "eval_every": 0, "init_model": str(copy)}).hash() == h
    train(config_from_mapping({**TINY, "total_decisions": 128, "eval_every": 0}), tmp_path / "a", log=lambda *_: None)
    init.write_bytes((base / "model.pt").read_bytes())
    assert tune.hash() != h


def test_a_missing_or_mismatched_init_model_is_refused_naming_the_file(tmp_path):
    with pytest.raises(ModelError, match="nope.pt"):
        train(config_from_mapping({**TINY, "init_model": str(tmp_path / "nope.pt")}), tmp_path, log=lambda *_: None)
    base = train(config_from_mapping({**TINY, "total_decisions": 64, "eval_every": 0}), tmp_path / "a",
                 log=lambda *_: None)
    pixels = {**TINY, "regime": "px", "env": {"sheep_mode": "pixels"}, "init_model": str(base / "model.pt")}
    with pytest.raises(ModelError, match="model.pt.*sheep_mode"):
        train(config_from_mapping(pixels), tmp_path / "b", log=lambda *_: None)
    # The one view change allowed: a circle model may start a circle+pixels regime (the circle
    # stays, the sheep squares are added), and only that way round.
    dots = {**TINY, "regime": "dots", "total_decisions": 64, "eval_every": 0, "env": {"sheep_mode": "circle+pixels"},
            "init_model": str(base / "model.pt")}
    dots_run = train(config_from_mapping(dots), tmp_path / "c", log=lambda *_: None)
    _, meta = load_model(dots_run / "model.pt")
    assert meta["env"]["sheep_mode"] == "circle+pixels"
    back = {**TINY, "regime": "back", "init_model": str(dots_run / "model.pt")}
    with pytest.raises(ModelError, match="model.pt.*sheep_mode"):
        train(config_from_mapping(back), tmp_path / "d", log=lambda *_: None)


def test_the_shipped_models_regime_still_hashes_as_its_model_file_says():
    """New training options left at their defaults must not change old regimes' hashes: the
    shipped model's run stays resumable and its card's hash stays true."""
    here = Path(__file__).resolve().parents[1]
    _, meta = load_model(here / "models" / "filter-dqfd.pt")
    assert load_train_config(str(here / "config" / "train_filter-dqfd.yaml")).hash() == meta["config_hash"]
    # ... while using one changes it.
    cfg = load_train_config(str(here / "config" / "train_filter-dqfd.yaml"))
    tuned = dataclasses.replace(cfg, learner=dataclasses.replace(cfg.learner, td_weight=0.1))
    assert tuned.hash() != meta["config_hash"]
    nstep = dataclasses.replace(cfg, replay=dataclasses.replace(cfg.replay, n_step=5))
    assert nstep.hash() != meta["config_hash"]
