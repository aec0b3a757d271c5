"""Controllers by name: ``make_controller("complex", safe_margin=10.0)``.

The table maps a name to ``"module:factory"``; the module is imported on first use, so a name
whose package is absent (or heavy, like torch for the DQN) costs nothing until asked for. A
factory is called with the keyword parameters and returns an object implementing
``herd_sim.control.Controller``. Adding the learned policy is one line in ``CONTROLLERS``
(``"dqn": "herd_policy.controller:DQNController"``) or, from another package,
``register("dqn", "herd_policy.controller:DQNController")``.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

CONTROLLERS: dict[str, str] = {
    "simple": "herd_baselines.simple_rule:SimpleRule",
    "complex": "herd_baselines.complex_rule:ComplexRule",
    "strombom": "herd_baselines.strombom:Strombom",
    # The learned policy (imported only when asked for: torch stays out of the rule nodes).
    "dqn": "herd_policy.controller:DQNController",
    # The DQN with a rule taking over where its training never went (a split or left flock).
    "dqn-fallback": "herd_policy.fallback:DQNWithFallback",
    # The rules restricted to the DQN's 8 noisy actions (the demonstrators of DQfD training).
    "snapped-simple": "herd_policy.expert:snapped_simple",
    "snapped-complex": "herd_policy.expert:snapped_complex",
}


def register(name: str, target: str) -> None:
    """Add (or replace) ``name`` -> ``"module:factory"``."""
    if ":" not in target:
        raise ValueError(f"controller target must be 'module:factory', got {target!r}")
    CONTROLLERS[name] = target


def available() -> list[str]:
    """Registered controller names, sorted."""
    return sorted(CONTROLLERS)


def controller_factory(name: str):
    """The factory (class or function) registered as ``name``; ValueError for unknown names."""
    try:
        target = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(available())}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_controller(name: str, **params: Any):
    """A new controller ``name`` with parameter overrides ``params`` (ValueError when invalid).

    ``params_file=PATH`` (optional) first loads the controller's parameter YAML, then applies
    the other overrides.
    """
    factory = controller_factory(name)
    params_file = params.pop("params_file", None)
    if params_file:
        Params = getattr(factory, "Params", None)
        if Params is None:
            raise ValueError(f"controller {name!r} takes no parameter file")
        from herd_baselines.params import load_params

        return factory(load_params(Params, params_file), **params)
    return factory(**params)


def default_params_file(name: str) -> Path | None:
    """The package's YAML for ``name`` (installed share/ or the source tree), if any."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config" / f"{name}.yaml"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory("herd_baselines")) / "config" / f"{name}.yaml")
    except Exception:  # noqa: BLE001 - no ament index (plain pytest): the source tree copy
        pass
    for c in candidates:
        if c.is_file():
            return c
    return None
