"""Fixtures shared by every package's tests and the workspace tests (pytest.ini's testpaths)."""

import os
import textwrap

import pytest

# -- hypothesis profiles for the fuzz tests (test_fuzz_*.py) --------------------------------
# ``ci`` (the default): few examples per test, so the whole fuzz set stays within seconds, drawn
# deterministically (derandomize: a CI run never turns red by luck; the regressions found are
# kept as explicit ``@example``s) and with no example database written; no deadline (a loaded
# machine's timings are noise). ``HERD_FUZZ=long`` selects ``fuzz``: many more, random examples
# for a deliberate search (its database is hypothesis's default, ``.hypothesis/``). Registered
# here so that every package's tests share them; tests that are costly per example take a
# fraction of the profile's ``max_examples``.
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # pragma: no cover - hypothesis missing: the fuzz tests fail to import
    pass
else:
    settings.register_profile("ci", max_examples=30, deadline=None, derandomize=True, database=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("fuzz", max_examples=1000, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile("fuzz" if os.environ.get("HERD_FUZZ", "") == "long" else "ci")


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """A model file of an untrained Q-network (seeded): exercises the DQN path, not its skill."""
    import torch

    from herd_policy.env import EnvConfig
    from herd_policy.model import save_model
    from herd_policy.network import QNetwork

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    save_model(path, QNetwork(), EnvConfig(), train={"note": "untrained, for tests"}, config_hash="test", decisions=0)
    return path


@pytest.fixture(scope="session")
def tiny_steering_model(tmp_path_factory):
    """An untrained model of steering-point actions and the flock-centred view (seeded, its
    last layer scaled so that its choice varies with the view)."""
    import torch

    from herd_policy.env import EnvConfig
    from herd_policy.model import save_model
    from herd_policy.network import QNetwork

    torch.manual_seed(3)
    net = QNetwork(n_actions=64)
    with torch.no_grad():
        net.head[-1].weight.mul_(50.0)
        net.head[-1].bias.mul_(50.0)
    path = tmp_path_factory.mktemp("model") / "tiny_steering.pt"
    save_model(path, net, EnvConfig(action_space="steering", view_centre="flock"),
               train={"note": "untrained, for tests"}, config_hash="test", decisions=0)
    return path


@pytest.fixture(scope="session")
def tiny_state_clone(tmp_path_factory):
    """An untrained MLP of the state-mlp controller (seeded, milestone frame, its last layer
    scaled so that its choice varies with the state)."""
    import torch

    from herd_policy.state_realizability import save_student, student
    from herd_policy.state_view import state_dim

    torch.manual_seed(5)
    net = student(state_dim(3), 64, 16)
    with torch.no_grad():
        net[-1].weight.mul_(20.0)
    path = tmp_path_factory.mktemp("clone") / "tiny_state_clone.pt"
    save_student(path, net, state_dim(3), 16, "milestone")
    return path


# -- a controller package that exists only for the tests -----------------------------------
# It declares nothing but its entry point: ``toy_site`` writes, into a temporary folder, a module
# ``herd_toy`` and the installed-dist metadata (``herd_toy-0.1.dist-info/entry_points.txt``) that
# pip or colcon would write for a package whose setup.py says
# ``entry_points={"herd.controllers": ["toy = herd_toy:TowardFlock"]}``. With the folder on
# ``sys.path`` (in-process: ``toy_installed``) or ``PYTHONPATH`` (child processes), ``toy`` is an
# installed controller like any other; herd_sim's tests use it instead of the packages above it.



TOY_MODULE = textwrap.dedent('''
    """A deliberately plain controller: head for a point behind the flock, seen from the goal."""
    import numpy as np


    class TowardFlock:
        name = "toy"

        def __init__(self, behind: float = 20.0, gain: float = 4.0):
            if not behind > 0:
                raise ValueError(f"behind must be > 0 px, got {behind}")
            self.behind, self.gain = float(behind), float(gain)
            self._subgoal = None

        @property
        def subgoal(self):
            return self._subgoal

        def reset(self, world, cfg, seed):
            self._subgoal = None

        def act(self, obs):
            centre = np.asarray(obs.sheep_pos, dtype=float).mean(axis=0)
            away = centre - np.asarray(obs.goal, dtype=float)
            away = away / max(float(np.hypot(*away)), 1e-9)
            self._subgoal = centre + self.behind * away
            return self.gain * (self._subgoal - np.asarray(obs.shepherd_pos, dtype=float)) \\
                - np.asarray(obs.shepherd_vel, dtype=float)
''')

ENTRY_POINTS = "[herd.controllers]\ntoy = herd_toy:TowardFlock\n"


@pytest.fixture(scope="session")
def toy_site(tmp_path_factory):
    """A folder holding the toy controller package as an installed dist."""
    site = tmp_path_factory.mktemp("toy_site")
    (site / "herd_toy.py").write_text(TOY_MODULE)
    info = site / "herd_toy-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: herd-toy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


@pytest.fixture
def toy_installed(toy_site, monkeypatch):
    """The toy package importable and its entry point visible in this process."""
    import importlib

    monkeypatch.syspath_prepend(str(toy_site))
    importlib.invalidate_caches()
    return toy_site
