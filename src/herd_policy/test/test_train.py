"""The training pipeline end to end on a tiny budget: collect -> update -> checkpoint -> resume
-> evaluate, and the refusals that protect a run."""

import dataclasses
from pathlib import Path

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


def test_a_steering_run_learns_points_from_the_memoryless_teacher_and_ships_them(tmp_path):
    """The steering regime's pipeline on a tiny budget: demonstrations of the snapped memoryless
    complex rule, pre-training, DAgger-labelled acting, resume, and a model file that the DQN
    controller runs with the same actions and view."""
    steer = {**TINY, "regime": "smoke-steering", "total_decisions": 128,
             "env": {"action_space": "steering", "view_centre": "flock"},
             "demos": {"expert": "complex-steering", "expert_params": {"stop_turn": False}, "decisions": 48,
                       "pretrain_updates": 6, "label_agent": True},
             "learner": {"target_sync": 20, "margin_weight": 10.0}}
    cfg = config_from_mapping(steer)
    assert cfg.env.n_actions == 64
    assert cfg.hash() != config_from_mapping({**steer, "demos": {**steer["demos"], "expert_params": {}}}).hash()
    run = train(cfg, tmp_path, log=lambda *_: None)
    from herd_policy.replay import PrioritizedReplay

    demos, agent = PrioritizedReplay.load(run / "demos.npz"), PrioritizedReplay.load(run / "replay.npz")
    for buf, n in ((demos, 48), (agent, 128)):
        assert buf.added == n and (buf.action[:n] < 64).all() and (buf.label[:n] >= 0).all() and (buf.label[:n] < 64).all()
    assert len(set(demos.action[:48].tolist())) > 1  # the teacher's points, not one constant
    train(config_from_mapping({**steer, "total_decisions": 192}), tmp_path, log=lambda *_: None)
    net, meta = load_model(run / "model.pt")
    assert meta["decisions"] == 192 and net.config["n_actions"] == 64
    assert meta["env"]["action_space"] == "steering" and meta["env"]["view_centre"] == "flock"
    assert meta["steering"] == cfg.env.steering
    sim = SimConfig().replace(episode={"max_steps": 50})
    ctl = DQNController(str(run / "model.pt"))
    results, _ = run_episodes([make_episode("filter-1", 3, sim)], lambda: ctl, sim)
    assert results[0].steps == 50 and 0 <= ctl.last_action < 64
    with pytest.raises(ValueError, match="complex-steering.*no_such_param"):
        config_from_mapping({**steer, "demos": {**steer["demos"], "expert_params": {"no_such_param": 1}}})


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
    # The bf16 learning-curve check is filter-dqfd with one switch flipped, nothing else.
    bf16 = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16.yaml"))
    assert bf16.learner.bf16 and not dqfd.learner.bf16
    assert dataclasses.replace(bf16, regime=dqfd.regime, learner=dataclasses.replace(bf16.learner, bf16=False)) == dqfd
    # ... and the imitation-weight check fine-tunes the bf16 run with the supervised weight cut
    # to 1 and no pre-training, nothing else.
    w1 = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1.yaml"))
    assert w1.learner.margin_weight == 1.0 and bf16.learner.margin_weight == 10.0
    assert not w1.init_model and not bf16.init_model  # a stage's start comes from the recipe (or --init-model)
    assert dataclasses.replace(w1, regime=bf16.regime,
                               learner=dataclasses.replace(w1.learner, margin_weight=10.0),
                               demos=dataclasses.replace(w1.demos, pretrain_updates=10000)) == bf16
    # ... and the patience regime (the shipped model's last stage) fine-tunes the w1 run's
    # 900,000-decision snapshot in episodes where a crossed violation limit may last 100 steps,
    # exploration held at 0.01.
    patience = load_train_config(str(Path(__file__).resolve().parents[1] / "config" / "train_filter-dqfd-bf16-w1-patience.yaml"))
    assert patience.sim.episode.violations and patience.sim.episode.violation_patience == 100
    assert not patience.init_model
    assert patience.epsilon(0) == patience.epsilon(10**6) == 0.01
    assert dataclasses.replace(patience, regime=w1.regime,
                               sim=patience.sim.replace(episode={"violation_patience": 0}), epsilon=w1.epsilon) == w1
    with pytest.raises(ValueError, match="no-such-rule"):
        config_from_mapping({"demos": {"expert": "no-such-rule"}})
    # Options of removed regimes are unknown keys now, not silently ignored.
    for section, key in (("replay", "n_step"), ("learner", "td_weight"), ("learner", "margin"),
                         ("demos", "intervene")):
        with pytest.raises(ValueError, match=key):
            config_from_mapping({section: {key: 1}})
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


def test_the_hash_covers_every_learning_field_and_the_version_only():
    """sha256 over the fully resolved config with CONFIG_VERSION, less NOT_HASHED: any field
    that shapes learning changes it, at any value (no field enters "only when used")."""
    import hashlib
    import json

    from herd_policy import train_config
    from herd_policy.train_config import CONFIG_VERSION, NOT_HASHED, TrainConfig

    cfg = TrainConfig()
    plain = {k: v for k, v in cfg.to_dict().items() if k not in NOT_HASHED}
    assert cfg.hash() == hashlib.sha256(json.dumps({**plain, "config_version": CONFIG_VERSION},
                                                   sort_keys=True).encode()).hexdigest()[:16]
    assert set(NOT_HASHED) == {"total_decisions", "checkpoint_every_s", "threads"}
    for key, value in (("total_decisions", 5), ("checkpoint_every_s", 1.0), ("threads", 1)):
        assert dataclasses.replace(cfg, **{key: value}).hash() == cfg.hash(), key
    changed = [dataclasses.replace(cfg, seed=1), dataclasses.replace(cfg, regime="other"),
               dataclasses.replace(cfg, eval_episodes=9),
               dataclasses.replace(cfg, learner=dataclasses.replace(cfg.learner, margin_weight=2.0)),
               dataclasses.replace(cfg, demos=dataclasses.replace(cfg.demos, expert="complex")),
               dataclasses.replace(cfg, replay=dataclasses.replace(cfg.replay, capacity=1000)),
               dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, frame_stack=2)),
               # options at their defaults are in the hash too: stating the default changes nothing,
               # another value (0 included) changes it
               dataclasses.replace(cfg, sim=cfg.sim.replace(episode={"violation_patience": 100}))]
    hashes = {c.hash() for c in changed}
    assert len(hashes) == len(changed) and cfg.hash() not in hashes
    try:  # the version is part of it
        train_config.CONFIG_VERSION = CONFIG_VERSION + 1
        bumped = cfg.hash()
    finally:
        train_config.CONFIG_VERSION = CONFIG_VERSION
    assert bumped != cfg.hash() and CONFIG_VERSION >= 2
    # A shipped regime's hash follows its resolved values, not how its files are layered.
    here = Path(__file__).resolve().parents[1] / "config"
    w1 = load_train_config(str(here / "train_filter-dqfd-bf16-w1.yaml"))
    flat = config_from_mapping(w1.to_dict())
    assert flat == w1 and flat.hash() == w1.hash()


CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_the_base_regime_states_the_dataclass_defaults():
    from herd_policy.train_config import TrainConfig
    from herd_policy.demos import DemoConfig
    from herd_policy.dqn import EpsilonSchedule, LearnerConfig
    from herd_policy.replay import ReplayConfig

    assert load_train_config(str(CONFIG / "train_base.yaml")) == TrainConfig()
    # ... every field of the trainer's own sections, not a subset that happens to agree
    data = yaml.safe_load((CONFIG / "train_base.yaml").read_text())
    assert "extends" not in data
    assert set(data) == {f.name for f in dataclasses.fields(TrainConfig)}
    for section, cls in (("learner", LearnerConfig), ("replay", ReplayConfig), ("epsilon", EpsilonSchedule),
                         ("demos", DemoConfig)):
        assert set(data[section]) == {f.name for f in dataclasses.fields(cls)}, section


# What the five regime files said before they were layered (commit d7f5dfe: each file stated
# every value), less init_model (a recipe stage's start now, not a regime's): the layered files
# must resolve to exactly these.
_FLAT_COMMON = {
    "seed": 0, "total_decisions": 2000000, "n_envs": 16, "decisions_per_update": 4, "batch_size": 32,
    "eval_max_steps": 5000, "eval_seed": 1000000, "checkpoint_every_s": 600, "threads": 2,
    "env": {"scenarios": ["filter-0", "filter-1"], "sheep_mode": "circle"},
    "replay": {"capacity": 20000, "alpha": 0.6, "beta_start": 0.4, "beta_end": 1.0, "beta_steps": 1000000},
}
_FLAT_SIM = {"n_sheep": 3, "episode": {"max_steps": 6000, "frame_skip": 5, "violations": True},
             "randomization": {"separation": {"low": 0.5, "high": 1.5}, "alignment": {"low": 2.0, "high": 4.0},
                               "cohesion": {"low": 3.0, "high": 7.0}, "fear": None}}
_FLAT_LEARNER = {"lr": 0.0001, "gamma": 0.99, "target_sync": 2000, "fused_adam": True, "channels_last": True}
_FLAT_DQFD_EPS = {"start": 0.1, "mid": 0.05, "end": 0.01, "mid_step": 50000, "end_step": 200000}
_FLAT_DEMOS = {"expert": "complex", "decisions": 50000, "batch_fraction": 0.25, "label_agent": True}
FLAT_REGIMES = {
    "filter": {"regime": "filter", "learning_starts": 5000, "eval_every": 50000, "eval_episodes": 8,
               "sim": _FLAT_SIM, "learner": _FLAT_LEARNER,
               "epsilon": {"start": 1.0, "mid": 0.5, "end": 0.02, "mid_step": 50000, "end_step": 200000}},
    "filter-dqfd": {"regime": "filter-dqfd", "learning_starts": 2000, "eval_every": 25000, "eval_episodes": 16,
                    "sim": _FLAT_SIM, "epsilon": _FLAT_DQFD_EPS,
                    "learner": {**_FLAT_LEARNER, "supervised": "softmax", "temperature": 1.0, "margin_weight": 10.0},
                    "demos": {**_FLAT_DEMOS, "pretrain_updates": 10000}},
    "filter-dqfd-bf16": {"regime": "filter-dqfd-bf16", "learning_starts": 2000, "eval_every": 25000,
                         "eval_episodes": 16, "sim": _FLAT_SIM, "epsilon": _FLAT_DQFD_EPS,
                         "learner": {**_FLAT_LEARNER, "bf16": True, "supervised": "softmax", "temperature": 1.0,
                                     "margin_weight": 10.0},
                         "demos": {**_FLAT_DEMOS, "pretrain_updates": 10000}},
    "filter-dqfd-bf16-w1": {"regime": "filter-dqfd-bf16-w1", "learning_starts": 2000, "eval_every": 25000,
                            "eval_episodes": 16, "sim": _FLAT_SIM, "epsilon": _FLAT_DQFD_EPS,
                            "learner": {**_FLAT_LEARNER, "bf16": True, "supervised": "softmax", "temperature": 1.0,
                                        "margin_weight": 1.0},
                            "demos": {**_FLAT_DEMOS, "pretrain_updates": 0}},
    "filter-dqfd-bf16-w1-patience": {
        "regime": "filter-dqfd-bf16-w1-patience", "learning_starts": 2000, "eval_every": 25000, "eval_episodes": 16,
        "sim": {**_FLAT_SIM, "episode": {"max_steps": 6000, "frame_skip": 5, "violations": True,
                                         "violation_patience": 100}},
        "epsilon": {"start": 0.01, "mid": 0.01, "end": 0.01, "mid_step": 1, "end_step": 2},
        "learner": {**_FLAT_LEARNER, "bf16": True, "supervised": "softmax", "temperature": 1.0, "margin_weight": 1.0},
        "demos": {**_FLAT_DEMOS, "pretrain_updates": 0}},
}


@pytest.mark.parametrize("regime", sorted(FLAT_REGIMES))
def test_the_layered_regimes_resolve_to_the_values_their_flat_files_had(regime):
    assert load_train_config(str(CONFIG / f"train_{regime}.yaml")) == config_from_mapping(
        {**_FLAT_COMMON, **FLAT_REGIMES[regime]})


def test_each_regime_file_extends_one_and_states_only_what_it_changes():
    from herd_policy.train_config import regime_layers

    parents = {"filter": "base", "filter-dqfd": "filter", "filter-dqfd-bf16": "filter-dqfd",
               "filter-dqfd-bf16-w1": "filter-dqfd-bf16", "filter-dqfd-bf16-w1-patience": "filter-dqfd-bf16-w1"}
    for regime, parent in parents.items():
        assert yaml.safe_load((CONFIG / f"train_{regime}.yaml").read_text())["extends"] == parent
        *above, (_, own) = regime_layers(str(CONFIG / f"train_{regime}.yaml"))
        assert [p.name for p, _ in above][-1] == f"train_{parent}.yaml" and above[0][0].name == "train_base.yaml"
        inherited = config_from_mapping(_merged(above))

        def leaves(d, prefix=()):
            for k, v in d.items():
                yield from leaves(v, prefix + (k,)) if isinstance(v, dict) else [(prefix + (k,), v)]

        plain = inherited.to_dict()
        for key, value in leaves(own):  # no restated value: each one differs from what it inherits
            got = plain
            for k in key:
                got = got.get(k) if isinstance(got, dict) else None
            assert got != value, f"train_{regime}.yaml restates {'.'.join(key)}: {value!r}"


def _merged(layers):
    from herd_policy.train_config import deep_merge

    data = {}
    for _, layer in layers:
        data = deep_merge(data, layer)
    return data


def test_layering_merges_deeply_and_refuses_unknown_parents_and_cycles(tmp_path):
    (tmp_path / "train_a.yaml").write_text(yaml.safe_dump({
        "extends": str(CONFIG / "train_filter-dqfd-bf16-w1-patience.yaml"), "regime": "a",
        "sim": {"episode": {"max_steps": 3000}}, "learner": {"lr": 0.0003}}))
    (tmp_path / "train_b.yaml").write_text(yaml.safe_dump({"extends": "a", "regime": "b", "sim": {"n_sheep": 4}}))
    patience = load_train_config(str(CONFIG / "train_filter-dqfd-bf16-w1-patience.yaml"))
    b = load_train_config(str(tmp_path / "train_b.yaml"))  # `a` is found next to b
    assert b.sim.episode.max_steps == 3000 and b.sim.episode.violation_patience == 100  # merged, not replaced
    assert b.sim.n_sheep == 4 and b.sim.randomization == patience.sim.randomization
    assert b.learner.lr == 0.0003 and b.learner.bf16 and b.learner.margin_weight == 1.0
    assert dataclasses.replace(b, regime=patience.regime, learner=patience.learner, sim=patience.sim) == patience
    # overrides (the CLI's) apply to the resolved config
    assert load_train_config(str(tmp_path / "train_b.yaml"), seed=3, init_model="x.pt").init_model == "x.pt"

    (tmp_path / "train_c.yaml").write_text(yaml.safe_dump({"extends": "no-such-regime", "regime": "c"}))
    with pytest.raises(ValueError, match=r"train_c\.yaml: extends 'no-such-regime'.*train_no-such-regime\.yaml"):
        load_train_config(str(tmp_path / "train_c.yaml"))
    (tmp_path / "train_d.yaml").write_text(yaml.safe_dump({"extends": "e"}))
    (tmp_path / "train_e.yaml").write_text(yaml.safe_dump({"extends": "d"}))
    with pytest.raises(ValueError, match=r"train_d\.yaml: 'extends' makes a cycle: .*train_d\.yaml -> .*train_e\.yaml"
                                         r" -> .*train_d\.yaml"):
        load_train_config(str(tmp_path / "train_d.yaml"))
    # an error in a parent names the parent, not the file that extends it
    (tmp_path / "train_f.yaml").write_text(yaml.safe_dump({"extends": str(CONFIG / "train_base.yaml"),
                                                           "learner": {"lr_typo": 1}}))
    (tmp_path / "train_g.yaml").write_text(yaml.safe_dump({"extends": "f", "regime": "g"}))
    with pytest.raises(ValueError, match=r"train_f\.yaml: unknown key.*lr_typo"):
        load_train_config(str(tmp_path / "train_g.yaml"))
    (tmp_path / "train_base.yaml").write_text(yaml.safe_dump({"extends": "filter"}))
    with pytest.raises(ValueError, match="base regime extends nothing"):
        load_train_config(str(tmp_path / "train_base.yaml"))
