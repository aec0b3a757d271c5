"""Parameter helpers shared by herd's nodes: ParameterDescriptor builders (ranges enforced by rclpy at
start-up) and the refusal of a parameter a node never declared."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def float_range(description: str, low: float, high: float, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high))])


def int_range(description: str, low: int, high: int, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               integer_range=[IntegerRange(from_value=int(low), to_value=int(high), step=1)])


def refuse_undeclared(node, what: str) -> None:
    """ValueError for a ``-p name:=value`` that ``node`` never declared (a typo, or a parameter of
    another node): rclpy would ignore it silently. Call it after the node's last declaration;
    ``what`` names the node in the message."""
    given = {name for name in node._parameter_overrides if "." not in name}
    unknown = sorted(given - set(node._parameters))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for {what}; it declares {sorted(node._parameters)}")
