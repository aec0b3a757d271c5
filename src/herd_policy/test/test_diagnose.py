"""The failure diagnosis: agreement with the expert by flock radius, per-episode failure modes."""

import numpy as np
import pytest

from herd_policy.diagnose import Decision, agreement_table, episode_modes, main, trace


def test_agreement_table_by_hand():
    # radius 5: model 0 vs expert 0 (same), 1 vs 0 (one apart), 4 vs 0 (opposite);
    # radius 35: 7 vs 0 (one apart, across the wrap-around).
    decisions = [Decision(0, 5.0, 10.0, 0, 0), Decision(0, 5.0, 10.0, 1, 0), Decision(0, 5.0, 10.0, 4, 0),
                 Decision(1, 35.0, 70.0, 7, 0)]
    table = agreement_table(decisions)
    assert [row["radius_px"] for row in table] == [[0.0, 10.0], [30.0, np.inf]]
    assert [row["share"] for row in table] == [0.75, 0.25]
    assert table[0]["agreement"] == pytest.approx(1 / 3) and table[0]["within_one"] == pytest.approx(2 / 3)
    assert table[1]["agreement"] == 0.0 and table[1]["within_one"] == 1.0
    assert agreement_table([]) == []


def test_a_model_run_yields_one_row_per_decision(tiny_model):
    from herd_sim.evaluate import build_config

    cfg = build_config(200, 15.0, 3)
    results, decisions = trace(str(tiny_model), "open", [0, 1], cfg)
    per_episode = [sum(d.episode == i for d in decisions) for i in range(2)]
    assert per_episode == [-(-r.steps // cfg.episode.frame_skip) for r in results]
    assert all(0 <= d.model_action < 8 and 0 <= d.expert_action < 8 for d in decisions)
    modes = episode_modes(results, decisions, cfg.episode.flock_radius_limit, cfg.episode.shepherd_distance_limit)
    assert [m["status"] for m in modes] == [r.status for r in results]
    assert all(0.0 <= m["split_share"] <= 1.0 and 0.0 <= m["lost_share"] <= 1.0 for m in modes)


def test_a_missing_or_corrupt_model_is_named(tmp_path, capsys):
    assert main(["--model", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["--model", str(bad)]) == 2
    assert "bad.pt" in capsys.readouterr().err
