"""``play``: republish an MCAP bag in (bag) time, with the recorded QoS.

Usage::

    play BAG [--rate 2.0] [--topics /herd/sheep /herd/map] [--start-offset 5.0] [--loop]
             [--clock auto|generate|off] [--wait-for-subscribers 1] [--start-paused]
             [--ack-timeout 5.0] [--linger 2.0]
             [--ros-args -p name:=value ...]

Each topic gets a publisher with the QoS its recorded publishers offered
(:func:`herd_sim.bag.qos.playback_qos`): a latched (transient-local) topic stays latched, so a
subscriber that joins late still gets the map and the goal.  Messages are published as the
stored CDR bytes (no decode) at ``log_time`` spacing divided by ``rate``.

Clock (``clock``): ``auto`` (default) replays the recorded ``/clock`` if the bag has one, else
publishes ``rosgraph_msgs/Clock`` on ``/clock`` from the messages' log times (every
``1/clock_rate`` s of bag time and right before each message), so ``use_sim_time`` nodes follow
the bag; ``generate`` always generates it (and drops a recorded ``/clock``); ``off`` publishes no
clock.

``start_offset`` skips the first seconds of the bag, but the last message before the offset on
each latched topic is still published first.  ``loop`` repeats until stopped.
``wait_for_subscribers`` N > 0 waits (up to ``wait_timeout`` s) until every publisher has N
subscribers before starting.  When done the player waits (up to ``ack_timeout`` s) until
reliable subscribers have acknowledged everything, lingers ``linger`` seconds (latched data
stays available) and exits 0.  A missing or damaged bag or an unknown topic exits with status
1 at start.

``start_paused`` holds playback until ``~/resume`` is called (std_srvs/Trigger;
``~/pause`` holds it again), e.g. until every subscriber has matched.

Parameters (read-only; the flags set them too): ``bag``, ``rate``, ``topics``,
``start_offset``, ``loop``, ``clock``, ``clock_rate``, ``wait_for_subscribers``,
``wait_timeout``, ``ack_timeout``, ``linger``, ``start_paused``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
import rclpy.exceptions
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from std_srvs.srv import Trigger

from herd_sim import topics as T
from herd_sim.ros_params import float_range, int_range

from .errors import BagError
from .qos import playback_qos, to_rclpy
from .reader import ChannelInfo, iter_raw, message_class, open_bag

CLOCK_MODES = ("auto", "generate", "off")
CLOCK_TOPIC = T.CLOCK


@dataclass(frozen=True)
class PlayerConfig:
    """The player's parameters, validated."""

    bag: Path
    rate: float
    topics: tuple[str, ...]
    start_offset: float
    loop: bool
    clock: str
    clock_rate: float
    wait_for_subscribers: int
    wait_timeout: float
    ack_timeout: float
    linger: float
    start_paused: bool

    def __post_init__(self) -> None:
        if not str(self.bag):
            raise ValueError("parameter 'bag' is required: the .mcap file to play")
        if self.clock not in CLOCK_MODES:
            raise ValueError(f"clock {self.clock!r} is not one of {list(CLOCK_MODES)}")
        if not self.rate > 0:
            raise ValueError(f"rate {self.rate} must be > 0")


@dataclass
class PlayStats:
    """What one run of the player published."""

    messages: int = 0
    clock_messages: int = 0
    passes: int = 0
    unacked_topics: tuple[str, ...] = ()


class Player(Node):
    """Publishes a bag's messages from a background thread; ``finished`` completes at the end.

    The playback thread starts when the node is constructed; ``finished`` (an rclpy Future)
    gets a :class:`PlayStats` when playback ends (or the exception that stopped it).
    """

    def __init__(self, **kwargs):
        super().__init__("play", **kwargs)
        ro = dict(read_only=True)
        self.declare_parameter("bag", "", ParameterDescriptor(
            description=".mcap file to play (required)", **ro))
        self.declare_parameter("rate", 1.0, float_range("playback speed factor", 0.01, 1000.0, read_only=True))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description="only these topics (empty: all)", **ro))
        self.declare_parameter("start_offset", 0.0,
            float_range("seconds of the bag to skip at the start", 0.0, 1e9, read_only=True))
        self.declare_parameter("loop", False, ParameterDescriptor(
            description="replay again from the start when the end is reached", **ro))
        self.declare_parameter("clock", "auto", ParameterDescriptor(
            description="/clock: " + " | ".join(CLOCK_MODES), **ro))
        self.declare_parameter("clock_rate", 100.0,
            float_range("Hz of the generated /clock (bag time)", 1.0, 10000.0, read_only=True))
        self.declare_parameter("wait_for_subscribers", 0,
            int_range("before starting, wait until every publisher has this many subscribers", 0, 1000, read_only=True))
        self.declare_parameter("wait_timeout", 10.0,
            float_range("seconds to wait for subscribers (then play anyway)", 0.0, 3600.0, read_only=True))
        self.declare_parameter("ack_timeout", 5.0,
            float_range("seconds to wait at the end for reliable subscribers' acks (0: none)", 0.0, 3600.0, read_only=True))
        self.declare_parameter("start_paused", False, ParameterDescriptor(
            description="wait for a call to ~/resume (std_srvs/Trigger) before playing", **ro))
        self.declare_parameter("linger", 0.0,
            float_range("seconds to keep publishers (latched data) alive after the end", 0.0, 1e6, read_only=True))
        g = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            topics = tuple(g("topics") or ())
        except rclpy.exceptions.ParameterUninitializedException:
            topics = ()  # declared by type only: no topics given
        self.config = PlayerConfig(
            bag=Path(str(g("bag") or "")), rate=float(g("rate")), topics=topics,
            start_offset=float(g("start_offset")), loop=bool(g("loop")), clock=str(g("clock")),
            clock_rate=float(g("clock_rate")), wait_for_subscribers=int(g("wait_for_subscribers")),
            wait_timeout=float(g("wait_timeout")), ack_timeout=float(g("ack_timeout")),
            linger=float(g("linger")), start_paused=bool(g("start_paused")))

        self.index = open_bag(self.config.bag)  # errors (missing, truncated...) at start
        by_topic = self.index.topics
        unknown = [t for t in self.config.topics if t not in by_topic]
        if unknown:
            raise ValueError(f"topics {unknown} are not in bag {str(self.index.path)!r}; it has "
                             f"{sorted(by_topic)}")
        selected = set(self.config.topics or by_topic)
        has_clock = CLOCK_TOPIC in by_topic
        if self.config.clock == "auto" and has_clock:
            selected.add(CLOCK_TOPIC)
            self.generate_clock = False
        else:
            selected.discard(CLOCK_TOPIC)
            self.generate_clock = self.config.clock != "off"
        self._channels: dict[str, ChannelInfo] = {t: by_topic[t] for t in sorted(selected)}
        self._publishers_by_topic = {}
        self._latched = set()
        for topic, info in self._channels.items():
            qos = playback_qos(list(info.offered_qos))
            try:
                cls = message_class(info.type)
            except (ImportError, AttributeError, ValueError):
                raise BagError(f"bag {str(self.index.path)!r}: topic {topic} has type "
                               f"{info.type!r}, which is not installed") from None
            self._publishers_by_topic[topic] = self.create_publisher(cls, topic, to_rclpy(qos))
            if qos.latched:
                self._latched.add(topic)
        self._clock_pub = None
        if self.generate_clock:
            from rosgraph_msgs.msg import Clock

            self._clock_cls = Clock
            self._clock_pub = self.create_publisher(
                Clock, CLOCK_TOPIC, T.stream())
        self.stats = PlayStats()
        self.finished = Future()
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._wakeup = threading.Event()
        if self.config.start_paused:
            self._paused.set()
        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self._thread = threading.Thread(target=self._run, name="bag-player", daemon=True)
        self.get_logger().info(
            f"playing {self.index.path} ({len(self._channels)} topics, rate {self.config.rate}"
            f"{', loop' if self.config.loop else ''}"
            f"{', generating /clock' if self.generate_clock else ''})")
        self._thread.start()

    # -- playback thread ----------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            while not self._stop.is_set():
                self._play_once()
                if self._stop.is_set():
                    break
                self.stats.passes += 1
                if not self.config.loop or self.index.message_count == 0:
                    break
            self._drain()
        except Exception as err:  # reported through the future; main() prints it
            if not self._stop.is_set():
                self.finished.set_exception(err)
                return
        if not self.finished.done():
            self.finished.set_result(self.stats)

    def _wait_for_subscribers(self) -> None:
        need = self.config.wait_for_subscribers
        if need <= 0:
            return
        deadline = time.monotonic() + self.config.wait_timeout
        while not self._stop.is_set():
            short = [t for t, p in self._publishers_by_topic.items()
                     if p.get_subscription_count() < need]
            if not short:
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(f"playing although {short} have fewer than {need} "
                                          "subscribers")
                return
            self._stop.wait(0.01)

    def _publish_clock(self, bag_time_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_time_ns), 1_000_000_000)
        self._clock_pub.publish(msg)
        self.stats.clock_messages += 1

    def _play_once(self) -> None:
        start_ns = self.index.start_ns + int(self.config.start_offset * 1e9)
        rate = self.config.rate
        clock_period_ns = int(1e9 / self.config.clock_rate)
        pending_latched: dict[str, bytes] = {}
        wall0 = None
        last_clock = None
        for raw in iter_raw(self.index.path, sorted(self._channels)):
            if self._stop.is_set():
                return
            if raw.log_time_ns < start_ns:
                if raw.topic in self._latched:
                    pending_latched[raw.topic] = raw.data
                continue
            if wall0 is None:
                self._hold()
                if self._stop.is_set():
                    return
                wall0 = time.monotonic()
                if self._clock_pub is not None:
                    self._publish_clock(start_ns)
                    last_clock = start_ns
                for topic, data in pending_latched.items():
                    self._publishers_by_topic[topic].publish(data)
                    self.stats.messages += 1
            # Sleep until the message is due, ticking the generated clock on the way.
            while True:
                wall0 += self._hold()  # a pause shifts the whole schedule
                if self._stop.is_set():
                    return
                now = time.monotonic()
                due = wall0 + (raw.log_time_ns - start_ns) / rate / 1e9
                if due <= now:
                    break
                wait = due - now
                if self._clock_pub is not None:
                    bag_now = start_ns + int((now - wall0) * rate * 1e9)
                    next_tick = last_clock + clock_period_ns
                    if bag_now >= next_tick:
                        self._publish_clock(bag_now)
                        last_clock = bag_now
                        continue
                    wait = min(wait, (next_tick - bag_now) / rate / 1e9)
                self._wakeup.wait(wait)  # cut short by pause() and stop()
                self._wakeup.clear()
            if self._clock_pub is not None and raw.log_time_ns != last_clock:
                self._publish_clock(raw.log_time_ns)
                last_clock = raw.log_time_ns
            self._publishers_by_topic[raw.topic].publish(raw.data)
            self.stats.messages += 1
        if wall0 is None:  # nothing after the offset: still publish the latched state
            self._hold()
            if self._stop.is_set():
                return
            for topic, data in pending_latched.items():
                self._publishers_by_topic[topic].publish(data)
                self.stats.messages += 1

    def _drain(self) -> None:
        """Wait (up to ``ack_timeout``) until reliable subscribers acknowledged everything.

        Fast DDS acknowledges on its heartbeat (every 3 s by default), so this can take
        seconds; it is polled in short steps so that :meth:`stop` stays responsive.
        """
        deadline = time.monotonic() + self.config.ack_timeout
        unacked = list(self._publishers_by_topic)
        while unacked and self.config.ack_timeout > 0 and not self._stop.is_set():
            unacked = [t for t in unacked
                       if not self._publishers_by_topic[t].wait_for_all_acked(
                           Duration(seconds=0.05))]
            if time.monotonic() >= deadline:
                break
        if self.config.ack_timeout <= 0:
            unacked = []
        self.stats.unacked_topics = tuple(unacked)
        if unacked and not self._stop.is_set():
            self.get_logger().warning(f"not every subscriber acknowledged {unacked} within "
                                      f"{self.config.ack_timeout} s")
        if self.config.linger > 0:
            self._stop.wait(self.config.linger)

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    def pause(self) -> None:
        """Hold playback (the schedule resumes where it was, shifted by the pause)."""
        self._paused.set()
        self._wakeup.set()

    def resume(self) -> None:
        self._paused.clear()
        self._wakeup.set()

    def _hold(self) -> float:
        """Block while paused (until resumed or stopped); return the seconds held."""
        if not self._paused.is_set():
            return 0.0
        began = time.monotonic()
        while self._paused.is_set() and not self._stop.is_set():
            self._wakeup.wait(0.1)
            self._wakeup.clear()
        return time.monotonic() - began

    def _on_pause(self, _request, response):
        self.pause()
        response.success, response.message = True, "paused"
        return response

    def _on_resume(self, _request, response):
        was = self.paused
        self.resume()
        response.success, response.message = True, "resumed" if was else "was not paused"
        return response

    def stop(self) -> None:
        """Stop the playback thread and wait for it (idempotent)."""
        self._stop.set()
        self._wakeup.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=10.0)


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    parser = argparse.ArgumentParser(prog="play", description=__doc__.split("\n")[0])
    parser.add_argument("bag", nargs="?", help=".mcap file")
    parser.add_argument("--rate", type=float)
    parser.add_argument("--topics", nargs="+")
    parser.add_argument("--start-offset", type=float)
    parser.add_argument("--loop", action="store_true")
    parser.add_argument("--start-paused", action="store_true",
                        help="wait for a call to ~/resume before playing")
    parser.add_argument("--clock", choices=CLOCK_MODES)
    parser.add_argument("--clock-rate", type=float)
    parser.add_argument("--wait-for-subscribers", type=int)
    parser.add_argument("--wait-timeout", type=float)
    parser.add_argument("--ack-timeout", type=float)
    parser.add_argument("--linger", type=float)
    args = parser.parse_args(argv)
    S, D, I, B = (Parameter.Type.STRING, Parameter.Type.DOUBLE, Parameter.Type.INTEGER,
                  Parameter.Type.BOOL)
    out = []
    for name, typ, value in (("bag", S, args.bag), ("rate", D, args.rate),
                             ("start_offset", D, args.start_offset), ("clock", S, args.clock),
                             ("clock_rate", D, args.clock_rate),
                             ("wait_for_subscribers", I, args.wait_for_subscribers),
                             ("wait_timeout", D, args.wait_timeout),
                             ("ack_timeout", D, args.ack_timeout), ("linger", D, args.linger)):
        if value is not None:
            out.append(Parameter(name, typ, value))
    if args.topics:
        out.append(Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)))
    if args.loop:
        out.append(Parameter("loop", B, True))
    if args.start_paused:
        out.append(Parameter("start_paused", B, True))
    return out


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    rclpy.init(args=argv)
    node = None
    status = 0
    try:
        overrides = _cli_overrides(rclpy.utilities.remove_ros_args(argv)[1:])
        node = Player(parameter_overrides=overrides)
        rclpy.spin_until_future_complete(node, node.finished)
        if node.finished.done():
            node.finished.result()  # re-raises a playback error
            stats = node.stats
            print(f"play: published {stats.messages} messages"
                  f"{f' and {stats.clock_messages} clock messages' if stats.clock_messages else ''}"
                  f" from {node.index.path}", file=sys.stderr, flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ValueError, rclpy.exceptions.ParameterException) as err:
        print(f"play: error: {err}", file=sys.stderr, flush=True)
        status = 1
    except Exception:
        # A signal can shut the context down between two checks of the executor, which then
        # fails creating its wait set (RCLError) instead of raising ExternalShutdownException.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
