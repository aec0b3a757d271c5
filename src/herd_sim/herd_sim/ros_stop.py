"""A requested stop of a herd node (SIGINT) without rclpy's teardown noise.

rclpy's SIGINT handler shuts the context down and then raises KeyboardInterrupt wherever the
node's thread is. When that lands inside the constructor of an rclpy ``Task`` (the executor
makes one per callback), the half-built Task is later collected and its ``Future.__del__``
raises ``AttributeError: 'Task' object has no attribute '_exception'``, which Python prints as
"Exception ignored in ..." with a traceback, although the node stopped cleanly (seen once in
tests/test_faults.py's controller log in CI). :func:`quiet_half_built_tasks` drops exactly
that report and passes every other unraisable exception on.
"""

from __future__ import annotations

import sys


def is_half_built_task(unraisable) -> bool:
    """True for the report of rclpy's ``Future.__del__`` on a Task whose constructor was interrupted."""
    obj = getattr(unraisable, "object", None)
    return (isinstance(getattr(unraisable, "exc_value", None), AttributeError)
            and getattr(obj, "__qualname__", "") == "Future.__del__"
            and getattr(obj, "__module__", "") == "rclpy.task"
            and "_exception" in str(unraisable.exc_value))


def quiet_half_built_tasks() -> None:
    """Install (once per process) an unraisable hook that drops :func:`is_half_built_task` reports."""
    previous = sys.unraisablehook
    if getattr(previous, "_herd_quiet_tasks", False):
        return

    def hook(unraisable):
        if not is_half_built_task(unraisable):
            previous(unraisable)

    hook._herd_quiet_tasks = True
    sys.unraisablehook = hook
