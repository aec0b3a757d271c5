"""The simulator's lockstep protocol as a pure state machine (no rclpy, no wall clock of its own).

This module is the protocol's specification; ``herd_sim.sim_node`` only carries it out (it
converts messages, checks the ROS graph for a controller, publishes what the machine asks for
and feeds it ``time.monotonic`` as its clock).

Protocol
--------
The simulator publishes the state of global step t (every state topic stamped t, ``/clock`` = t)
and waits for a ``shepherd/force`` stamped t; the answer advances the episode by one decision
and the next state (a fresh stamp) goes out. Times below are read from the injected clock.

1. Start wait (``WAITING_FOR_CONTROLLER``). The first state of a run, and the first state after
   a controller loss, waits until a controller is present (the node's graph check: a
   ``shepherd/force`` publisher and ``min_subscribers`` state subscribers). Seeing one moves to
   ``SETTLING``: discovery is asymmetric (a matched subscriber may not take data at once), so
   the first state goes out ``settle_s`` after the controller appeared (elapsed >= settle_s).
   Whether or not a controller came, the first state goes out once the wait has lasted more
   than ``start_timeout_s``. Presence is sampled only while waiting; a controller that
   disappears while settling does not restart the wait.
2. Awaiting the answer (``AWAITING_ANSWER``), with the state stamped s pending:

   - an answer stamped s is accepted (the first one only): the machine hands out
     ``Advance(force, missed=False)`` and remembers the force as the command to hold when it is
     finite in both components (a non-finite force is still handed out: the episode rejects
     and counts it). Any other stamp (an older state's, a future one, a second answer to s)
     and any answer while no state is pending is refused and counted (``refused``);
   - no answer ``resend_s`` after the last (re-)send (elapsed > resend_s): ``Resend(s)``, the
     same state with the same stamp (controllers answer a stamp once, so a re-send is
     idempotent), counted (``resends``);
   - no answer ``decision_timeout_s`` after the state first went out (elapsed >
     decision_timeout_s): ``Advance(last command, missed=True)``, the last accepted finite
     force (zero at an episode's start and after a restart) is held for one decision, counted
     (``missed``);
   - no accepted answer for more than ``controller_loss_s`` (counted from the last accepted
     answer, or from the episode's first state; held decisions do not count as answers):
     ``ControllerLost``; the node ends the episode as ``controller_lost`` and the machine is back
     in the start wait, so the next episode's first state waits for a controller again.

   One check per tick, in this order: loss, decision timeout, re-send.
3. ``STEPPING``: an ``Advance`` (or a ``PublishState``) was handed out; the node steps the
   episode and reports the next state with :meth:`Lockstep.state_published`, or ends the
   episode and calls :meth:`Lockstep.begin_episode` (or :meth:`Lockstep.finish`).
4. ``FINISHED``: all episodes are done; every answer is refused, ticks do nothing.

Counters (``missed``, ``resends``, ``refused``) are per episode: :meth:`Lockstep.begin_episode`
zeroes them (a ``reset`` restart keeps them). The node reports them in the episode's summary
as ``missed_decisions``, ``resent_states`` and ``refused_answers``; it never hands the machine an
answer to the previous episode's final state (which asks for none, though a controller answers
it like any state), so those are not counted.

Node duties, in short: call :meth:`begin_episode` when an episode starts, :meth:`state_published`
after publishing each new state that asks for an answer (not for a re-send, not for an episode's
final state), :meth:`answer` for each force message, :meth:`observe_controller` while
:attr:`watching_for_controller`, and :meth:`tick` periodically (the node: every
:meth:`LockstepTimeouts.tick_period`), carrying out each returned action at once.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

TIMEOUT_RANGES: dict[str, tuple[float, float]] = {
    "decision_timeout_s": (0.01, 60.0),
    "controller_loss_s": (0.05, 600.0),
    "start_timeout_s": (0.0, 3600.0),
    "settle_s": (0.0, 60.0),
    "resend_s": (0.01, 60.0),
}
"""Accepted range (inclusive, seconds) of each :class:`LockstepTimeouts` field (the node's ROS
parameters of the same names declare the same ranges)."""


@dataclass(frozen=True)
class LockstepTimeouts:
    """The protocol's durations in seconds (defaults = the simulator node's parameter defaults)."""

    decision_timeout_s: float = 2.0  # hold the last command after this long without an answer
    controller_loss_s: float = 5.0   # end the episode as controller_lost after this long
    start_timeout_s: float = 60.0    # send the first state after this long even without a controller
    settle_s: float = 0.5            # pause between seeing the controller and the first state
    resend_s: float = 0.5            # re-send an unanswered state this often

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            low, high = TIMEOUT_RANGES[f.name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{f.name} must be a number of seconds in [{low}, {high}], got {value!r}")
            if not low <= value <= high:  # also refuses NaN
                raise ValueError(f"{f.name} must be in [{low}, {high}] s, got {value}")
            object.__setattr__(self, f.name, float(value))

    def tick_period(self) -> float:
        """How often a node should call :meth:`Lockstep.tick`, in seconds: a tenth of the
        shortest of ``resend_s``, ``decision_timeout_s`` and ``controller_loss_s``, within
        [0.01, 0.05] s, so no timeout fires more than 10 % (and 50 ms) late (defaults: 0.05 s).
        Answers need no tick: :meth:`Lockstep.answer` hands out the ``Advance`` at once."""
        shortest = min(self.resend_s, self.decision_timeout_s, self.controller_loss_s)
        return min(0.05, max(0.01, shortest / 10.0))


class Phase(enum.Enum):
    WAITING_FOR_CONTROLLER = "waiting_for_controller"  # start wait: no controller seen yet
    SETTLING = "settling"                              # controller seen; first state after settle_s
    AWAITING_ANSWER = "awaiting_answer"                # a state is out; waiting for its force
    STEPPING = "stepping"                              # the node is stepping / publishing the next state
    FINISHED = "finished"                              # all episodes done


# -- actions: what the node carries out ---------------------------------------------------------
@dataclass(frozen=True)
class Idle:
    """Nothing to do."""


@dataclass(frozen=True)
class PublishState:
    """Publish the current state (a fresh stamp) and report it with ``state_published``."""


@dataclass(frozen=True)
class Resend:
    """Publish the pending state again, with its stamp ``stamp`` (do not report it)."""

    stamp: int


@dataclass(frozen=True)
class Advance:
    """Step the episode one decision with ``force``; ``missed``: a held command, not an answer."""

    force: tuple[float, float]
    missed: bool = False


@dataclass(frozen=True)
class ControllerLost:
    """End the episode as ``controller_lost`` (no answer for ``silent_s`` s); then ``begin_episode``."""

    silent_s: float


IDLE = Idle()
PUBLISH_STATE = PublishState()
Action = Idle | PublishState | Resend | Advance | ControllerLost
ZERO = (0.0, 0.0)


class Lockstep:
    """The lockstep protocol of one simulator run (see the module docstring).

    ``clock`` returns seconds (monotonic); the machine reads it once per call and never reads
    any other time. Stamps are integers (the node uses the state's stamp in nanoseconds).
    """

    def __init__(self, timeouts: LockstepTimeouts, clock: Callable[[], float]):
        self.timeouts = timeouts
        self._clock = clock
        now = clock()
        self.phase = Phase.WAITING_FOR_CONTROLLER
        self.pending: int | None = None  # stamp of the state awaiting its answer
        self.command: tuple[float, float] = ZERO  # the force a missed decision holds
        self._wait_started = now    # start wait began (start_timeout_s)
        self._present_since = 0.0   # controller seen (settle_s), valid while SETTLING
        self._sent_at = now         # pending state first went out (decision_timeout_s)
        self._resent_at = now       # pending state last went out (resend_s)
        self._answered_at = now     # last accepted answer / episode's first state (controller_loss_s)
        self.missed = self.resends = self.refused = 0

    # -- queries -------------------------------------------------------------------------
    @property
    def watching_for_controller(self) -> bool:
        """True while the node should report controller presence (``observe_controller``)."""
        return self.phase is Phase.WAITING_FOR_CONTROLLER

    # -- inputs --------------------------------------------------------------------------
    def begin_episode(self) -> Action:
        """An episode starts: zero the counters and the held command; ``PUBLISH_STATE`` for its
        first state, or ``IDLE`` while the start wait runs (the wait then sends it)."""
        self._require_not_finished("begin_episode")
        self.missed = self.resends = self.refused = 0
        self.command = ZERO
        self._answered_at = self._clock()
        if self.phase in (Phase.WAITING_FOR_CONTROLLER, Phase.SETTLING):
            return IDLE
        self.pending = None
        self.phase = Phase.STEPPING
        return PUBLISH_STATE

    def restart(self) -> Action:
        """The episode restarts from its initial state (the node's ``reset`` service): zero the
        held command; ``PUBLISH_STATE`` unless the start wait runs (its first state comes then).
        The counters and the controller-loss timer carry on."""
        self._require_not_finished("restart")
        self.command = ZERO
        if self.phase in (Phase.WAITING_FOR_CONTROLLER, Phase.SETTLING):
            return IDLE
        self.pending = None
        self.phase = Phase.STEPPING
        return PUBLISH_STATE

    def observe_controller(self, present: bool) -> None:
        """The node's graph check while waiting: a controller is (not) there."""
        if self.phase is Phase.WAITING_FOR_CONTROLLER and present:
            self.phase = Phase.SETTLING
            self._present_since = self._clock()

    def state_published(self, stamp: int) -> None:
        """A new state stamped ``stamp`` went out and awaits its answer."""
        if self.phase is not Phase.STEPPING:
            raise RuntimeError(f"state_published in phase {self.phase.name}: publish only when told to "
                               "(PublishState, or after an Advance)")
        now = self._clock()
        self.pending = int(stamp)
        self._sent_at = self._resent_at = now
        self.phase = Phase.AWAITING_ANSWER

    def answer(self, stamp: int, force: Sequence[float]) -> Advance | None:
        """A force stamped ``stamp`` arrived: the ``Advance`` to carry out when accepted (the first
        answer to the pending state), else ``None`` (refused and counted)."""
        if self.phase is not Phase.AWAITING_ANSWER or int(stamp) != self.pending:
            self.refused += 1
            return None
        fx, fy = (float(v) for v in force)
        self._answered_at = self._clock()
        if math.isfinite(fx) and math.isfinite(fy):
            self.command = (fx, fy)
        self.pending = None
        self.phase = Phase.STEPPING
        return Advance((fx, fy), missed=False)

    def finish(self) -> None:
        """All episodes are done."""
        self.phase = Phase.FINISHED
        self.pending = None

    def tick(self) -> Action:
        """The periodic check: what the passing of time asks the node to do now."""
        now = self._clock()
        t = self.timeouts
        if self.phase in (Phase.WAITING_FOR_CONTROLLER, Phase.SETTLING):
            settled = self.phase is Phase.SETTLING and now - self._present_since >= t.settle_s
            if settled or now - self._wait_started > t.start_timeout_s:
                self.phase = Phase.STEPPING
                self._answered_at = now
                return PUBLISH_STATE
            return IDLE
        if self.phase is not Phase.AWAITING_ANSWER:
            return IDLE
        if now - self._answered_at > t.controller_loss_s:
            silent = now - self._answered_at
            self.pending = None
            self.phase = Phase.WAITING_FOR_CONTROLLER
            self._wait_started = now
            return ControllerLost(silent_s=silent)
        if now - self._sent_at > t.decision_timeout_s:
            self.missed += 1
            self.pending = None
            self.phase = Phase.STEPPING
            return Advance(self.command, missed=True)
        if now - self._resent_at > t.resend_s:
            self._resent_at = now
            self.resends += 1
            return Resend(self.pending)
        return IDLE

    def _require_not_finished(self, what: str) -> None:
        if self.phase is Phase.FINISHED:
            raise RuntimeError(f"{what} after finish()")
