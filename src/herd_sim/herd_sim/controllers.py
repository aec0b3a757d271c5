"""Controllers by name, found through the ``herd.controllers`` entry-point group.

A package offers a controller by declaring it in its own ``setup.py``::

    entry_points={"herd.controllers": ["wolf = my_shepherds.wolf:WolfRule"]}

and, when its node needs more than the generic host (:mod:`herd_sim.controller_node`), the
node class that hosts it (a :class:`herd_sim.controller_node.ControllerNode` subclass; the learned
policy's node adds its local view and mode topics this way)::

    entry_points={"herd.controller_nodes": ["wolf = my_shepherds.wolf_node:WolfNode"]}

``evaluate``, ``bringup`` and the launch file list what is installed; nothing in herd_sim names
a package above it. A factory (class or function) takes keyword parameters and returns an
object implementing :class:`herd_sim.control.Controller`; a factory with a ``Params`` attribute
(a frozen dataclass) also takes a parameter YAML (``params_file=``). Names are listed without
importing anything; a factory's module is imported on first use (torch stays out of the rule
nodes). :func:`register` adds names at run time (tests, notebooks); they win over entry points.
"""

from __future__ import annotations

import dataclasses
import inspect
from importlib import import_module
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

CONTROLLER_GROUP = "herd.controllers"
NODE_GROUP = "herd.controller_nodes"
DEFAULT_CONTROLLER = "dqn"
"""What the bring-up and the launch file run when no controller is named (the shipped learned
shepherd), where a package provides it; without it a controller must be named."""

_RUNTIME: dict[str, str] = {}


def _entry_points(group: str) -> dict[str, EntryPoint]:
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=group):
        found.setdefault(ep.name, ep)  # the first on sys.path wins, as for console scripts
    return found


def _targets(group: str = CONTROLLER_GROUP) -> dict[str, str]:
    """name -> ``"module:attr"`` of the group, run-time registrations included."""
    out = {name: ep.value for name, ep in _entry_points(group).items()}
    if group == CONTROLLER_GROUP:
        out.update(_RUNTIME)
    return out


def register(name: str, target: str) -> None:
    """Add (or replace) ``name`` -> ``"module:factory"`` for this process."""
    if ":" not in target:
        raise ValueError(f"controller target must be 'module:factory', got {target!r}")
    _RUNTIME[name] = target


def available() -> list[str]:
    """Installed controller names, sorted (nothing is imported)."""
    return sorted(_targets())


def _load(target: str):
    module, _, attr = target.partition(":")
    obj = import_module(module.strip())
    for part in attr.strip().split("."):
        obj = getattr(obj, part)
    return obj


def controller_factory(name: str):
    """The factory (class or function) registered as ``name``; ValueError for unknown names."""
    targets = _targets()
    if name not in targets:
        raise ValueError(f"unknown controller {name!r}; installed: {', '.join(sorted(targets)) or 'none'}")
    return _load(targets[name])


def package_of(name: str) -> str:
    """The top-level package whose module provides controller ``name`` (its ROS package)."""
    targets = _targets()
    if name not in targets:
        raise ValueError(f"unknown controller {name!r}; installed: {', '.join(sorted(targets)) or 'none'}")
    return targets[name].partition(":")[0].split(".")[0].strip()


def takes(name: str, keyword: str) -> bool:
    """Whether controller ``name``'s factory accepts the keyword parameter ``keyword`` (e.g.
    ``model``): named in its signature, or a field of its ``Params`` when it takes ``**overrides``.
    The evaluator passes ``--model`` only to those."""
    factory = controller_factory(name)
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False
    if keyword in params:
        return True
    Params = getattr(factory, "Params", None)
    var_kw = any(p.kind is p.VAR_KEYWORD for p in params.values())
    return var_kw and dataclasses.is_dataclass(Params) and keyword in {f.name for f in dataclasses.fields(Params)}


def make_controller(name: str, **params: Any):
    """A new controller ``name`` with parameter overrides ``params`` (ValueError when invalid).

    ``params_file=PATH`` (optional) first loads the factory's ``Params`` dataclass from that
    YAML, then applies the other overrides.
    """
    return controller_maker(name, **params)()


def controller_maker(name: str, **params: Any):
    """A function of no arguments returning a new controller ``name`` (as :func:`make_controller`)
    on each call: the name is looked up and a ``params_file`` read once, not per instance (an
    entry-point scan costs tens of milliseconds, an evaluation makes one controller per episode)."""
    factory = controller_factory(name)
    params_file = params.pop("params_file", None)
    if params_file:
        Params = getattr(factory, "Params", None)
        if Params is None:
            raise ValueError(f"controller {name!r} takes no parameter file")
        loaded = load_params(Params, params_file)
        return lambda: factory(loaded, **params)
    return lambda: factory(**params)


def node_class(name: str):
    """The ROS node class registered to host controller ``name`` (``herd.controller_nodes``),
    or None: the generic :class:`herd_sim.controller_node.ControllerNode` hosts it."""
    target = _targets(NODE_GROUP).get(name)
    return None if target is None else _load(target)


def default_params_file(name: str) -> Path | None:
    """``share/<package>/config/<name>.yaml`` of the package providing ``name`` (installed
    share first, then the source tree beside the module), if it exists."""
    package = package_of(name)
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(package)) / "config" / f"{name}.yaml")
    except Exception:  # noqa: BLE001 - no ament index (plain pytest): the source tree copy
        pass
    try:
        spec_file = import_module(package).__file__
        if spec_file:
            candidates.append(Path(spec_file).resolve().parent.parent / "config" / f"{name}.yaml")
    except ImportError:
        pass
    return next((c for c in candidates if c.is_file()), None)


def load_params(cls, path: str | Path):
    """Read the dataclass ``cls`` from a YAML mapping at ``path``; errors name the file and key."""
    from herd_sim.config_io import dataclass_from_mapping, load_yaml_config

    return load_yaml_config(path, "controller parameters",
                            lambda data: dataclass_from_mapping(cls, data or {}, "controller parameters"))
