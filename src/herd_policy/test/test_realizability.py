"""The realizability measurement on a tiny fixture: collect -> train -> held-out agreement ->
closed loop, in seconds; the recorded stacks are the trainer's views."""

import json

import numpy as np
import pytest

from herd_policy.env import EnvConfig
from herd_policy.observation import Observer
from herd_policy.realizability import RealizabilityConfig, agreement, label_changes, main, run, episode_stream

TINY = ["--train-decisions", "96", "--heldout-decisions", "32", "--epochs", "1", "--batch", "16",
        "--eval-episodes", "1", "--max-steps", "60", "--envs", "2"]


@pytest.mark.parametrize("view", ["view", "view+plan", "flock-view"])
def test_tiny_measurement_runs_end_to_end(tmp_path, view, capsys):
    out = tmp_path / view
    assert main(TINY + ["--view", view, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["view"] == view and s["frame_skip"] == 5
    h = s["heldout"]
    assert h["epoch"] == 1 and 0.0 <= h["heldout_exact"] <= h["heldout_neighbour"] <= 1.0
    assert 0.0 <= s["teacher"]["label_changes"]["changed"] <= 1.0
    cl = s["closed_loop"]
    assert {r["scenario"] for r in cl["episodes"]} == {"filter-0", "filter-1"}
    assert all(r["seed"] == 2_000_000 for r in cl["episodes"])
    assert cl["on_policy_agreement"]["rows"] > 0
    for name in ("summary.md", "curve.csv", "clone.pt"):
        assert (out / name).stat().st_size > 0
    import torch

    ckpt = torch.load(out / "clone.pt", weights_only=False)
    assert ckpt["network"]["n_actions"] == 64 and ckpt["network"]["in_channels"] == (5 if view == "view+plan" else 4)
    assert "held-out agreement" in capsys.readouterr().out


def test_recorded_stacks_are_the_trainers_views():
    rc = RealizabilityConfig(max_steps=40)
    cfg = rc.sim_config()
    r = run(episode_stream(rc.scenarios, 7, cfg), cfg, rc, 2, decisions=20, log=lambda m: None)
    assert r.frames.shape == (20, 84, 84) and r.stack.shape == (20, 4) and r.extra is None
    # the first decision of each episode repeats its frame; later ones shift in one frame each
    long = 0
    for e in np.unique(r.episode):
        rows = np.flatnonzero(r.episode == e)
        assert r.stack[rows[0]].tolist() == [rows[0]] * 4
        if len(rows) >= 4:
            assert r.stack[rows[1]].tolist() == [rows[0]] * 3 + [rows[1]]
            assert r.stack[rows[3]].tolist() == rows[:4].tolist()
            long += 1
    assert long >= 2
    # frame 0 of episode 0 is the Observer's view of the episode's initial state
    from herd_sim.episode import make_episode

    spec = make_episode(rc.scenarios[0], 7, cfg)
    s0 = spec.initial
    expected = Observer(EnvConfig().planner, EnvConfig().sheep_mode).observe(
        [spec.scene.world], s0.shepherd_pos, s0.sheep_pos).frames[0]
    np.testing.assert_array_equal(r.frames[0], expected)
    assert np.array_equal(r.action, r.label)  # the teacher acts on its own labels


def test_measures():
    rc = RealizabilityConfig()
    lab = np.array([0, 1, 17, 40])
    assert agreement(lab, lab, rc)["exact"] == 1.0
    a = agreement(np.array([1, 18, 8, 40]), lab, rc)
    assert a["exact"] == 0.25 and a["neighbour"] == 0.75 and a["same_angle"] == 0.25
    from herd_policy.realizability import Rollout

    r = Rollout(frames=np.zeros((0, 84, 84), np.uint8), extra=None, stack=np.zeros((0, 4), np.int64),
                label=np.array([3, 3, 4, 4, 12, 5, 5]), action=np.zeros(7, np.int64),
                episode=np.array([0, 0, 0, 0, 0, 1, 1]), view_angle=np.zeros(7, np.int64))
    lc = label_changes(r, rc)
    assert lc["pairs"] == 5 and lc["changed"] == pytest.approx(2 / 5)
    assert lc["beyond_neighbour"] == pytest.approx(1 / 5) and lc["opposite_half"] == pytest.approx(1 / 5)


def test_bad_arguments_are_refused(capsys):
    assert main(["--view", "view", "--scenario", "moon"]) == 2
    assert main(["--radius-offsets", "3,2"]) == 2
    assert "error" in capsys.readouterr().err


def test_dagger_rounds_add_the_clones_states_with_the_teachers_labels(tmp_path):
    out = tmp_path / "dagger"
    assert main(TINY + ["--dagger-rounds", "2", "--dagger-decisions", "40", "--dagger-epochs", "1",
                        "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert [d["round"] for d in s["dagger"]] == [1, 2]
    assert [d["seed"] for d in s["dagger"]] == [2_300_000, 2_400_000]
    for d in s["dagger"]:
        assert d["decisions"] >= 40 and d["on_policy_agreement"]["rows"] == d["decisions"]
    rows = [(c["round"], c["rows"]) for c in s["curve"]]
    # each round trains on the rows before it plus the rows the clone drove in it
    assert rows[0] == (0, 96) and rows[1] == (1, 96 + s["dagger"][0]["decisions"])
    assert rows[2] == (2, rows[1][1] + s["dagger"][1]["decisions"])
    assert "dagger round 2" in (out / "summary.md").read_text()
    # each round's clone is kept; the last round's is the final clone
    import torch

    last = torch.load(out / "clone_round2.pt", weights_only=False)
    final = torch.load(out / "clone.pt", weights_only=False)
    assert (out / "clone_round1.pt").exists() and not list(out.glob("*.tmp"))
    assert all(torch.equal(last["state_dict"][k], final["state_dict"][k]) for k in final["state_dict"])


def test_joined_rollouts_keep_each_rows_stack():
    rc = RealizabilityConfig(max_steps=40)
    cfg = rc.sim_config()
    a = run(episode_stream(rc.scenarios, 7, cfg), cfg, rc, 2, decisions=12, log=lambda m: None)
    b = run(episode_stream(rc.scenarios, 9, cfg), cfg, rc, 2, decisions=10, log=lambda m: None)
    j = a.joined(b)
    assert len(j.label) == len(a.label) + len(b.label) and j.decisions == a.decisions + b.decisions
    np.testing.assert_array_equal(j.inputs(np.arange(len(a.label))), a.inputs(np.arange(len(a.label))))
    np.testing.assert_array_equal(j.inputs(len(a.label) + np.arange(len(b.label))), b.inputs(np.arange(len(b.label))))
    assert set(j.episode[:len(a.label)]).isdisjoint(j.episode[len(a.label):])


def test_bad_dagger_settings_are_refused():
    with pytest.raises(ValueError, match="dagger_rounds"):
        RealizabilityConfig(dagger_rounds=-1)
    with pytest.raises(ValueError, match="dagger_decisions"):
        RealizabilityConfig(dagger_decisions=0)


def test_teacher_parameters_reach_the_rule_and_bad_ones_are_refused(tmp_path, capsys):
    rc = RealizabilityConfig(max_steps=40, teacher_params=(("stop_turn", False),))
    cfg = rc.sim_config()
    r = run(episode_stream(rc.scenarios, 7, cfg), cfg, rc, 2, decisions=10, log=lambda m: None)
    assert len(r.label) == 10
    out = tmp_path / "no_stop_turn"
    assert main(TINY + ["--teacher-param", "stop_turn=false", "--eval-episodes", "0", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["config"]["teacher_params"] == [["stop_turn", False]]
    assert main(["--teacher-param", "stop_tun=false"]) == 2
    assert main(["--teacher-param", "stop_turn"]) == 2
    assert "stop_tun" in capsys.readouterr().err


def test_dagger_goes_on_from_an_earlier_runs_clone_on_new_seeds(tmp_path):
    first = tmp_path / "first"
    assert main(TINY + ["--view", "flock-view", "--teacher-param", "stop_turn=false", "--dagger-rounds", "1",
                        "--dagger-decisions", "40", "--dagger-epochs", "1", "--out", str(first)]) == 0
    more = tmp_path / "more"
    assert main(TINY + ["--view", "flock-view", "--teacher-param", "stop_turn=false", "--dagger-rounds", "1",
                        "--dagger-decisions", "40", "--dagger-epochs", "1", "--dagger-first-round", "2",
                        "--init-clone", str(first / "clone.pt"), "--out", str(more)]) == 0
    s = json.loads((more / "summary.json").read_text())
    # no training on the teacher's rows before the rounds: the first curve row is round 2's
    assert [d["round"] for d in s["dagger"]] == [2] and s["dagger"][0]["seed"] == 2_400_000
    assert s["curve"][0]["round"] == 2 and s["curve"][0]["rows"] == 96 + s["dagger"][0]["decisions"]
    assert (more / "clone_round2.pt").exists() and not (more / "clone_round1.pt").exists()
    assert s["config"]["init_clone"] == str(first / "clone.pt")
    # the model file counts the decisions of both runs (nominal: teacher rows + rounds x decisions)
    from herd_policy.model import load_model

    assert s["config"]["prior_decisions"] == 96 + 40
    assert load_model(more / "model.pt")[1]["decisions"] == 96 + 40 + 40


def test_a_small_trunk_clone_is_measured_and_goes_on_only_as_a_small_trunk(tmp_path, capsys):
    out = tmp_path / "small"
    assert main(TINY + ["--view", "flock-view", "--network", "small", "--eval-episodes", "0", "--out", str(out)]) == 0
    import torch

    ckpt = torch.load(out / "clone.pt", weights_only=False)
    assert ckpt["network"]["trunk"] == "small" and ckpt["network"]["hidden"] == 256
    assert json.loads((out / "summary.json").read_text())["config"]["network"] == "small"
    assert main(TINY + ["--view", "flock-view", "--init-clone", str(out / "clone.pt")]) == 2
    assert "trunk is 'small'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(TINY + ["--network", "tiny"])


def test_a_clone_of_another_view_or_a_broken_file_is_refused_as_a_start(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(TINY + ["--view", "view", "--eval-episodes", "0", "--out", str(out)]) == 0
    assert main(TINY + ["--view", "view+plan", "--init-clone", str(out / "clone.pt")]) == 2
    assert "its view is 'view'" in capsys.readouterr().err
    assert main(TINY + ["--view", "view", "--angles", "8", "--init-clone", str(out / "clone.pt")]) == 2
    assert "angles" in capsys.readouterr().err
    (tmp_path / "broken.pt").write_bytes(b"not a clone")
    assert main(TINY + ["--init-clone", str(tmp_path / "broken.pt")]) == 2
    assert "not a readable clone file" in capsys.readouterr().err
    assert main(TINY + ["--dagger-first-round", "0"]) == 2
