"""The lockstep protocol (herd_sim.lockstep) as a specification: no rclpy, no wall time.

A fake clock stands in for ``time.monotonic``; each test drives the machine the way the
simulator node does (begin_episode, observe_controller, tick, state_published, answer).
"""

import math

import pytest

from herd_sim.lockstep import (IDLE, PUBLISH_STATE, TIMEOUT_RANGES, Advance, ControllerLost, Lockstep,
                               LockstepTimeouts, Phase, Resend)

T = LockstepTimeouts(decision_timeout_s=2.0, controller_loss_s=5.0, start_timeout_s=60.0, settle_s=0.5, resend_s=0.5)


class FakeClock:
    """Seconds that move only when the test says so (tests step by binary-exact amounts where a
    comparison is on the boundary)."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


@pytest.fixture
def clock():
    return FakeClock()


def started(clock, timeouts=T, stamp=1000):
    """A machine whose first episode's first state (``stamp``) is out, the controller present."""
    ls = Lockstep(timeouts, clock)
    assert ls.begin_episode() is IDLE
    ls.observe_controller(True)
    clock.advance(timeouts.settle_s)
    assert ls.tick() is PUBLISH_STATE
    ls.state_published(stamp)
    return ls


# -- start wait ---------------------------------------------------------------------------------
def test_a_new_run_waits_for_a_controller_before_its_first_state(clock):
    ls = Lockstep(T, clock)
    assert ls.begin_episode() is IDLE
    assert ls.phase is Phase.WAITING_FOR_CONTROLLER and ls.watching_for_controller
    for _ in range(50):
        clock.advance(1.0)
        ls.observe_controller(False)
        assert ls.tick() is IDLE
    assert ls.pending is None


def test_the_first_state_goes_out_settle_s_after_the_controller_appears(clock):
    ls = Lockstep(T, clock)
    ls.begin_episode()
    clock.advance(3.0)
    ls.observe_controller(True)
    assert ls.phase is Phase.SETTLING and not ls.watching_for_controller
    clock.advance(0.25)
    assert ls.tick() is IDLE
    clock.advance(0.25)  # settle_s elapsed (>=)
    assert ls.tick() is PUBLISH_STATE
    ls.state_published(7)
    assert ls.phase is Phase.AWAITING_ANSWER and ls.pending == 7


def test_with_zero_settle_the_first_state_goes_out_on_the_tick_that_sees_the_controller(clock):
    ls = Lockstep(LockstepTimeouts(settle_s=0.0), clock)
    ls.begin_episode()
    ls.observe_controller(True)
    assert ls.tick() is PUBLISH_STATE


def test_a_controller_that_vanishes_while_settling_does_not_restart_the_wait(clock):
    ls = Lockstep(T, clock)
    ls.begin_episode()
    ls.observe_controller(True)
    clock.advance(0.25)
    ls.observe_controller(False)  # presence is only sampled while waiting; ignored now
    clock.advance(0.25)
    assert ls.tick() is PUBLISH_STATE


def test_without_a_controller_the_first_state_goes_out_after_start_timeout_s(clock):
    ls = Lockstep(LockstepTimeouts(start_timeout_s=10.0), clock)
    ls.begin_episode()
    clock.advance(10.0)
    assert ls.tick() is IDLE  # strictly more than start_timeout_s
    clock.advance(0.01)
    assert ls.tick() is PUBLISH_STATE


def test_start_timeout_also_cuts_a_long_settle_short(clock):
    ls = Lockstep(LockstepTimeouts(start_timeout_s=1.0, settle_s=30.0), clock)
    ls.begin_episode()
    clock.advance(0.9)
    ls.observe_controller(True)
    clock.advance(0.2)
    assert ls.tick() is PUBLISH_STATE


def test_after_a_start_timeout_without_a_controller_decisions_are_held_then_the_controller_is_lost(clock):
    ls = Lockstep(LockstepTimeouts(start_timeout_s=0.0, decision_timeout_s=2.0, controller_loss_s=5.0), clock)
    ls.begin_episode()
    clock.advance(0.01)
    assert ls.tick() is PUBLISH_STATE
    ls.state_published(1)
    held = 0
    while True:
        clock.advance(0.01)
        action = ls.tick()
        if isinstance(action, Advance):
            assert action == Advance((0.0, 0.0), missed=True)
            held += 1
            ls.state_published(1 + held)
        elif isinstance(action, ControllerLost):
            break
    assert held == ls.missed == 2  # at ~2.0 s and ~4.0 s; lost after 5.0 s without any answer


# -- answers ------------------------------------------------------------------------------------
def test_the_answer_to_the_pending_state_advances_with_its_force(clock):
    ls = started(clock, stamp=1000)
    clock.advance(0.1)
    assert ls.answer(1000, (1.5, -2.0)) == Advance((1.5, -2.0), missed=False)
    assert ls.phase is Phase.STEPPING and ls.pending is None
    assert ls.tick() is IDLE  # nothing to do until the node reports the next state
    ls.state_published(1005)
    assert ls.phase is Phase.AWAITING_ANSWER and ls.pending == 1005
    assert (ls.missed, ls.resends, ls.refused) == (0, 0, 0)


def test_an_answer_with_an_old_or_future_stamp_is_refused_and_counted(clock):
    ls = started(clock, stamp=1000)
    assert ls.answer(995, (1.0, 1.0)) is None
    assert ls.answer(1005, (1.0, 1.0)) is None
    assert ls.refused == 2 and ls.pending == 1000 and ls.phase is Phase.AWAITING_ANSWER
    assert ls.answer(1000, (1.0, 1.0)) is not None


def test_only_the_first_answer_to_a_state_counts(clock):
    ls = started(clock, stamp=1000)
    assert ls.answer(1000, (1.0, 0.0)) is not None
    assert ls.answer(1000, (9.0, 9.0)) is None  # while the node steps
    ls.state_published(1005)
    assert ls.answer(1000, (9.0, 9.0)) is None  # a duplicate that arrives after the next state
    assert ls.refused == 2 and ls.pending == 1005


def test_answers_before_the_first_state_are_refused(clock):
    ls = Lockstep(T, clock)
    ls.begin_episode()
    assert ls.answer(0, (1.0, 1.0)) is None
    assert ls.refused == 1


def test_a_non_finite_answer_advances_but_is_not_held_as_the_command(clock):
    ls = started(clock, stamp=10)
    assert ls.answer(10, (3.0, 4.0)) == Advance((3.0, 4.0))
    ls.state_published(15)
    action = ls.answer(15, (math.nan, 1.0))
    assert action is not None and math.isnan(action.force[0])  # the episode rejects and counts it
    ls.state_published(20)
    clock.advance(2.01)
    assert ls.tick() == Advance((3.0, 4.0), missed=True)  # the last finite command is held


# -- re-sends -----------------------------------------------------------------------------------
def test_an_unanswered_state_is_resent_every_resend_s_with_the_same_stamp(clock):
    ls = started(clock, stamp=1000)
    times = []
    for k in range(1, 200):  # 10 ms ticks for 1.99 s, before the decision timeout
        clock.advance(0.01)
        action = ls.tick()
        if action != IDLE:
            assert action == Resend(1000)
            times.append(k)
    assert len(times) == 3 == ls.resends  # after > 0.5 s, > 1.0 s, > 1.5 s
    assert all(b - a in (50, 51) for a, b in zip(times, times[1:]))
    assert ls.pending == 1000


def test_a_new_state_restarts_the_resend_cadence(clock):
    ls = started(clock, stamp=1)
    clock.advance(0.4)
    ls.answer(1, (0.0, 0.0))
    ls.state_published(2)
    clock.advance(0.4)
    assert ls.tick() is IDLE  # 0.8 s since the first state but only 0.4 s since this one
    clock.advance(0.11)
    assert ls.tick() == Resend(2)


# -- decision timeout ---------------------------------------------------------------------------
def test_after_decision_timeout_s_the_last_command_is_held_and_counted_as_missed(clock):
    ls = started(clock, stamp=1)
    ls.answer(1, (2.0, -1.0))
    ls.state_published(2)
    clock.advance(2.0)
    assert ls.tick() == Resend(2)  # not yet: strictly more than decision_timeout_s
    clock.advance(0.01)
    assert ls.tick() == Advance((2.0, -1.0), missed=True)
    assert ls.missed == 1 and ls.pending is None
    assert ls.answer(2, (5.0, 5.0)) is None  # the late answer to the skipped state
    ls.state_published(3)
    assert ls.answer(3, (1.0, 1.0)) == Advance((1.0, 1.0))


def test_resends_do_not_postpone_the_decision_timeout(clock):
    ls = started(clock, stamp=1)
    for _ in range(3):
        clock.advance(0.6)
        assert ls.tick() == Resend(1)
    clock.advance(0.3)  # 2.1 s after the state first went out
    assert ls.tick() == Advance((0.0, 0.0), missed=True)


def test_the_command_held_at_an_episodes_start_is_zero(clock):
    ls = started(clock, stamp=1)
    ls.answer(1, (4.0, 4.0))
    assert ls.begin_episode() is PUBLISH_STATE  # that answer ended the episode; the next begins
    ls.state_published(10)
    clock.advance(2.01)
    assert ls.tick() == Advance((0.0, 0.0), missed=True)


# -- controller loss ----------------------------------------------------------------------------
def test_no_answer_for_controller_loss_s_ends_the_episode_as_controller_lost(clock):
    ls = started(clock, stamp=1)
    clock.advance(1.0)
    ls.answer(1, (1.0, 0.0))
    ls.state_published(2)
    lost = None
    for _ in range(600):
        clock.advance(0.01)
        action = ls.tick()
        if isinstance(action, Advance):
            ls.state_published(3 + ls.missed)
        elif isinstance(action, ControllerLost):
            lost = action
            break
    # held decisions are no answers: the loss counts from the last accepted answer
    assert lost is not None and lost.silent_s == pytest.approx(5.0, abs=0.011)
    assert ls.missed == 2
    assert ls.phase is Phase.WAITING_FOR_CONTROLLER and ls.pending is None


def test_after_a_controller_loss_the_next_episode_waits_for_a_controller_again(clock):
    ls = started(clock, stamp=1)
    clock.advance(5.01)
    assert isinstance(ls.tick(), ControllerLost)
    assert ls.begin_episode() is IDLE  # the next episode's first state waits
    assert (ls.missed, ls.resends, ls.refused) == (0, 0, 0)
    clock.advance(30.0)
    ls.observe_controller(False)
    assert ls.tick() is IDLE
    ls.observe_controller(True)
    clock.advance(0.5)
    assert ls.tick() is PUBLISH_STATE
    ls.state_published(50)
    clock.advance(4.9)  # the loss timer starts again with the first state
    assert not isinstance(ls.tick(), ControllerLost)


def test_the_start_timeout_after_a_loss_counts_from_the_loss(clock):
    ls = started(clock, LockstepTimeouts(start_timeout_s=3.0), stamp=1)
    clock.advance(5.01)
    assert isinstance(ls.tick(), ControllerLost)
    ls.begin_episode()
    clock.advance(2.9)
    assert ls.tick() is IDLE
    clock.advance(0.2)
    assert ls.tick() is PUBLISH_STATE


def test_an_answer_resets_the_loss_timer(clock):
    ls = Lockstep(LockstepTimeouts(decision_timeout_s=60.0, controller_loss_s=1.0), clock)
    ls.begin_episode()
    ls.observe_controller(True)
    clock.advance(0.5)
    ls.tick()
    for stamp in range(1, 10):
        ls.state_published(stamp)
        clock.advance(0.9)
        assert not isinstance(ls.tick(), ControllerLost)
        ls.answer(stamp, (0.0, 0.0))


# -- restart and finish -------------------------------------------------------------------------
def test_a_restart_publishes_a_fresh_first_state_and_zeroes_the_held_command(clock):
    ls = started(clock, stamp=1)
    ls.answer(1, (3.0, 3.0))
    ls.state_published(2)
    clock.advance(1.0)
    assert ls.restart() is PUBLISH_STATE
    ls.state_published(100)
    assert ls.answer(2, (1.0, 1.0)) is None  # the old episode's state is gone
    clock.advance(2.01)
    assert ls.tick() == Advance((0.0, 0.0), missed=True)


def test_a_restart_during_the_start_wait_leaves_the_first_state_to_the_wait(clock):
    ls = Lockstep(T, clock)
    ls.begin_episode()
    assert ls.restart() is IDLE
    assert ls.phase is Phase.WAITING_FOR_CONTROLLER


def test_after_finish_nothing_happens_and_answers_are_refused(clock):
    ls = started(clock, stamp=1)
    ls.finish()
    clock.advance(100.0)
    assert ls.tick() is IDLE
    assert ls.answer(1, (0.0, 0.0)) is None
    assert ls.phase is Phase.FINISHED
    with pytest.raises(RuntimeError):
        ls.begin_episode()


def test_publishing_a_state_unasked_is_a_programming_error(clock):
    ls = Lockstep(T, clock)
    with pytest.raises(RuntimeError, match="state_published"):
        ls.state_published(1)


def test_the_machine_reads_only_the_injected_clock(monkeypatch, clock):
    import time

    def no_wall_clock():
        raise AssertionError("wall clock read")

    for name in ("time", "monotonic", "perf_counter"):
        monkeypatch.setattr(time, name, no_wall_clock)
    ls = started(clock, stamp=1)
    clock.advance(0.6)
    assert ls.tick() == Resend(1)


# -- parameters ---------------------------------------------------------------------------------
def test_defaults_are_the_simulator_nodes_parameter_defaults():
    assert LockstepTimeouts() == LockstepTimeouts(decision_timeout_s=2.0, controller_loss_s=5.0,
                                                  start_timeout_s=60.0, settle_s=0.5, resend_s=0.5)


@pytest.mark.parametrize("name", sorted(TIMEOUT_RANGES))
def test_each_duration_accepts_its_range_ends(name):
    low, high = TIMEOUT_RANGES[name]
    assert getattr(LockstepTimeouts(**{name: low}), name) == low
    assert getattr(LockstepTimeouts(**{name: high}), name) == high


@pytest.mark.parametrize("name", sorted(TIMEOUT_RANGES))
@pytest.mark.parametrize("bad", ["below", "above", "nan"])
def test_a_duration_out_of_range_is_refused_naming_the_value_and_range(name, bad):
    low, high = TIMEOUT_RANGES[name]
    value = {"below": low - 0.001, "above": high * 2, "nan": math.nan}[bad]
    with pytest.raises(ValueError) as err:
        LockstepTimeouts(**{name: value})
    text = str(err.value)
    assert name in text and f"[{low}, {high}]" in text and str(value) in text


@pytest.mark.parametrize("value", ["1.0", None, True])
def test_a_duration_that_is_not_a_number_is_refused(value):
    with pytest.raises(ValueError, match="resend_s must be a number"):
        LockstepTimeouts(resend_s=value)


def test_integer_durations_are_stored_as_floats():
    t = LockstepTimeouts(controller_loss_s=5)
    assert t.controller_loss_s == 5.0 and isinstance(t.controller_loss_s, float)


def test_the_tick_period_is_a_tenth_of_the_shortest_timeout_within_10_to_50_ms():
    assert LockstepTimeouts().tick_period() == 0.05  # defaults: resend 0.5 s -> 50 ms
    assert LockstepTimeouts(decision_timeout_s=0.3).tick_period() == pytest.approx(0.03)
    assert LockstepTimeouts(resend_s=0.01).tick_period() == 0.01  # never below 10 ms
    assert LockstepTimeouts(resend_s=60.0, decision_timeout_s=60.0, controller_loss_s=600.0).tick_period() == 0.05
    # settle_s and start_timeout_s may be 0 and do not shorten it (the first state is at most one tick late)
    assert LockstepTimeouts(settle_s=0.0, start_timeout_s=0.0).tick_period() == 0.05


def test_a_timeout_checked_at_the_tick_period_fires_at_most_a_tick_late(clock):
    t = LockstepTimeouts(resend_s=0.2, decision_timeout_s=1.0)
    ls = started(clock, t)
    period, fired = t.tick_period(), None
    for k in range(1, 200):
        clock.advance(period)
        if isinstance(ls.tick(), Resend):
            fired = k * period
            break
    assert fired is not None and t.resend_s < fired <= t.resend_s + period + 1e-9
