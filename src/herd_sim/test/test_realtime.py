"""Realtime mode's deadline misses: the pure schedule (herd_sim.realtime) and the simulator node's
realtime path with an injected clock (no spinning, no other process: the node's timers never
fire; its ticks are called by the test)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from herd_sim.realtime import RealtimeSchedule

P = 0.25  # s: frame_skip 5 * dt 0.05 at 1x


def test_decisions_on_their_slots_miss_nothing_and_keep_their_lateness():
    sc = RealtimeSchedule(P, 10.0)
    for k, late in enumerate([0.0, 0.01, 0.2, 0.249]):
        assert sc.decision(10.0 + k * P + late) == 0
    assert sc.misses == 0 and sc.slot == 4
    assert sc.max_lateness_s == pytest.approx(0.249)


def test_a_decision_more_than_a_period_late_takes_its_slot_and_counts_those_passed_over():
    sc = RealtimeSchedule(P, 10.0)
    sc.decision(10.0)
    # due at 10.25, comes at 10.80: the slots of 10.25 and 10.50 passed over, it takes 10.75's
    assert sc.decision(10.80) == 2
    assert (sc.misses, sc.total_misses, sc.slot) == (2, 2, 4)
    assert sc.max_lateness_s == pytest.approx(0.05)
    # the schedule goes on from the slot reached: the next decision is due at 11.00
    assert sc.due_s == pytest.approx(11.0)
    assert sc.decision(11.0) == 0 and sc.misses == 2


def test_the_counts_are_per_episode_the_slots_run_on():
    sc = RealtimeSchedule(P, 0.0)
    sc.decision(0.0)
    sc.decision(0.6)  # due 0.25: one slot (0.25) passed over, takes 0.5
    assert sc.misses == 1
    sc.begin_episode()
    assert (sc.misses, sc.max_lateness_s, sc.total_misses) == (0, 0.0, 1)
    assert sc.decision(0.75) == 0 and sc.slot == 4


def test_a_rcl_timer_that_skips_calls_gives_exactly_its_skipped_calls_as_misses():
    """rcl moves a late timer to its next due time on the same grid and drops the calls it
    missed: the schedule counts exactly those."""
    rng = np.random.default_rng(0)
    start, skipped, sc = 5.0, 0, RealtimeSchedule(P, 5.0 + P)
    next_call = start + P
    for _ in range(500):
        now = next_call + (rng.uniform(0, 3.5 * P) if rng.random() < 0.1 else rng.uniform(0, 0.3 * P))
        sc.decision(now)
        # rcl_timer_call: next_call += period; if still behind, move on by whole periods
        next_call += P
        if next_call < now:
            ahead = math.ceil((now - next_call) / P)
            skipped += ahead
            next_call += ahead * P
    assert skipped > 0 and sc.total_misses == skipped


@pytest.mark.parametrize("period,first", [(0.0, 0.0), (-1.0, 0.0), (float("nan"), 0.0), (P, float("inf"))])
def test_a_schedule_refuses_a_bad_period_or_start(period, first):
    with pytest.raises(ValueError):
        RealtimeSchedule(period, first)


# -- the simulator node's realtime path -----------------------------------------------------------

@pytest.fixture
def realtime_node():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from herd_sim.sim_node import SimulatorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=232)  # nothing is published to another process
    params = {"mode": "realtime", "realtime_factor": 1.0, "scenario": "open", "max_steps": 25, "episodes": 2,
              "start_timeout_s": 0.0, "shutdown_when_done": False}
    node = SimulatorNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    statuses = []
    node.pub_episode.publish = statuses.append  # the episode statuses, read back here
    clock = {"t": 100.0}
    node._now = lambda: clock["t"]
    node._rt_wait_since = clock["t"] - 1.0
    yield node, clock, statuses
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _values(msg) -> dict:
    return {kv.key: kv.value for kv in msg.values}


def test_the_simulator_counts_its_realtime_deadline_misses_per_episode(realtime_node):
    node, clock, statuses = realtime_node
    assert node.realtime_period_s == pytest.approx(P)
    node._realtime_wait_tick()  # the start wait is over (start_timeout_s 0): first state, then slots
    assert node.schedule is not None and node._counts["states_sent"] == 1
    # 5 decisions end the episode (25 steps): on time, on time, 0.55 s late (2 slots passed
    # over), on its slot, on its slot
    for t in (100.25, 100.5, 101.3, 101.5, 101.75):
        clock["t"] = t
        node._realtime_tick()
    ends = [_values(s) for s in statuses if _values(s).get("status") not in ("running", "finished")]
    assert len(ends) == 1, [_values(s) for s in statuses]
    end = ends[0]
    assert end["status"] == "timeout" and end["steps"] == "25"
    assert (end["deadline_misses"], end["decisions"], end["states_sent"]) == ("2", "5", "6")
    assert float(end["max_lateness_ms"]) == pytest.approx(50.0, abs=1e-6)
    assert (end["missed_decisions"], end["first_state_ns"]) == ("0", "0")
    # the next episode starts with zero counts; its first decision is on time
    start = _values(statuses[-1])
    assert (start["status"], start["deadline_misses"], start["first_state_ns"]) == ("running", "0", str(26 * 50_000_000))
    clock["t"] = 102.0
    node._realtime_tick()
    assert node.schedule.misses == 0 and node.schedule.total_misses == 2


def test_a_realtime_answer_to_an_earlier_episodes_state_never_drives_the_next(realtime_node):
    from builtin_interfaces.msg import Time

    from herd_sim import messages as m

    node, clock, statuses = realtime_node
    node._realtime_wait_tick()
    for t in (100.25, 100.5, 100.75, 101.0, 101.25):  # episode 1 ends
        clock["t"] = t
        node._realtime_tick()
    old = m.force_message(np.array([3.0, 4.0]), Time(sec=1, nanosec=250_000_000))  # episode 1's final state
    node._on_force(old)
    assert np.array_equal(node.command, np.zeros(2))
    new = m.force_message(np.array([1.0, -1.0]), m.sim_time(26, 0.05))  # episode 2's first state
    node._on_force(new)
    assert np.array_equal(node.command, [1.0, -1.0])
    assert node._counts["answers_received"] == 2


def test_the_start_waits_for_the_episode_subscribers_it_is_told_of():
    """``min_event_subscribers``: a supervisor (the bring-up) that watches only the episode events
    is waited for like a state subscriber, so that it sees every episode's end."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from herd_sim import topics
    from herd_sim.sim_node import SimulatorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=232)
    try:
        node = SimulatorNode(context=ctx, parameter_overrides=[
            Parameter("scenario", value="open"), Parameter("min_subscribers", value=0),
            Parameter("min_event_subscribers", value=1), Parameter("shutdown_when_done", value=False)])
        counts = {topics.FORCE: 1, topics.EPISODE: 0}
        node.count_publishers = lambda name: counts.get(name, 0)
        node.count_subscribers = lambda name: counts.get(name, 0)
        assert not node._controller_present()  # a controller, but nobody watching the episodes yet
        counts[topics.EPISODE] = 1
        assert node._controller_present()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_the_simulator_refuses_a_parameter_it_does_not_declare_naming_it():
    """A typo (here in bring-up's ``--sim-param``) stops the node at start-up instead of being
    ignored, as the controller nodes do."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from herd_sim.sim_node import SimulatorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=232)
    try:
        with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['decision_timeout'\] for the simulator node"):
            SimulatorNode(context=ctx, parameter_overrides=[Parameter("scenario", value="open"),
                                                            Parameter("decision_timeout", value=15.0)])
        node = SimulatorNode(context=ctx, parameter_overrides=[Parameter("decision_timeout_s", value=15.0)])
        assert node.get_parameter("decision_timeout_s").value == 15.0
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
