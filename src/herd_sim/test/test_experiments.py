"""The experiment suites: settings reach the scenes, runs resume without duplicates or losses,
the summary does not depend on how the run was split, figures and the report are written, and
bad input is refused naming the valid choices. Uses the test-only ``toy`` controller
(conftest.py) and tiny suites written by the tests."""

from __future__ import annotations

import csv
import json

import pytest

from herd_sim import experiments as ex
from herd_sim.scenarios import make_scene

TINY = """
tiny:
  seed: 7
  experiments:
    - name: open-fear
      scenarios: [open]
      runs: 4
      max_steps: 40
      sheep: {separation: 1.0, cohesion: 5.0}
      sweep: {fear: [5.0, 25.0]}
      x: fear
    - name: fences-gaps
      scenarios: [fences-4]
      runs: 2
      max_steps: 20
      randomization: {fear: {low: 13.0, high: 17.0}}
      sweep: {gaps: [1, 3]}
half:
  extends: tiny
  runs_scale: 0.5
"""


@pytest.fixture
def suite(tmp_path):
    path = tmp_path / "suites.yaml"
    path.write_text(TINY)
    return path


def test_the_paper_suite_has_the_papers_settings():
    settings = ex.load_suite("paper")
    by_exp = {}
    for s in settings:
        by_exp.setdefault(s.experiment, []).append(s)
    fear = by_exp["filter-fear"]
    assert sorted({s.x for s in fear}) == [5.0, 10.0, 15.0, 20.0, 25.0]
    assert {s.runs for s in fear} == {500} and {s.max_steps for s in fear} == {5000}
    assert all(s.sheep == {"separation": 1.0, "cohesion": 5.0, "fear": s.x} for s in fear)
    sepcoh = [s for s in by_exp["filter-sepcoh"] if s.scenario == "filter-0"]
    assert [(s.sheep["separation"], s.sheep["cohesion"]) for s in sepcoh][0] == (0.5, 7.5)
    assert sorted(s.options["gaps"] for s in by_exp["fences-4-gaps"]) == [1, 2, 3, 4]
    assert all(s.randomization == {"fear": {"low": 13.0, "high": 17.0}} and s.max_steps == 10000
               for s in by_exp["fences-3-gaps"])
    assert [s.options["density"] for s in by_exp["random-density"]] == [0.0, 0.1, 0.2, 0.3]
    quick = ex.load_suite("quick")
    assert len(quick) == len(settings) and {s.runs for s in quick if s.experiment == "filter-fear"} == {50}


def test_the_flocks_suite_sweeps_the_flock_size_and_keeps_older_keys(tmp_path):
    settings = ex.load_suite("flocks")
    filt = [s for s in settings if s.experiment == "filter-flock"]
    assert sorted({s.n_sheep for s in filt}) == [3, 8, 15, 30] and {s.scenario for s in filt} == {"filter-0", "filter-1"}
    assert {s.runs for s in settings} == {100} and all(s.x == s.n_sheep for s in settings)
    from herd_sim.evaluate import build_config

    assert build_config(**filt[-1].sim()).n_sheep == filt[-1].n_sheep
    # A setting without a flock size has the key it had before the option existed.
    plain = ex.Setting("e", "open", "fear", 5.0, {}, {"fear": 5.0}, {}, 40)
    assert "n_sheep" not in plain.setting_id and build_config(**plain.sim()).n_sheep == 3
    bad = tmp_path / "bad.yaml"
    bad.write_text("bad:\n  experiments:\n    - {name: e, scenarios: [open], sweep: {n_sheep: [0]}}\n")
    with pytest.raises(ValueError, match="n_sheep must be whole numbers"):
        ex.load_suite(str(bad))


def test_controllers_missing_the_same_seeds_share_a_job(suite):
    s = ex.load_suite(f"{suite}:tiny")[0]  # 4 runs
    jobs = ex.plan_jobs([s], ["a", "b"], {"b": {"k": 1}}, {"b": "m"}, {}, set())
    assert [(j["chunk"]["controllers"], j["chunk"]["seeds"]) for j in jobs] == [(["a", "b"], [7, 8, 9, 10])]
    assert jobs[0]["models"] == {"a": "", "b": "m"} and jobs[0]["chunk"]["params"] == {"a": {}, "b": {"k": 1}}
    assert ex.job_episodes(jobs[0]) == 8
    # A resumed run: "a" has seed 7 already, so the two go apart.
    jobs = ex.plan_jobs([s], ["a", "b"], {}, {"b": "m"}, {}, {ex.row_key(s, "a", "", 7)})
    assert [(j["chunk"]["controllers"], j["chunk"]["seeds"]) for j in jobs] == [(["a"], [8, 9, 10]),
                                                                               (["b"], [7, 8, 9, 10])]


def test_options_reach_the_scene():
    none = make_scene("fences-4", 3, gaps=0)
    three = make_scene("fences-4", 3, gaps=3)
    assert len(three.world.obstacles) == len(none.world.obstacles) + 3  # one short wall-side piece per gap
    assert len(make_scene("random", 3, density=0.0).world.obstacles) == 0
    from herd_sim.evaluate import build_config

    cfg = build_config(**ex.Setting("e", "fences-4", "gaps", 1, {"gaps": 1}, {"separation": 0.5},
                                    {"fear": {"low": 13.0, "high": 17.0}}, 123).sim())
    assert cfg.episode.max_steps == 123 and cfg.sheep.separation == 0.5
    assert cfg.randomization.separation is None and cfg.randomization.fear.low == 13.0


def test_a_run_resumes_without_duplicated_or_lost_rows(toy_installed, suite, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["--suite", f"{suite}:tiny", "--controller", "toy", "--out", str(out), "--workers", "1"]
    settings = ex.load_suite(f"{suite}:tiny")
    expected = sum(s.runs for s in settings)
    # A run killed part-way: the first job's rows, then a line cut off mid-row.
    jobs = ex.plan_jobs(settings, ["toy"], {}, {}, {}, set())
    ex.run_jobs(jobs[:1], out / "episodes.csv", workers=1, progress=False)
    with open(out / "episodes.csv", "a") as f:
        f.write('"[\\"open-fear\\", \\"open\\"')
    first = len(ex.read_rows(out / "episodes.csv"))
    assert 0 < first < expected
    assert ex.main(args) == 0
    rows = ex.read_rows(out / "episodes.csv")
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)) == expected
    summary = json.loads((out / "summary.json").read_text())
    # Resuming again runs nothing and gives the same summary.
    assert ex.main(args) == 0
    assert "0 to run" in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text()) == summary
    # The same suite in one uninterrupted run (two workers) gives the same summary.
    fresh = tmp_path / "fresh"
    assert ex.main(["--suite", f"{suite}:tiny", "--controller", "toy", "--out", str(fresh), "--workers", "2"]) == 0
    assert json.loads((fresh / "summary.json").read_text()) == summary


def test_figures_and_the_report_have_the_expected_series(toy_installed, suite, tmp_path):
    out = tmp_path / "out"
    assert ex.main(["--suite", f"{suite}:half", "--controller", "toy", "--out", str(out), "--workers", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    fear = [s for s in summary if s["experiment"] == "open-fear"]
    assert [(s["x"], s["runs"]) for s in fear] == [(5.0, 2), (25.0, 2)]
    assert sorted(s["x"] for s in summary if s["experiment"] == "fences-gaps") == [1, 3]
    assert (out / "open-fear.png").stat().st_size > 0 and (out / "fences-gaps.png").is_file()
    text = (out / "paper.md").read_text()
    assert "## open-fear" in text and "| open | 5.0 |" in text and "![open-fear](open-fear.png)" in text
    with open(out / "summary.csv") as f:
        assert len(list(csv.DictReader(f))) == len(summary)


def test_paper_values_are_drawn_beside_ours():
    paper = ex.load_paper()
    assert ex.paper_value(paper, "success", "filter-fear", "filter-0", "complex", 15.0) == 0.35
    assert ex.paper_value(paper, "success", "filter-fear", "filter-0", "dqn", 5) == 0.83  # the paper's learned
    assert ex.paper_value(paper, "success", "fences-4-gaps", "fences-4", "simple", 4) == 0.19
    assert ex.paper_value(paper, "success", "filter-fear", "filter-0", "strombom", 15.0) is None


@pytest.mark.parametrize("args, message", [
    (["--suite", "nope"], "unknown suite 'nope'"),
    (["--only", "moon-landing"], "unknown experiment 'moon-landing'"),
    (["--controller", "wolf"], "unknown controller 'wolf'"),
    (["--model", "m.pt", "--learned", "simple"], "not an installed controller that takes a model"),
])
def test_bad_input_is_refused_listing_the_valid_choices(args, message, tmp_path, capsys):
    assert ex.main(args + ["--out", str(tmp_path), "--plan"]) == 2
    assert message in capsys.readouterr().err


def test_a_missing_model_file_is_refused_naming_it(toy_installed, tmp_path, capsys, monkeypatch):
    """A bare shipped-model name (not a path) or a typo: a clear error, not a traceback."""
    import herd_sim.controllers as controllers

    monkeypatch.setattr(controllers, "takes", lambda name, param: True)  # toy stands in for a learned controller
    assert ex.main(["--model", "no-such-model.pt", "--learned", "toy", "--controller", "toy",
                    "--out", str(tmp_path), "--plan"]) == 2
    assert "--model no-such-model.pt: no such model file" in capsys.readouterr().err


def test_a_bad_suite_file_names_its_problem(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("bad:\n  experiments:\n    - {name: a, scenarios: [open], sweep: {speed: [1, 2]}}\n")
    with pytest.raises(ValueError, match="cannot sweep 'speed'"):
        ex.load_suite(f"{bad}:bad")
    bad.write_text("bad:\n  experiments:\n    - {name: a, scenarios: [mars]}\n")
    with pytest.raises(ValueError, match="unknown scenario 'mars'"):
        ex.load_suite(f"{bad}:bad")


def test_the_ray_backend_gives_exactly_the_rows_of_the_local_backend(toy_installed, suite, tmp_path):
    pytest.importorskip("ray")
    settings = ex.load_suite(f"{suite}:half")
    jobs = ex.plan_jobs(settings, ["toy"], {}, {}, {}, set())
    ex.run_jobs(jobs, tmp_path / "local.csv", workers=1, progress=False)
    ex.run_jobs(jobs, tmp_path / "ray.csv", workers=2, progress=False, backend="ray")
    local = sorted(ex.read_rows(tmp_path / "local.csv"), key=lambda r: r["key"])
    ray_rows = sorted(ex.read_rows(tmp_path / "ray.csv"), key=lambda r: r["key"])
    assert len(local) == sum(s.runs for s in settings) and ray_rows == local
