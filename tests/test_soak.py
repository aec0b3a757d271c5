"""The soak (issue 25, part 3) in CI: 50 short lockstep episodes through the real processes with
recording, checked by ``herd_sim.soak`` itself (docs/reliability.md, "Soak"): no missed
decision, every state and answer the simulator counts in the bag, every process's RSS within
the bound after the warm-up, wall time per episode stable, nothing left running. The long runs
(1,000 episodes; realtime with burners) are scripted: ``python -m herd_sim.soak --help``.

ROS domain 232 (Fast DDS refuses ids above 232; the other test files use 14-16, 20-231).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from herd_sim.soak import running, start_time

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

DOMAIN = 232
EPISODES = 50


# (a pid's start time tells it from a reused one: herd_sim.soak's helpers)


def _herd_process(pid: int) -> bool:
    """``pid`` runs (not a zombie) one of the workspace's programs (not a reused pid)."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False
    return running(pid, start_time(pid)) and "herd" in cmdline


def _print_logs(out: Path, stdout: str) -> None:
    print(f"===== soak output =====\n{stdout[-8000:]}")
    for path in [out / "soak.md", *sorted((out / "stack").glob("*.log")), out / "bringup.stderr.log"]:
        if path.exists():
            print(f"===== {path.name} =====\n{path.read_text(errors='replace')[-6000:]}")


def test_a_50_episode_soak_keeps_every_guarantee(tmp_path):
    out = tmp_path / "soak"
    cmd = [sys.executable, "-m", "herd_sim.soak", "--episodes", str(EPISODES), "--scenario", "open",
           "--max-steps", "20", "--controller", "simple", "--domain-id", str(DOMAIN), "--rss-period", "0.25",
           "--wall-ratio-bound", "3", "--timeout", "150", "--out", str(out)]
    log = tmp_path / "soak.out"
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
    started = start_time(proc.pid)
    t0 = time.monotonic()
    try:
        rc = proc.wait(timeout=200)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # the soak stops the stack and its burners
        try:
            rc = proc.wait(timeout=45)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
    wall = time.monotonic() - t0
    # Nothing left: the soak, the bring-up and every process it started (by pid and start time).
    children = {}
    try:
        children = json.loads((out / "stack" / "pids.json").read_text())
    except (OSError, ValueError):
        pass
    report = json.loads((out / "soak.json").read_text()) if (out / "soak.json").exists() else None
    left = [f"soak (pid {proc.pid})"] if running(proc.pid, started) else []
    deadline = time.monotonic() + 10
    while True:  # the soak checked them by start time too; here: a live pid still running a herd program
        left_children = [f"{name} (pid {pid})" for name, pid in children.items() if _herd_process(pid)]
        if not left_children or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    for name, pid in children.items():  # whatever is left goes now (by pid), and the test fails
        if _herd_process(pid):
            os.kill(pid, signal.SIGKILL)
    text = log.read_text(errors="replace")
    try:
        assert rc == 0, f"soak exit {rc}"
        assert report is not None and report["failures"] == [], report and report["failures"]
        assert not left and not left_children, f"processes left behind: {left + left_children}"
        assert report["episodes"] == EPISODES and report["statuses"]
        t = report["totals"]
        assert t["missed_decisions"] == 0 and t["decisions"] > 0
        rows = {r["topic"]: r for r in report["topics"]}
        for topic in ("/herd/sheep", "/herd/sheep/state", "/herd/shepherd", "/herd/shepherd/odom", "/clock"):
            assert rows[topic]["ok"] and rows[topic]["bag"] == t["states_sent"], rows[topic]
        force = rows["/herd/shepherd/force"]
        assert force["ok"] and t["answers_received"] <= force["bag"] <= t["answers_received"] + 1, force
        assert rows["/herd/episode"]["bag"] == 2 * EPISODES + 1 and rows["/herd/controller/status"]["bag"] == EPISODES
        assert report["bag_report"]["agree"] == EPISODES
        assert set(report["rss"]) == {"bringup", "record", "planner", "controller", "simulator"}
        assert all(r["within_bound"] and r["samples"] >= 10 for r in report["rss"].values()), report["rss"]
        assert report["wall"]["stable"] and report["wall"]["episodes"] == EPISODES
        assert "every guarantee holds" in (out / "soak.md").read_text()
    except AssertionError:
        _print_logs(out, text)
        raise
    rss = ", ".join(f"{n} {r['baseline_mb']:.0f}->{r['end_mb']:.0f} MB" for n, r in report["rss"].items())
    print(f"MEASURED soak {EPISODES} episodes in {wall:.0f} s (the soak's run {report['wall_s']:.0f} s): "
          f"{t['decisions']} decisions, wall per episode median {report['wall']['median_s']:.3f} s; RSS {rss}")
