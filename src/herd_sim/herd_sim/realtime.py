"""Realtime mode's decision slots and the deadlines missed (pure: no rclpy, no clock of its own).

In ``realtime`` mode the simulator makes one decision per slot of ``period_s`` wall seconds
(``frame_skip * dt / realtime_factor``); decision slot k is due at ``first_due_s + k * period_s``.
A decision is on time when it comes before its slot is over (less than one period after it was
due). One that comes later takes the slot it falls in, and every slot passed over is a
**deadline miss**: a decision the simulation never made, so simulated time falls one period
further behind wall time (the schedule does not catch up; it goes on from the slot reached).
A ROS timer behaves exactly so (rcl moves a timer that missed calls forward to its next due time
on the same grid, without making up the calls it skipped), so the misses counted here are the
timer calls the simulator's executor never got to, however they came about: a long step, a
loaded machine, a slow publish.

:class:`RealtimeSchedule` is fed the time of each decision and counts per episode
(:meth:`RealtimeSchedule.begin_episode` zeroes the counts; the slots run on across episodes, as
the node's timer does): ``misses`` (slots passed over) and ``max_lateness_s`` (the largest delay
of a decision after its due time, always below one period).
"""

from __future__ import annotations

import math


class RealtimeSchedule:
    """Decision slots of ``period_s`` from ``first_due_s`` on (seconds of one monotonic clock)."""

    def __init__(self, period_s: float, first_due_s: float):
        period_s = float(period_s)
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a positive number of seconds, got {period_s!r}")
        if not math.isfinite(float(first_due_s)):
            raise ValueError(f"first_due_s must be finite, got {first_due_s!r}")
        self.period_s = period_s
        self.first_due_s = float(first_due_s)
        self.slot = 0  # the next decision's slot
        self.misses = 0  # slots passed over in this episode
        self.max_lateness_s = 0.0  # in this episode
        self.total_misses = 0  # over the run

    @property
    def due_s(self) -> float:
        """When the next decision is due."""
        return self.first_due_s + self.slot * self.period_s

    def decision(self, now_s: float) -> int:
        """A decision is made at ``now_s``: the number of slots it passed over (0 when on time)."""
        due = self.due_s
        late = float(now_s) - due
        skipped = int(math.floor(late / self.period_s)) if late >= self.period_s else 0
        if skipped:
            self.slot += skipped
            self.misses += skipped
            self.total_misses += skipped
            late -= skipped * self.period_s
        self.max_lateness_s = max(self.max_lateness_s, late)
        self.slot += 1
        return skipped

    def begin_episode(self) -> None:
        """Zero the per-episode counts (the slots go on)."""
        self.misses = 0
        self.max_lateness_s = 0.0
