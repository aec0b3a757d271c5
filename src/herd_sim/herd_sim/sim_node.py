"""``ros2 run herd_sim simulator``: the flock simulator as a ROS 2 node.

Publishes (relative names, default namespace /herd): ``sheep`` (PoseArray), ``sheep/state``
(PointCloud2 x, y, vx, vy), ``shepherd`` (PoseStamped), ``shepherd/odom`` (Odometry), ``map``
(OccupancyGrid, latched), ``goal`` (PointStamped, latched), ``markers`` (MarkerArray, latched),
``episode`` (DiagnosticStatus: per episode at start and end), and ``/clock``. Subscribes
``shepherd/force`` (WrenchStamped). Serves ``reset`` (std_srvs/Trigger: restart the episode).

Modes:
- ``lockstep``: publish state t, wait for the force whose stamp is t, advance ``frame_skip``
  steps, repeat. Deterministic for a seed. The first state of a run waits (up to
  ``start_timeout_s``) until a controller has subscribed and advertised ``shepherd/force`` (and
  ``min_subscribers`` state subscribers exist, e.g. 2 with a recorder, and ``min_event_subscribers``
  subscribers of ``episode``, e.g. a bring-up that watches the run), then ``settle_s``. An
  unanswered state is re-sent every ``resend_s`` with the same stamp (controllers answer a stamp
  once); after ``decision_timeout_s`` without an answer the last command is held for one decision
  (counted as a missed decision), and after ``controller_loss_s`` without any answer the episode
  ends as ``controller_lost`` (the next one waits for a controller again). An answer with
  another stamp than the pending state's (an older or future state's, a second answer) is
  refused; each episode's end status counts ``missed_decisions``, ``refused_answers`` and
  ``resent_states`` (an answer to the previous episode's final state is ignored). The protocol is the
  pure state machine :class:`herd_sim.lockstep.Lockstep` (its docstring is the spec); this node
  converts messages, checks the graph for a controller and carries out the machine's actions.
- ``realtime``: a decision every ``frame_skip * dt / realtime_factor`` s of wall time with the
  latest force (zero-order hold). The first state of the run waits for a controller and
  ``min_subscribers`` state subscribers like lockstep's (then ``settle_s``; at most
  ``start_timeout_s``: 0 starts at once), so that a controller and a recorder see the run from
  its first state. A decision slot the timer passes over (the node came more than one period
  late) is a deadline miss: counted per episode (``deadline_misses``, with ``max_lateness_ms``,
  the largest delay of a decision after its due time; :mod:`herd_sim.realtime`).
Every end status also carries the node's own counts of the episode, in both modes: ``decisions``
(steps of ``frame_skip`` carried out, held ones included), ``states_sent`` (state publications,
re-sends and the final state included: each puts one message on ``sheep``, ``sheep/state``,
``shepherd``, ``shepherd/odom`` and ``/clock``) and ``answers_received`` (``shepherd/force``
messages taken during the episode, refused and ignored ones included), so that a recording can
be checked against them (``herd_sim.soak``). Both statuses carry ``first_state_ns``, the stamp of
the episode's first state, which also stamps its ``map`` and ``goal``: a controller answers no
state stamped earlier once it knows of a later episode (``herd_sim.controller_shell``).
Runs ``episodes`` episodes (seeds seed, seed+1, ...) back to back and exits when done (unless
``shutdown_when_done`` is false).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
import rclpy.exceptions
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from herd_sim import messages as m
from herd_sim import topics as t
from herd_sim.lockstep import (TIMEOUT_RANGES, Advance, ControllerLost, Lockstep, LockstepTimeouts, PublishState,
                               Resend)
from herd_sim.params import BehaviorRandomization, load_config
from herd_sim.realtime import RealtimeSchedule
from herd_sim.ros_params import float_range, int_range, refuse_undeclared
from herd_sim.ros_stop import quiet_half_built_tasks
from herd_sim.scenarios import SCENARIOS
from herd_sim.sequence import EpisodeSequence


class SimulatorNode(Node):
    def __init__(self, **node_kwargs):
        """``node_kwargs``: passed to rclpy's Node (``context``, ``parameter_overrides``: tests)."""
        super().__init__("simulator", namespace="herd", **node_kwargs)
        ro = dict(read_only=True)
        self.declare_parameter("scenario", "filter-0", ParameterDescriptor(
            description=f"scene kind: {', '.join(SCENARIOS)}", read_only=True))
        self.declare_parameter("seed", 0, ParameterDescriptor(description="seed of the first episode", **ro))
        self.declare_parameter("episodes", 1, int_range("episodes to run back to back", 1, 1_000_000))
        self.declare_parameter("mode", "lockstep", ParameterDescriptor(description="lockstep | realtime", read_only=True))
        self.declare_parameter("realtime_factor", 1.0, float_range("realtime mode: sim seconds per wall second", 0.01, 100.0))
        self.declare_parameter("config", "", ParameterDescriptor(description="sim YAML ('' = defaults)", read_only=True))
        # Unset (0 / -1 / false) = the config's value: no node default silently overrides a YAML.
        self.declare_parameter("n_sheep", 0, int_range("sheep per episode (0 = config)", 0, 500))
        self.declare_parameter("max_steps", 0, int_range("episode time limit in steps (0 = config)", 0, 10_000_000))
        self.declare_parameter("fear", -1.0, float_range("fixed fear coefficient (-1 = config)", -1.0, 1000.0))
        self.declare_parameter("randomize_behavior", False, ParameterDescriptor(
            description="draw separation/alignment/cohesion per episode from the paper's ranges", read_only=True))
        self.declare_parameter("violations", False, ParameterDescriptor(
            description="true: end episodes on violations; false: as the config says", **ro))
        self.declare_parameter("gaps", -1, int_range("fences: layers with a gap (-1 = random)", -1, 4))
        self.declare_parameter("density", -1.0, float_range("random: obstacle density (-1 = random)", -1.0, 1.0))
        lockstep_defaults = LockstepTimeouts()  # defaults and ranges of the protocol's durations

        def duration(name: str, description: str) -> None:
            self.declare_parameter(name, getattr(lockstep_defaults, name),
                                   float_range(description, *TIMEOUT_RANGES[name]))

        duration("decision_timeout_s", "lockstep: hold the last command after")
        duration("controller_loss_s", "lockstep: end the episode after")
        duration("start_timeout_s", "wait this long for a controller")
        self.declare_parameter("min_subscribers", 1, int_range("lockstep: state subscribers to wait for (2 with a recorder)", 0, 100))
        self.declare_parameter("min_event_subscribers", 0, int_range(
            "subscribers of the episode events to wait for as well (a supervisor that watches the run)", 0, 100))
        duration("settle_s", "lockstep: pause after the controller appears")
        duration("resend_s", "lockstep: re-send an unanswered state after")
        self.declare_parameter("shutdown_when_done", True, ParameterDescriptor(description="exit after the last episode"))
        refuse_undeclared(self, "the simulator node")
        self.add_on_set_parameters_callback(self._on_set)

        p = {n: self.get_parameter(n).value for n in self._parameters}
        if p["mode"] not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {p['mode']!r}")
        cfg = load_config(p["config"] or None)
        if p["n_sheep"] > 0:
            cfg = cfg.replace(n_sheep=int(p["n_sheep"]))
        if p["max_steps"] > 0:
            cfg = cfg.replace(episode={"max_steps": int(p["max_steps"])})
        if p["violations"]:
            cfg = cfg.replace(episode={"violations": True})
        if p["fear"] >= 0:  # fixed: its randomization (if the config has one) is switched off
            cfg = cfg.replace(sheep={"fear": float(p["fear"])}, randomization={"fear": None})
        if p["randomize_behavior"]:
            cfg = cfg.replace(randomization=BehaviorRandomization.paper(fear_range=False))
        options = {}
        if p["scenario"].startswith("fences-") and p["scenario"] != "fences-4-fixed" and p["gaps"] >= 0:
            options["gaps"] = int(p["gaps"])
        if p["scenario"] == "random" and p["density"] >= 0:
            options["density"] = float(p["density"])
        self.cfg = cfg
        self.mode = p["mode"]
        self.timeouts = LockstepTimeouts(**{k: float(p[k]) for k in TIMEOUT_RANGES})
        self.min_subscribers = int(p["min_subscribers"])
        self.min_event_subscribers = int(p["min_event_subscribers"])
        self.shutdown_when_done = bool(p["shutdown_when_done"])
        self.sequence = EpisodeSequence(p["scenario"], int(p["seed"]), int(p["episodes"]), cfg, **options)

        # Publishers without rclpy's default QoS-event handlers (two per publisher, warning about
        # an incompatible subscription, which warns on its own side too): each is a waitable
        # that every wake-up of the executor walks, once per decision and per tick.
        quiet = dict(event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.pub_sheep = self.create_publisher(PoseArray, t.SHEEP, t.stream(), **quiet)
        self.pub_state = self.create_publisher(PointCloud2, t.SHEEP_STATE, t.stream(), **quiet)
        self.pub_shepherd = self.create_publisher(PoseStamped, t.SHEPHERD, t.stream(), **quiet)
        self.pub_odom = self.create_publisher(Odometry, t.SHEPHERD_ODOM, t.stream(), **quiet)
        self.pub_map = self.create_publisher(OccupancyGrid, t.MAP, t.latched(), **quiet)
        self.pub_goal = self.create_publisher(PointStamped, t.GOAL, t.latched(), **quiet)
        self.pub_markers = self.create_publisher(MarkerArray, t.MARKERS, t.latched(), **quiet)
        self.pub_episode = self.create_publisher(DiagnosticStatus, t.EPISODE, t.events(), **quiet)
        self.pub_clock = self.create_publisher(Clock, t.CLOCK, t.stream(), **quiet)
        self.create_subscription(WrenchStamped, t.FORCE, self._on_force, t.stream())
        self.create_service(Trigger, t.RESET_SERVICE, self._on_reset)

        self.command = np.zeros(2)  # realtime mode: the latest force (lockstep: the machine holds it)
        self.last_state_ns: int | None = None  # stamp of the last published state
        self.final_state_ns: int | None = None  # stamp of the last episode's final state (asks for no answer)
        self.episode_first_ns = 0  # stamp of the current episode's first state
        self.finished = False
        # The one wall-clock read of the lockstep protocol: the machine's clock.
        self.lockstep = Lockstep(self.timeouts, clock=time.monotonic) if self.mode == "lockstep" else None
        # Realtime: the decision slots (made once the start wait is over) and the wait itself;
        # _now is realtime mode's one wall-clock read (its deadlines).
        self._now = time.monotonic
        self.realtime_period_s = cfg.episode.frame_skip * cfg.world.dt / float(p["realtime_factor"])
        self.schedule: RealtimeSchedule | None = None
        self._rt_wait_since = time.monotonic()
        self._rt_present_since: float | None = None
        self._begin_episode()
        if self.mode == "lockstep":
            # Answers advance the episode in _on_force at once; the tick only checks timeouts
            # and the start wait (LockstepTimeouts.tick_period: a tenth of the shortest one).
            self.create_timer(self.timeouts.tick_period(), self._lockstep_tick)
        else:
            self._rt_wait_timer = self.create_timer(self.timeouts.tick_period(), self._realtime_wait_tick)

    # -- parameters --------------------------------------------------------------------
    def _on_set(self, params):
        for prm in params:
            if prm.name == "episodes" and int(prm.value) < 1:
                return SetParametersResult(successful=False, reason="episodes must be >= 1")
        return SetParametersResult(successful=True)

    # -- publishing --------------------------------------------------------------------
    def _stamp(self):
        return m.sim_time(self.sequence.global_step, self.cfg.world.dt)

    def _begin_episode(self) -> None:
        if not self.sequence.start_next():
            self._finish()
            return
        stamp = self._stamp()
        world = self.sequence.world
        self.pub_map.publish(m.occupancy_grid(world, stamp))
        self.pub_goal.publish(m.point_stamped(world.goal, stamp))
        self.pub_markers.publish(m.world_markers(world, stamp))
        self._counts = {"decisions": 0, "states_sent": 0, "answers_received": 0}
        if self.schedule is not None:
            self.schedule.begin_episode()
        self.episode_first_ns = m.time_ns(stamp)  # the stamp of the episode's first state
        self.pub_episode.publish(m.episode_status(self.sequence.summary_values(
            missed_decisions=0, refused_answers=0, resent_states=0, **self._counts,
            deadline_misses=0, max_lateness_ms="0.000", first_state_ns=self.episode_first_ns)))
        self.command = np.zeros(2)
        # Wall-clock decision rate of the episode (its log line): first decision, decisions, last
        # one; from the first to the last, as a bag's first to last shepherd/force.
        self._wall: list = [0.0, 0, 0.0]
        action = self.lockstep.begin_episode() if self.lockstep is not None else None
        self.get_logger().info(f"episode {self.sequence.index + 1}/{self.sequence.episodes}: "
                               f"{self.sequence.kind} seed {self.sequence.seed + self.sequence.index}")
        self._carry_out(action)

    def _publish_state(self) -> int:
        """Publish the current state (every state topic and /clock); returns its stamp in ns."""
        s = self.sequence.sim.state
        stamp = self._stamp()
        # A controller's inputs (sheep/state + shepherd/odom) go out first and back to back, so
        # that it wakes once for both and starts while the poses for viewers are built.
        state = m.sheep_state_cloud(s.sheep_pos[0], s.sheep_vel[0], stamp)
        odom = m.shepherd_odometry(s.shepherd_pos[0], s.shepherd_vel[0], stamp)
        self.pub_clock.publish(Clock(clock=stamp))
        self.pub_state.publish(state)
        self.pub_odom.publish(odom)
        self.pub_sheep.publish(m.sheep_pose_array(s.sheep_pos[0], s.sheep_vel[0], stamp))
        self.pub_shepherd.publish(m.shepherd_pose(s.shepherd_pos[0], s.shepherd_vel[0], stamp))
        self.last_state_ns = m.time_ns(stamp)
        self._counts["states_sent"] += 1
        return self.last_state_ns

    def _send_state(self) -> None:
        """Lockstep: publish a new state that awaits its answer."""
        self.lockstep.state_published(self._publish_state())

    def _end_episode(self) -> None:
        # The final state closes the episode's trajectory (its metrics include it), so a bag of
        # the run yields the summary's numbers; it asks for no answer (and is not re-sent).
        if m.time_ns(self._stamp()) != self.last_state_ns:
            self._publish_state()
        # A controller answers the final state like any other (it cannot know that it asks for
        # none); that answer arrives in the next episode and is ignored there, not counted.
        self.final_state_ns = self.last_state_ns
        ls = self.lockstep
        values = self.sequence.summary_values(**self._lockstep_counts(), **self._counts, **self._deadline_counts(),
                                              first_state_ns=self.episode_first_ns)
        level = 0 if values["status"] == "success" else 1
        self.pub_episode.publish(m.episode_status(values, level=level))
        first, decisions, last = self._wall
        rate = (f", {decisions} decisions, {decisions - 1} in {last - first:.3f} s wall after the first "
                f"({(decisions - 1) / (last - first):.1f}/s)" if decisions > 1 and last > first else "")
        self.get_logger().info(f"episode {self.sequence.index + 1} ended: {values['status']} after "
                               f"{values['steps']} steps, shepherd path {float(values['shepherd_path_m']):.1f} m{rate}")
        if ls is not None and (ls.missed or ls.refused):
            self.get_logger().warn(f"episode {self.sequence.index + 1} lockstep: {ls.missed} missed decisions, "
                                   f"{ls.refused} refused answers, {ls.resends} re-sent states")
        if self.schedule is not None and self.schedule.misses:
            self.get_logger().warn(f"episode {self.sequence.index + 1} realtime: {self.schedule.misses} deadline "
                                   f"misses (decision slots of {self.realtime_period_s * 1e3:.1f} ms passed over)")
        self._begin_episode()

    def _lockstep_counts(self) -> dict:
        """The episode's lockstep counters for its summary (zeros in realtime mode)."""
        ls = self.lockstep
        if ls is None:
            return {"missed_decisions": 0, "refused_answers": 0, "resent_states": 0}
        return {"missed_decisions": ls.missed, "refused_answers": ls.refused, "resent_states": ls.resends}

    def _deadline_counts(self) -> dict:
        """The episode's realtime deadline counts for its summary (zeros in lockstep mode)."""
        sc = self.schedule
        if sc is None:
            return {"deadline_misses": 0, "max_lateness_ms": "0.000"}
        return {"deadline_misses": sc.misses, "max_lateness_ms": f"{sc.max_lateness_s * 1e3:.3f}"}

    def _finish(self) -> None:
        self.finished = True
        if self.lockstep is not None:
            self.lockstep.finish()
        ok = sum(r.success for r in self.sequence.results)
        self.pub_episode.publish(m.episode_status(
            {"status": "finished", "episodes": len(self.sequence.results), "successes": ok}, message="finished"))
        self.get_logger().info(f"all {len(self.sequence.results)} episodes done, {ok} successes")
        if self.shutdown_when_done:
            self.create_timer(0.5, lambda: rclpy.try_shutdown())  # let the last messages go out

    # -- stepping ----------------------------------------------------------------------
    def _advance(self, force) -> None:
        now = time.monotonic()
        self._counts["decisions"] += 1
        if not self._wall[1]:
            self._wall[0] = now
        self._wall[1] += 1
        self._wall[2] = now
        if self.sequence.apply(force):
            self._end_episode()
        elif self.lockstep is not None:
            self._send_state()

    def _carry_out(self, action) -> None:
        """Do what the lockstep machine asks (``None``/``Idle``: nothing)."""
        if isinstance(action, PublishState):
            self._send_state()
        elif isinstance(action, Resend):
            self._publish_state()  # same stamp: controllers answer it once, idempotently
        elif isinstance(action, Advance):
            self._advance(action.force)  # an answer, or the last command held (action.missed)
        elif isinstance(action, ControllerLost):
            self.get_logger().warn(f"controller lost: no answer for {self.timeouts.controller_loss_s} s")
            self.sequence.abort("controller_lost")
            self._end_episode()  # the machine waits for a controller before the next first state

    def _on_force(self, msg: WrenchStamped) -> None:
        force = np.array([msg.wrench.force.x, msg.wrench.force.y])
        if self.finished:
            return
        self._counts["answers_received"] += 1
        stamp = m.time_ns(msg.header.stamp)
        if self.lockstep is None:
            # Realtime: the latest answer is held; non-finite values are rejected and counted by
            # the episode. An answer to a state of an earlier episode (its final state, answered
            # after the next one began) never drives this one.
            if stamp >= self.episode_first_ns:
                self.command = force
            return
        if stamp == self.final_state_ns:
            return  # the answer to an episode's final state: expected, never a decision
        # A wrong stamp (an older state's, a re-send's second answer) is refused by the machine.
        self._carry_out(self.lockstep.answer(stamp, force))

    def _controller_present(self) -> bool:
        subscribers = max(self.count_subscribers(t.SHEEP_STATE), self.count_subscribers(t.SHEEP))
        return (self.count_publishers(t.FORCE) > 0 and subscribers >= self.min_subscribers
                and self.count_subscribers(t.EPISODE) >= self.min_event_subscribers)

    def _lockstep_tick(self) -> None:
        if self.finished:
            return
        # Discovery is asymmetric: a matched subscriber may not take data at once, so the
        # machine sends the first state settle_s after the controller appeared (and re-sends it).
        if self.lockstep.watching_for_controller:
            self.lockstep.observe_controller(self._controller_present())
        self._carry_out(self.lockstep.tick())

    def _realtime_wait_tick(self) -> None:
        """Realtime: the start wait (as lockstep's): the first state goes out ``settle_s`` after a
        controller and ``min_subscribers`` state subscribers are there, or after ``start_timeout_s``;
        then the decision timer starts."""
        if self._rt_wait_timer is None or self.finished:
            return
        now = self._now()
        if self._rt_present_since is None and self._controller_present():
            self._rt_present_since = now
        settled = self._rt_present_since is not None and now - self._rt_present_since >= self.timeouts.settle_s
        if not (settled or now - self._rt_wait_since > self.timeouts.start_timeout_s):
            return
        self._rt_wait_timer.cancel()
        self.destroy_timer(self._rt_wait_timer)
        self._rt_wait_timer = None
        self._publish_state()
        self.create_timer(self.realtime_period_s, self._realtime_tick)
        # A ROS timer's first call is one period after its creation.
        self.schedule = RealtimeSchedule(self.realtime_period_s, self._now() + self.realtime_period_s)

    def _realtime_tick(self) -> None:
        if not self.finished:
            self.schedule.decision(self._now())
            self._advance(self.command)
            if not self.finished:
                self._publish_state()

    def _on_reset(self, request, response):
        if self.finished:
            response.success = False
            response.message = "all episodes are done"
            return response
        self.sequence.restart()
        self.command = np.zeros(2)
        response.success = True
        response.message = f"restarted episode {self.sequence.index + 1}"
        if self.lockstep is not None:
            self._carry_out(self.lockstep.restart())
        return response


def main(args=None):
    quiet_half_built_tasks()
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = SimulatorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, rclpy.exceptions.InvalidParameterValueException) as err:
        # A bad parameter (or scenario option): refuse to start, with the reason.
        print(f"simulator: error: {err}", file=sys.stderr)
        code = 2
    except Exception:
        # SIGINT shuts the context down from rclpy's signal handler; when that lands while spin
        # takes a message or builds its wait set, rclpy raises (RuntimeError from take_message,
        # RCLError "context not valid") instead of ExternalShutdownException (seen in
        # tests/test_faults.py in CI): a requested stop too. The controller node does the same.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
