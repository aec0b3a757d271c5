"""The paper's numbers, read from ``share/herd_sim/config/paper_results.yaml`` (their one home).

``experiments`` draws them beside ours in every figure and table; ``evaluate`` prints the
paper's success rate at fear 15 (its headline setting) beside each scene's row.
"""

from __future__ import annotations

from pathlib import Path

PAPER_NAMES = {"dqn": "learned", "dqn-fallback": "learned"}
"""Our controller -> the paper's method of the same kind (its learned shepherd)."""

HEADLINE_FEAR = 15.0
"""The fear coefficient of the paper's headline results (FACTS.md, "Results to beat")."""


def config_file(name: str) -> Path:
    """A file of herd_sim's ``config/``: the installed share directory's, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("herd_sim")) / "config" / name
        if p.is_file():
            return p
    except Exception:  # noqa: BLE001 - no ament index (plain pytest): the source tree copy
        pass
    return Path(__file__).resolve().parent.parent / "config" / name


def load_paper() -> dict:
    """The whole table: metric -> experiment -> scenario -> paper method -> {x: value}."""
    from herd_sim.config_io import read_yaml

    return read_yaml(config_file("paper_results.yaml"), "paper results") or {}


def paper_value(paper: dict, metric: str, experiment: str, scenario: str, controller: str, x) -> float | None:
    """The paper's ``metric`` for our ``controller`` at ``x`` of ``experiment`` on ``scenario``
    (None where its charts give none)."""
    table = paper.get(metric, {}).get(experiment, {}).get(scenario, {})
    by_x = table.get(PAPER_NAMES.get(controller, controller), {})
    for k, v in by_x.items():
        if x is not None and float(k) == float(x):
            return float(v)
    return None


def headline_success(paper: dict, scenario: str, controller: str) -> float | None:
    """The paper's success rate on ``scenario`` at fear 15 (from its fear sweeps), or None."""
    for experiment, by_scenario in paper.get("success", {}).items():
        if experiment.endswith("-fear") and scenario in by_scenario:
            value = paper_value(paper, "success", experiment, scenario, controller, HEADLINE_FEAR)
            if value is not None:
                return value
    return None
