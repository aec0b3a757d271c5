"""A controller from a package that only declares the ``herd.controllers`` entry point runs
through the whole stack: ``bringup`` lists it, ``herd_sim controller NAME`` hosts it in the
generic node, and the episode equals the in-process one (conftest.py's ``toy`` package)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig

pytestmark = pytest.mark.ros


def _env(site) -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]))


def test_bringup_lists_and_runs_a_controller_it_has_never_heard_of(toy_site, toy_installed, tmp_path):
    from herd_sim.controllers import make_controller

    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "herd_sim.bringup", "--controller", "toy", "--scenario", "open",
                           "--seed", "2", "--max-steps", "300", "--out", str(out), "--domain-id", "231"],
                          capture_output=True, text=True, timeout=120, env=_env(toy_site))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (episode,) = json.loads((out / "summary.json").read_text())["episodes"]
    cfg = SimConfig().replace(episode={"max_steps": 300})
    (ref,), _ = run_episodes([make_episode("open", 2, cfg)], lambda: make_controller("toy"), cfg)
    assert (episode["status"], int(episode["steps"])) == (ref.status, ref.steps)
    assert float(episode["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert "toy_controller" in (out / "controller.log").read_text() or "controller toy" in (out / "controller.log").read_text()


def test_without_the_package_the_name_is_not_offered(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "herd_sim.bringup", "--controller", "toy"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice: 'toy'" in proc.stderr
