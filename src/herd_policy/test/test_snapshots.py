"""Snapshot ensembles: a QEnsemble averages its members' Q-values, an ensemble model file
round-trips through load_model and the controller, and `snapshots` scores and picks snapshots."""

import csv

import pytest
import torch

from herd_policy.controller import DQNController
from herd_policy.model import ModelError, load_model, save_ensemble, save_model
from herd_policy.network import QEnsemble, QNetwork
from herd_policy.snapshots import list_snapshots, main, top_by_training_eval, top_snapshots
from herd_policy.env import EnvConfig
from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


def _nets(n, **config):
    torch.manual_seed(0)
    return [QNetwork(**config) for _ in range(n)]


def test_an_ensemble_returns_the_mean_of_its_members_q_values():
    nets = _nets(3)
    obs = torch.randint(0, 256, (2, 4, 84, 84), dtype=torch.uint8)
    ens = QEnsemble(nets)
    expected = (nets[0](obs) + nets[1](obs) + nets[2](obs)) / 3
    assert torch.allclose(ens(obs), expected, atol=1e-6)
    assert ens.config == nets[0].config
    assert torch.equal(QEnsemble(nets[:1])(obs), nets[0](obs))  # one member is that network


def test_an_ensemble_refuses_no_members_or_mixed_networks():
    with pytest.raises(ValueError, match="at least one"):
        QEnsemble([])
    with pytest.raises(ValueError, match="member 1"):
        QEnsemble([QNetwork(), QNetwork(hidden=64)])


def _snapshot(path, net, decisions, env=None):
    return save_model(path, net, env or EnvConfig(), {"regime": "test"}, "abc", decisions)


def test_an_ensemble_file_round_trips_and_drives_the_controller(tmp_path):
    nets = _nets(2)
    files = [_snapshot(tmp_path / f"m{i}.pt", n, 100 * (i + 1)) for i, n in enumerate(nets)]
    out = save_ensemble(tmp_path / "ens.pt", files)
    net, meta = load_model(out)
    assert isinstance(net, QEnsemble) and len(net.members) == 2
    assert meta["decisions"] == 200 and meta["config_hash"] == "abc"
    assert [m["name"] for m in meta["member_files"]] == ["m0.pt", "m1.pt"]
    obs = torch.randint(0, 256, (1, 4, 84, 84), dtype=torch.uint8)
    assert torch.allclose(net(obs), (nets[0](obs) + nets[1](obs)) / 2, atol=1e-6)
    sim = SimConfig().replace(episode={"max_steps": 30})
    results, _ = run_episodes([make_episode("filter-0", 1, sim)], lambda: DQNController(str(out)), sim)
    assert results[0].steps == 30


def test_members_of_another_observation_or_an_ensemble_are_refused(tmp_path):
    a = _snapshot(tmp_path / "a.pt", QNetwork(), 1)
    b = _snapshot(tmp_path / "b.pt", QNetwork(), 1, env=EnvConfig(sheep_mode="pixels"))
    with pytest.raises(ModelError, match="b.pt has another env"):
        save_ensemble(tmp_path / "ens.pt", [a, b])
    ens = save_ensemble(tmp_path / "ens.pt", [a])
    with pytest.raises(ModelError, match="is itself an ensemble"):
        save_ensemble(tmp_path / "ens2.pt", [a, ens])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    with pytest.raises(ModelError, match="bad.pt"):
        save_ensemble(tmp_path / "ens3.pt", [a, bad])
    with pytest.raises(ModelError, match="at least one"):
        save_ensemble(tmp_path / "ens4.pt", [])


def test_score_evaluates_each_snapshot_once_and_top_picks_the_best(tmp_path):
    run = tmp_path / "run"
    for d, net in zip((100, 200, 300), _nets(3)):
        _snapshot(run / "snapshots" / f"model_{d:09d}.pt", net, d)
    assert [d for d, _ in list_snapshots(run, from_decisions=200)] == [200, 300]
    args = ["score", str(run), "--from-decisions", "200", "--episodes", "1", "--max-steps", "20",
            "--workers", "1", "--scenario", "filter-0"]
    assert main(args) == 0
    rows = list(csv.DictReader(open(run / "snapshots" / "scores.csv")))
    assert [r["file"] for r in rows] == ["model_000000200.pt", "model_000000300.pt"]
    assert all(r["mean_success"] == "0.0000" for r in rows)  # 20 steps cannot herd a flock
    assert main(args) == 0  # already scored: nothing is added
    assert len(list(csv.DictReader(open(run / "snapshots" / "scores.csv")))) == 2

    # make the 200 snapshot the best one under that condition: top 1 must pick it
    lines = (run / "snapshots" / "scores.csv").read_text().splitlines()
    lines[1] = lines[1].replace(",0.0000,0.0000", ",1.0000,1.0000")
    (run / "snapshots" / "scores.csv").write_text("\n".join(lines) + "\n")
    cond = {"seed": "2000000", "episodes": "1", "max_steps": "20", "fear": "15.0", "scenarios": "filter-0"}
    assert [p.name for p in top_snapshots(run, 1, cond)] == ["model_000000200.pt"]
    with pytest.raises(ValueError, match="only 2 snapshots"):
        top_snapshots(run, 3, cond)
    out = tmp_path / "ens.pt"
    assert main(["ensemble", str(run), "--top", "2", "--episodes", "1", "--max-steps", "20",
                 "--scenario", "filter-0", "--out", str(out)]) == 0
    assert [m["name"] for m in load_model(out)[1]["member_files"]] == ["model_000000200.pt", "model_000000300.pt"]


def test_bad_snapshot_commands_give_clear_errors(tmp_path, capsys):
    assert main(["score", str(tmp_path / "norun")]) == 2
    assert "snapshots does not exist" in capsys.readouterr().err
    assert main(["ensemble", "--out", str(tmp_path / "e.pt")]) == 2
    assert "exactly one of --top" in capsys.readouterr().err
    assert main(["ensemble", "--members", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "e.pt")]) == 2
    assert "missing.pt" in capsys.readouterr().err
    (tmp_path / "run" / "snapshots").mkdir(parents=True)
    (tmp_path / "run" / "snapshots" / "model_000000001.pt").write_bytes(b"junk")
    assert main(["score", str(tmp_path / "run"), "--workers", "1", "--episodes", "1"]) == 2
    assert "model_000000001.pt" in capsys.readouterr().err


def test_training_ranking_uses_the_trainers_eval_csv(tmp_path):
    run = tmp_path / "run"
    for d, net in zip((100, 200, 300), _nets(3)):
        _snapshot(run / "snapshots" / f"model_{d:09d}.pt", net, d)
    (run / "eval.csv").write_text("decisions,filter-0_success,filter-1_success,filter-0_steps,filter-1_steps\n"
                                  "50,1.0,1.0,500,500\n"  # no snapshot at 50: not a candidate
                                  "100,0.5,0.25,500,500\n200,0.75,0.5,500,500\n300,0.25,0.25,500,500\n")
    assert [p.name for p in top_by_training_eval(run, 2)] == ["model_000000200.pt", "model_000000100.pt"]
    assert [p.name for p in top_by_training_eval(run, 1, from_decisions=250)] == ["model_000000300.pt"]
    with pytest.raises(ValueError, match="only 3 snapshots"):
        top_by_training_eval(run, 4)
    out = tmp_path / "ens.pt"
    assert main(["ensemble", str(run), "--top", "2", "--ranking", "training", "--out", str(out)]) == 0
    assert len(load_model(out)[0].members) == 2


def test_training_ranking_breaks_ties_towards_the_longer_trained_snapshot(tmp_path):
    run = tmp_path / "run"
    for d, net in zip((100, 200, 300), _nets(3)):
        _snapshot(run / "snapshots" / f"model_{d:09d}.pt", net, d)
    (run / "eval.csv").write_text("decisions,filter-0_success,filter-1_success,filter-0_steps,filter-1_steps\n"
                                  "100,0.5,0.5,500,500\n200,0.25,0.25,500,500\n300,0.75,0.25,500,500\n")
    assert [p.name for p in top_by_training_eval(run, 2)] == ["model_000000300.pt", "model_000000100.pt"]
