"""DAgger end to end on a tiny budget: the expert drives round 0, the mixture later rounds, every
visited state is labelled, the run resumes at round boundaries, and bad configs, checkpoints and
shards are refused with errors that name the file."""

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from herd_policy.controller import DQNController
from herd_policy.dagger import ImitationLearner, dagger, main
from herd_policy.dagger_config import DaggerConfig, config_from_mapping, load_dagger_config
from herd_policy.labelled_frames import LabelledFrames, shard_path
from herd_policy.model import load_model
from herd_policy.train import CheckpointError
from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig

TINY = {
    "regime": "smoke", "rounds": 2, "n_envs": 4, "first_round_decisions": 64, "round_decisions": 32,
    "first_round_updates": 6, "round_updates": 3, "batch_size": 8, "eval_episodes": 1, "eval_max_steps": 40,
    "threads": 1, "sim": {"n_sheep": 3, "episode": {"max_steps": 60, "frame_skip": 5, "violations": False}},
}


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_the_shipped_regime_loads_and_its_schedule_reads_as_documented():
    cfg = load_dagger_config("filter-pixels")
    assert cfg.env.sheep_mode == "pixels" and cfg.env.scenarios == ("filter-0", "filter-1")
    assert cfg.sim.episode.violations is False and cfg.sim.episode.max_steps == 5000
    assert [cfg.beta(r) for r in range(4)] == [1.0, 0.5, 0.25, 0.125]
    assert cfg.decisions(0) == cfg.first_round_decisions and cfg.decisions(3) == cfg.round_decisions
    assert cfg.updates(0) == cfg.first_round_updates and cfg.updates(3) == cfg.round_updates


def test_the_hash_follows_what_shapes_learning_only():
    base = config_from_mapping(TINY)
    assert base.hash() == config_from_mapping({**TINY, "rounds": 9, "threads": 2, "eval_episodes": 5}).hash()
    for change in ({"lr": 1e-3}, {"beta_decay": 0.7}, {"seed": 1}, {"expert": "simple"},
                   {"env": {"sheep_mode": "circle"}}, {"augment": True}, {"expert_params": {"steering": "direct"}}):
        assert config_from_mapping({**TINY, **change}).hash() != base.hash(), change


@pytest.mark.parametrize("bad, match", [
    ({"rounds": 0}, "rounds"), ({"beta_decay": 1.5}, "beta_decay"), ({"lr": 0.0}, "lr"),
    ({"batch_size": 2.5}, "batch_size"), ({"label_smoothing": 1.0}, "label_smoothing"),
    ({"expert": ""}, "expert"), ({"learning_rate": 1e-4}, "unknown key"),
    ({"env": {"sheep_mode": "dots"}}, "sheep_mode"), ({"augment": "yes"}, "augment"),
    ({"expert_params": {"no_such_gain": 1.0}}, "no_such_gain"), ({"expert_params": {"steering": "fly"}}, "steering"),
    ({"expert": "no-such-rule"}, "no-such-rule"), ({"min_waypoint_distance": -1.0}, "min_waypoint_distance"),
])
def test_invalid_settings_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        config_from_mapping({**TINY, **bad})


def test_a_bad_config_file_is_a_clear_error_naming_it(tmp_path, capsys):
    bad = tmp_path / "dagger_bad.yaml"
    bad.write_text(yaml.safe_dump({**TINY, "rounds": -1}))
    assert main(["--config", str(bad), "--runs", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "dagger_bad.yaml" in err and "rounds" in err
    assert main(["--config", str(tmp_path / "missing.yaml"), "--runs", str(tmp_path)]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_the_imitation_learner_fits_a_visible_rule():
    """Label = the quadrant of the frame that holds a bright square: the classifier must learn it."""
    cfg = config_from_mapping({**TINY, "lr": 1e-3})
    learner = ImitationLearner(cfg)
    rng = np.random.default_rng(0)

    def batch(n):
        labels = rng.integers(0, 4, n)
        obs = np.zeros((n, 4, 84, 84), np.uint8)
        for i, q in enumerate(labels):
            r, c = divmod(int(q), 2)
            obs[i, :, 42 * r + 10:42 * r + 30, 42 * c + 10:42 * c + 30] = 255
        return obs, labels

    first = learner.update(*batch(32))["loss"]
    for _ in range(60):
        learner.update(*batch(32))
    obs, labels = batch(64)
    assert np.mean(learner.act(obs) == labels) > 0.9
    assert learner.update(*batch(32))["loss"] < first


def test_a_run_labels_every_state_resumes_at_round_boundaries_and_ships_a_runnable_model(tmp_path):
    cfg = config_from_mapping(TINY)
    lines = []
    run = dagger(cfg, tmp_path, log=lines.append)
    for name in ("checkpoint.pt", "config.yaml", "rounds.csv", "model.pt", "best_model.pt", "learning_curve.png"):
        assert (run / name).is_file(), name
    rows = _rows(run / "rounds.csv")
    assert [int(r["round"]) for r in rows] == [0, 1]
    assert [int(r["samples"]) for r in rows] == [64, 96]  # every decision's state, labelled
    assert rows[0]["on_policy_agreement"] == "" and 0.0 <= float(rows[1]["on_policy_agreement"]) <= 1.0
    assert [float(r["beta"]) for r in rows] == [1.0, 0.5]
    data = LabelledFrames.load(run, 2)
    assert len(data) == 96 and np.array_equal(np.bincount(data.rounds()), [64, 32])

    # resume: round 2 runs on top of rounds 0-1; a stray shard past the checkpoint is redone
    np.savez(shard_path(run, 2), format=np.array("junk"))
    more = config_from_mapping({**TINY, "rounds": 3})
    dagger(more, tmp_path, log=lines.append)
    assert any("resumed" in line and "96 samples" in line for line in lines)
    rows = _rows(run / "rounds.csv")
    assert [int(r["round"]) for r in rows] == [0, 1, 2] and int(rows[-1]["samples"]) == 128
    assert float(rows[-1]["beta"]) == 0.25
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ckpt["counters"]["round"] == 3 and ckpt["counters"]["updates"] == 6 + 3 + 3
    assert len(LabelledFrames.load(run, 3)) == 128

    # the model file alone rebuilds a controller that runs an episode (as the policy node does)
    net, meta = load_model(run / "model.pt")
    assert meta["env"]["sheep_mode"] == "pixels" and meta["config_hash"] == more.hash()
    assert meta["train"]["expert"] == "complex"
    sim = SimConfig().replace(episode={"max_steps": 30})
    results, _ = run_episodes([make_episode("filter-0", 2, sim)], lambda: DQNController(str(run / "model.pt")), sim)
    assert results[0].steps == 30


def test_a_resume_with_another_config_or_a_corrupt_checkpoint_is_refused(tmp_path):
    cfg = config_from_mapping({**TINY, "rounds": 1})
    run = dagger(cfg, tmp_path, log=lambda *_: None)
    with pytest.raises(CheckpointError, match="refusing to mix"):
        dagger(config_from_mapping({**TINY, "rounds": 2, "lr": 1e-3}), tmp_path, log=lambda *_: None)
    (run / "checkpoint.pt").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="checkpoint.pt is corrupt"):
        dagger(config_from_mapping({**TINY, "rounds": 2}), tmp_path, log=lambda *_: None)
    # --fresh starts over instead
    dagger(config_from_mapping({**TINY, "rounds": 1}), tmp_path, resume=False, log=lambda *_: None)
    assert len(_rows(run / "rounds.csv")) == 1


def test_a_missing_shard_is_refused_naming_it(tmp_path):
    run = dagger(config_from_mapping({**TINY, "rounds": 1}), tmp_path, log=lambda *_: None)
    shard_path(run, 0).unlink()
    with pytest.raises(ValueError, match="data_0000.npz is missing"):
        dagger(config_from_mapping({**TINY, "rounds": 2}), tmp_path, log=lambda *_: None)


def test_defaults_are_the_filter_pixels_regime():
    """The dataclass defaults and the shipped YAML agree on what matters (one source of truth:
    the YAML repeats the defaults so that the regime reads in one file)."""
    shipped = load_dagger_config("filter-pixels")
    assert shipped.hash() == DaggerConfig(sim=shipped.sim).hash()


def test_the_expert_labels_with_its_parameters():
    from herd_policy.demos import ExpertLabeller
    from herd_policy.env import HerdVecEnv

    cfg = config_from_mapping({**TINY, "expert_params": {"steering": "direct"}})
    env = HerdVecEnv(2, cfg.sim, cfg.env, seed=0)
    labeller = ExpertLabeller(env, cfg.expert, **cfg.expert_params)
    assert all(e.rule.params.steering == "direct" for e in labeller.experts)
    assert labeller.labels().shape == (2,)


def test_an_augmented_run_goes_through_a_round(tmp_path):
    run = dagger(config_from_mapping({**TINY, "rounds": 1, "augment": True}), tmp_path, log=lambda *_: None)
    assert len(_rows(run / "rounds.csv")) == 1


def test_states_near_the_experts_waypoint_are_not_stored(tmp_path):
    cfg = config_from_mapping({**TINY, "rounds": 2, "expert_params": {"steering": "direct"},
                               "min_waypoint_distance": 10.0})
    rows = _rows(dagger(cfg, tmp_path, log=lambda *_: None) / "rounds.csv")
    assert [int(r["decisions"]) for r in rows] == [64, 96]
    assert 0 < int(rows[-1]["samples"]) < 96
    # nothing kept at all: the round still ends (no updates), and says so in its row
    none = config_from_mapping({**TINY, "regime": "none", "rounds": 1, "min_waypoint_distance": 1e5})
    row = _rows(dagger(none, tmp_path, log=lambda *_: None) / "rounds.csv")[0]
    assert int(row["samples"]) == 0 and int(row["updates"]) == 0
