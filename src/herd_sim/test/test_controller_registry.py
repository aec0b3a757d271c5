"""Controllers are found by name: a package declares them in the ``herd.controllers``
entry-point group and every tool lists what is installed (herd_sim names no package above it)."""

from __future__ import annotations

import numpy as np
import pytest

from herd_sim import controllers
from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


def test_a_package_that_only_declares_the_entry_point_is_installed(toy_installed):
    assert "toy" in controllers.available()
    assert controllers.package_of("toy") == "herd_toy"
    toy = controllers.make_controller("toy", behind=30.0)
    assert toy.name == "toy" and toy.behind == 30.0
    assert controllers.node_class("toy") is None  # the generic ControllerNode hosts it
    assert not controllers.takes("toy", "model") and controllers.takes("toy", "behind")
    assert controllers.default_params_file("toy") is None


def test_an_installed_controller_runs_in_process(toy_installed):
    cfg = SimConfig().replace(episode={"max_steps": 50})
    results, _ = run_episodes([make_episode("open", 3, cfg)], lambda: controllers.make_controller("toy"), cfg)
    assert results[0].steps == 50 and results[0].status == "timeout"


def test_unknown_names_and_bad_parameters_are_value_errors(toy_installed):
    with pytest.raises(ValueError, match="unknown controller 'nope'; installed: .*toy"):
        controllers.make_controller("nope")
    with pytest.raises(ValueError, match="behind must be > 0"):
        controllers.make_controller("toy", behind=-1.0)
    with pytest.raises(ValueError, match="takes no parameter file"):
        controllers.make_controller("toy", params_file="x.yaml")


def test_run_time_registration_wins_and_needs_module_colon_factory(toy_installed):
    controllers.register("toy-copy", "herd_toy:TowardFlock")
    try:
        assert "toy-copy" in controllers.available()
        assert controllers.make_controller("toy-copy").name == "toy"
    finally:
        controllers._RUNTIME.pop("toy-copy")
    with pytest.raises(ValueError, match="module:factory"):
        controllers.register("broken", "no_colon_here")


def test_the_toy_gives_a_finite_force(toy_installed):
    from herd_sim.control import observe
    from herd_sim.episode import HerdSim

    cfg = SimConfig()
    sim = HerdSim([make_episode("open", 0, cfg)], cfg)
    force = controllers.make_controller("toy").act(observe(sim, 0))
    assert force.shape == (2,) and np.all(np.isfinite(force))
