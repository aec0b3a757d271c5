"""The evaluator: statistics on hand-made rows, and tiny end-to-end runs of the CLI with the
test-only ``toy`` controller (conftest.py): the evaluator knows controllers only by name."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from herd_sim.evaluate import format_table, main, summarize


def test_summary_statistics():
    rows = [dict(scenario="filter-0", controller="simple", seed=s, status=st, steps=n, shepherd_path_m=p)
            for s, (st, n, p) in enumerate([("success", 1000, 100.0), ("success", 3000, 300.0), ("timeout", 5000, 50.0),
                                            ("timeout", 5000, 70.0)])]
    (s,) = summarize(rows)
    assert s["runs"] == 4 and s["successes"] == 2 and s["success_rate"] == 0.5
    assert s["time_success_mean"] == 2000 and s["time_success_std"] == 1000
    assert s["time_all_mean"] == 3500  # failures count at the limit
    assert s["path_success_mean_m"] == 200 and s["paper_success"] == 0.13
    assert "| filter-0 | simple | 4 | 0.500 | 0.13 | 2000 ± 1000 |" in format_table([s])


def test_cli_runs_an_installed_controller_writes_results_and_pictures(toy_installed, tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(["--controller", "toy", "--scenario", "open", "--episodes", "2", "--seed", "5",
                 "--max-steps", "300", "--workers", "1", "--png", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "| open | toy | 2 |" in text
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["controller"], r["seed"]) for r in rows] == [("toy", "5"), ("toy", "6")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"].startswith("evaluate --controller toy")
    assert (out / "open_toy_seed5.png").stat().st_size > 0


def test_all_means_every_installed_controller_that_takes_no_model_file(toy_installed, tmp_path, capsys):
    from herd_sim.controllers import available, takes

    assert main(["--controller", "all", "--scenario", "open", "--episodes", "1", "--max-steps", "5",
                 "--workers", "1", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    expected = [n for n in available() if not takes(n, "model")]
    assert "toy" in expected
    for name in expected:
        assert f"| open | {name} | 1 |" in text


def test_a_model_for_controllers_that_take_none_is_refused(toy_installed, capsys):
    assert main(["--controller", "toy", "--model", "x.pt", "--episodes", "1"]) == 2
    assert "none of toy takes a model file" in capsys.readouterr().err


def test_a_bad_controller_parameter_is_refused_before_any_episode(toy_installed, tmp_path, capsys):
    bad = tmp_path / "toy.yaml"
    bad.write_text("behind: 3\n")
    # toy has no Params dataclass: a parameter file is refused, naming the controller
    assert main(["--controller", "toy", "--params", f"toy={bad}", "--episodes", "1"]) == 2
    assert "toy" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["--controller", "nope"], ["--scenario", "moon"], ["--episodes", "0"],
                                  ["--workers", "0"], ["--max-steps", "0"], ["--epsilon", "nan"]])
def test_cli_rejects_bad_arguments(toy_installed, args, capsys):
    assert main(args + ["--episodes", "1"] if "--episodes" not in args else args) == 2
    assert "error" in capsys.readouterr().err


def _children(pid: int) -> set[int]:
    found = set()
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":\t", 1) for line in status.read_text().splitlines() if ":\t" in line)
        except OSError:  # the process ended while we looked
            continue
        if int(fields.get("PPid", "0").strip()) == pid:
            found.add(int(status.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/status").read_text().find("State:\tZ") < 0
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc to find the workers")
def test_sigterm_ends_the_worker_processes_too(toy_site):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(toy_site), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "herd_sim.evaluate", "--controller", "toy",
                             "--scenario", "filter-0", "--episodes", "400", "--workers", "2", "--max-steps", "5000"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = {c for c in _children(proc.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text(errors="replace")}
        time.sleep(0.2)
    assert len(workers) == 2, "the evaluation's two workers never started"
    time.sleep(2.0)  # the workers are inside their blocks of seeds
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) != 0
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), "workers outlived the terminated evaluation"


def test_scenario_options_reach_the_scenes_and_are_checked(toy_installed, tmp_path, capsys):
    assert main(["--controller", "toy", "--scenario", "fences-4", "--gaps", "3", "--episodes", "1",
                 "--max-steps", "5", "--workers", "1", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "episodes.json").read_text())
    assert rows[0]["options"] == {"gaps": 3}
    assert main(["--controller", "toy", "--scenario", "filter-0", "--gaps", "3", "--episodes", "1"]) == 2
    assert "unknown option(s) ['gaps'] for filter-0" in capsys.readouterr().err
    assert main(["--controller", "toy", "--scenario", "random", "--density", "1.5", "--episodes", "1"]) == 2
    assert "density must be in [0, 1]" in capsys.readouterr().err
