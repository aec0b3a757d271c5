"""The evaluator: statistics on hand-made rows, and a tiny end-to-end run of the CLI."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from herd_baselines.evaluate import format_table, main, summarize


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


def test_cli_runs_writes_results_and_pictures(tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(["--controller", "simple,strombom", "--scenario", "open", "--episodes", "2", "--seed", "5",
                 "--max-steps", "300", "--workers", "1", "--png", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "| open | simple | 2 |" in text and "| open | strombom | 2 |" in text
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["controller"], r["seed"]) for r in rows] == [("simple", "5"), ("simple", "6"), ("strombom", "5"),
                                                             ("strombom", "6")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"].startswith("evaluate --controller simple,strombom")
    assert (out / "open_simple_seed5.png").stat().st_size > 0 and (out / "open_strombom_seed5.png").is_file()


@pytest.mark.parametrize("args", [["--controller", "nope"], ["--scenario", "moon"], ["--episodes", "0"],
                                  ["--workers", "0"], ["--max-steps", "0"]])
def test_cli_rejects_bad_arguments(args, capsys):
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
def test_sigterm_ends_the_worker_processes_too():
    proc = subprocess.Popen([sys.executable, "-m", "herd_baselines.evaluate", "--controller", "simple",
                             "--scenario", "filter-0", "--episodes", "400", "--workers", "2", "--max-steps", "5000"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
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
