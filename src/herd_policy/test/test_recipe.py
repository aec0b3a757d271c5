"""`train --recipe`: a chain of runs, each from an earlier one's snapshot, and the ensemble that
ends it; resumable, completed parts skipped, invalid recipes refused before any training."""

from pathlib import Path

import pytest
import torch
import yaml

from herd_policy.model import load_model
from herd_policy.train import main, run_recipe, snapshot_decisions, snapshot_path, train
from herd_policy.train_config import load_recipe, load_train_config

CONFIG = Path(__file__).resolve().parents[1] / "config"

# test_train.py's smoke settings, as a regime file on the base
TINY = {
    "extends": str(CONFIG / "train_base.yaml"), "regime": "tiny", "n_envs": 4, "learning_starts": 64,
    "eval_every": 64, "eval_episodes": 1, "eval_max_steps": 60, "checkpoint_every_s": 1000.0, "threads": 1,
    "sim": {"episode": {"max_steps": 150}}, "replay": {"capacity": 256},
    "epsilon": {"mid_step": 64, "end_step": 128}, "learner": {"target_sync": 20},
}


def _recipe(folder: Path, stages: list, ensemble: dict | None = None) -> Path:
    (folder / "train_tiny.yaml").write_text(yaml.safe_dump(TINY))
    # found next to the recipe and next to the file that extends it
    (folder / "train_tiny-tune.yaml").write_text(yaml.safe_dump({"extends": "tiny", "regime": "tiny-tune",
                                                                 "learner": {"lr": 0.0002}}))
    path = folder / "recipe_tiny.yaml"
    path.write_text(yaml.safe_dump({"stages": stages, **({"ensemble": ensemble} if ensemble else {})}))
    return path


STAGES = [{"name": "first", "regime": "tiny", "total_decisions": 128},
          {"name": "second", "regime": "tiny-tune", "total_decisions": 128, "init": {"stage": "first", "snapshot": 128}}]
ENSEMBLE = {"stage": "second", "top": 2, "ranking": "training", "out": "tiny-ensemble.pt"}


def test_a_recipe_runs_end_to_end_resumes_and_then_skips_everything(tmp_path):
    recipe = _recipe(tmp_path, STAGES, ENSEMBLE)
    runs = tmp_path / "runs"
    # stage one was interrupted at 64 decisions: the recipe resumes it
    first = load_train_config(str(tmp_path / "train_tiny.yaml"), total_decisions=64)
    train(first, runs, log=lambda *_: None)
    lines = []
    assert run_recipe(str(recipe), runs, log=lines.append) == 0
    text = "\n".join(lines)
    assert "1. first: tiny from scratch to 128 decisions; resumes at 64" in text
    assert "2. second: tiny-tune from first's 128 snapshot to 128 decisions; after first" in text
    assert "resumed" in text and "initialised from" in text and "model_000000128.pt" in text
    for name, regime in (("first", "tiny"), ("second", "tiny-tune")):
        run = runs / f"{regime}__seed0"
        assert torch.load(run / "checkpoint.pt", weights_only=False)["counters"]["decisions"] == 128, name
        # the trainer keeps snapshots where the recipe's check expects them
        cfg = load_train_config(str(tmp_path / f"train_{regime}.yaml"), total_decisions=128)
        assert snapshot_decisions(cfg) == [64, 128]
        assert sorted(p.name for p in (run / "snapshots").glob("model_*.pt")) == \
            [snapshot_path(run, d).name for d in snapshot_decisions(cfg)]
    second_cfg = load_model(runs / "tiny-tune__seed0" / "model.pt")[1]
    assert second_cfg["train"]["init_model"] == str(runs / "tiny__seed0" / "snapshots" / "model_000000128.pt")
    ensemble = runs / "tiny-ensemble.pt"
    assert ensemble.is_file()
    members = torch.load(ensemble, weights_only=True)["member_files"]
    assert len(members) == 2 and {m["decisions"] for m in members} == {64, 128}

    # again: nothing runs, nothing is rewritten
    stamps = {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file()}
    lines.clear()
    assert run_recipe(str(recipe), runs, log=lines.append) == 0
    text = "\n".join(lines)
    assert "first: tiny from scratch to 128 decisions; done (128)" in text and "exists, kept" in text
    assert text.count("skipped") == 2 and "resumed" not in text and "initialised" not in text
    assert stamps == {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file()}

    # a completed stage's snapshot that a later stage needs has gone: refused before anything runs
    (runs / "tiny__seed0" / "snapshots" / "model_000000128.pt").unlink()
    with pytest.raises(ValueError, match=r"stage 'second': init snapshot .*model_000000128\.pt does not exist"):
        run_recipe(str(recipe), runs, log=lambda *_: None)


@pytest.mark.parametrize("stages,ensemble,match", [
    ([STAGES[0], {**STAGES[1], "init": {"stage": "nope", "snapshot": 128}}], None,
     r"stage 'second': init.stage 'nope' is not an earlier stage"),
    ([STAGES[1], STAGES[0]], None, r"stage 'second': init.stage 'first' is not an earlier stage"),
    ([STAGES[0], {**STAGES[1], "init": {"stage": "first", "snapshot": 100}}], None,
     r"stage 'second': init.snapshot 100: stage 'first' .* keeps no snapshot at that count; nearest: 64, 128"),
    ([STAGES[0], {**STAGES[1], "init": {"stage": "first", "snapshot": 192}}], None, r"to 128\) keeps no snapshot"),
    ([STAGES[0], {**STAGES[1], "name": "first"}], None, "another stage has the same name"),
    ([STAGES[0], {**STAGES[1], "regime": "tiny"}], None, r"run tiny__seed0 is also stage 'first'"),
    ([{**STAGES[0], "regime": "no-such"}], None, r"train_no-such\.yaml does not exist"),
    ([{**STAGES[0], "totl_decisions": 5}], None, r"unknown key\(s\) \['totl_decisions'\]"),
    (STAGES, {**ENSEMBLE, "stage": "third"}, "ensemble: stage 'third' is not a stage"),
    (STAGES, {**ENSEMBLE, "ranking": "scores"}, "ranks by the trainer's own evaluations"),
])
def test_an_invalid_recipe_fails_before_any_training(tmp_path, stages, ensemble, match):
    recipe = _recipe(tmp_path, stages, ensemble)
    runs = tmp_path / "runs"
    with pytest.raises(ValueError, match=match) as err:
        run_recipe(str(recipe), runs, log=lambda *_: None)
    assert "recipe_tiny.yaml" in str(err.value)
    assert not runs.exists()


def test_a_regime_with_its_own_init_model_is_refused_in_a_recipe(tmp_path):
    recipe = _recipe(tmp_path, STAGES)
    (tmp_path / "train_tiny-tune.yaml").write_text(yaml.safe_dump({"extends": "tiny", "regime": "tiny-tune",
                                                                   "init_model": "elsewhere.pt"}))
    with pytest.raises(ValueError, match="names its own init_model 'elsewhere.pt'"):
        load_recipe(str(recipe))


def test_the_default_recipe_is_the_shipped_models_chain():
    recipe = load_recipe(str(CONFIG / "recipe_default.yaml"))
    assert [(s.name, s.config.regime, s.config.total_decisions, s.init_stage, s.init_snapshot)
            for s in recipe.stages] == [
        ("dqfd", "filter-dqfd-bf16", 2_150_000, None, None),
        ("w1", "filter-dqfd-bf16-w1", 900_000, "dqfd", 2_150_000),
        ("patience", "filter-dqfd-bf16-w1-patience", 350_000, "w1", 900_000)]
    assert (recipe.ensemble.stage, recipe.ensemble.top, recipe.ensemble.ranking) == ("patience", 5, "training")
    # the snapshots the chain starts from are ones its runs keep, and stage 3 keeps the original
    # run's up to 350,000 (it stopped at 374,416): the card's members among them
    dqfd, w1, patience = (s.config for s in recipe.stages)
    assert 2_150_000 in snapshot_decisions(dqfd) and 900_000 in snapshot_decisions(w1)
    kept = snapshot_decisions(patience)
    assert kept[0] == 25_008 and kept[-1] == 350_000 and len(kept) == 14
    assert {325_008, 200_000, 100_000, 125_008, 225_008} <= set(kept)
    lines = []
    assert run_recipe(recipe, Path("/nonexistent/runs"), plan_only=True, log=lines.append) == 0
    text = "\n".join(lines)
    assert f"hash {dqfd.hash()}" in text and "estimated wall time left: 7." in text


def test_the_cli_refuses_mixing_a_recipe_with_a_single_runs_options(tmp_path, capsys):
    assert main(["--recipe", "default", "--seed", "1", "--runs", str(tmp_path)]) == 2
    assert "drop ['--seed']" in capsys.readouterr().err
    assert main(["--config", "filter", "--plan"]) == 2
    # a stage by hand: --init-model sets the regime's start
    (tmp_path / "train_tiny.yaml").write_text(yaml.safe_dump(TINY))
    assert main(["--config", str(tmp_path / "train_tiny.yaml"), "--init-model", str(tmp_path / "nope.pt"),
                 "--runs", str(tmp_path / "runs")]) == 2
    assert "model file not found: " in capsys.readouterr().err
