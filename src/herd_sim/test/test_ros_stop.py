"""A SIGINT inside rclpy's Task constructor leaves a report that the nodes drop; nothing else is dropped."""

import sys
from types import SimpleNamespace

from rclpy.task import Future

from herd_sim import ros_stop


def test_only_the_half_built_task_report_is_dropped(monkeypatch):
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    ros_stop.quiet_half_built_tasks()
    ros_stop.quiet_half_built_tasks()  # once per process: a second call adds no second layer
    artifact = SimpleNamespace(exc_type=AttributeError, object=Future.__del__,
                               exc_value=AttributeError("'Task' object has no attribute '_exception'"))
    other = SimpleNamespace(exc_type=AttributeError, object=len, exc_value=AttributeError("_exception"))
    real = SimpleNamespace(exc_type=ValueError, object=Future.__del__, exc_value=ValueError("boom"))
    for u in (artifact, other, real):
        sys.unraisablehook(u)
    assert seen == [other, real]
    assert ros_stop.is_half_built_task(artifact) and not ros_stop.is_half_built_task(real)
