"""``ros2 run herd_baselines simple_rule | complex_rule | strombom``: each rule in the generic
controller node (:mod:`herd_sim.controller_node`; ``ros2 run herd_sim controller complex`` is
the same node)."""

from __future__ import annotations

import sys

from herd_sim.controller_node import run


def main_simple(args=None) -> None:
    sys.exit(run("simple", "simple_rule", args))


def main_complex(args=None) -> None:
    sys.exit(run("complex", "complex_rule", args))


def main_strombom(args=None) -> None:
    sys.exit(run("strombom", "strombom", args))
