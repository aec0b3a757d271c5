"""``record``: record ROS 2 topics to a rosbag2-compatible MCAP file.

Usage::

    record [-o OUT.mcap] [TOPIC ...] [--namespace /herd] [--no-clock] [--compression lz4]
           [--duration SECONDS] [--overwrite] [--ros-args -p name:=value ...]

Without TOPICs it records every topic under ``namespace`` (default ``/herd``) plus ``/clock``,
picking up topics as they appear (the graph is polled every ``discovery_period`` seconds).
Service-event (``.../_service_event``) and hidden action topics are never recorded.

Each topic is subscribed with ``raw=True`` (no deserialization) once it has a publisher, with a
QoS matched to the publishers' offers (rosbag2's rule): reliable only if all publishers are
reliable, transient-local only if all are, so latched topics (map, goal) are received even when
published before the recorder started.  The offered profiles and the type hash are stored as
channel metadata, so the player republishes with the same QoS.

Messages are taken in batches, every ``Recorder.DRAIN_PERIOD`` s (10 ms) from every
subscription, not one per executor wake-up: rclpy's executor costs far more per wake-up than the
bag writer per message, and a lockstep decision brings ~9 messages on 8 topics.  Each message's
log time is its DDS reception time, so the batching changes no time in the bag; the subscription
queues (``queue_depth``) hold what arrives in between, and stopping takes what is still queued.
A publisher of another type or an incompatible QoS that appears on a recorded topic is reported
from the graph poll (once per topic).

The output is checked (directory exists and is writable, file does not exist unless
``overwrite``) before anything is subscribed: a bad path exits at once with status 1.
SIGINT/SIGTERM (or ``duration``) finish the file (summary, rosbag2 metadata): a signal only
asks the loop to stop, between two takes, so it never cuts a message or a chunk; after SIGKILL
the file is missing only its last chunk (at most ``flush_interval`` seconds or ``chunk_size``
bytes of data) and ``bag_recover`` restores the rest. A write that fails (a full disk, a file-size
limit) stops the recorder the same way, with exit status 1 and one error that names how many
messages the file keeps (it is cut back to its last complete chunk; ``bag_recover`` restores
them); the chunk being written is lost.

Parameters (all read-only; the flags above set them too and take precedence):

* ``output`` (string): ``.mcap`` file, or an existing directory for a time-stamped name;
  empty (default) means ``bags/herd_<YYYYmmdd_HHMMSS>.mcap`` in the working directory.
* ``topics`` (string[]): record exactly these (absolute) topics; empty means discover.
* ``namespace`` (string, default ``/herd``), ``include_clock`` (bool, default true).
* ``compression`` (``lz4`` | ``zstd`` | ``none``), ``chunk_size`` (bytes),
  ``flush_interval`` (s), ``queue_depth`` (subscription depth), ``discovery_period`` (s),
  ``duration`` (s, 0 = until stopped), ``overwrite`` (bool).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import functools
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
import rclpy.exceptions
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from herd_sim.ros_params import float_range, int_range

from .errors import BagError
from .qos import QosRecord, from_rclpy, request_qos, to_rclpy
from .reader import message_class
from .topics import in_namespace, is_recordable, select_topics  # noqa: F401  (re-exported)
from .writer import COMPRESSIONS, MAX_CHUNK_SIZE, MIN_CHUNK_SIZE, BagWriter

def default_output(directory: Path) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d_%H%M%S")
    return directory / f"herd_{stamp}.mcap"


def type_hash_text(info) -> str:
    """``RIHS01_...`` of a ``TopicEndpointInfo``, or ``""`` when the RMW gave none."""
    th = getattr(info, "topic_type_hash", None)
    if th is None or getattr(th, "version", 0) <= 0:
        return ""
    text = str(th)
    return text if text.startswith("RIHS") else ""


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, validated."""

    output: Path
    topics: tuple[str, ...]
    namespace: str
    include_clock: bool
    compression: str
    chunk_size: int
    flush_interval: float
    queue_depth: int
    discovery_period: float
    duration: float
    overwrite: bool

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression {self.compression!r} is not one of "
                             f"{list(COMPRESSIONS)}")
        for t in self.topics:
            if not t.startswith("/"):
                raise ValueError(f"topic {t!r} must be absolute (start with '/')")
        if not self.namespace.startswith("/"):
            raise ValueError(f"namespace {self.namespace!r} must start with '/'")


class _TakenByTimer(CallbackGroup):
    """The recorder's subscriptions: the executor never waits on them or runs their callback
    (it only waits on what its callback group lets it execute); ``Recorder._drain_all`` takes
    their messages from a timer."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class Recorder(Node):
    """Subscribes (raw) to the selected topics and writes them with :class:`BagWriter`."""

    #: Seconds between two takes of every subscription's queued messages (see the module docstring).
    DRAIN_PERIOD = 0.01
    #: At most this many messages (or ``queue_depth``, if more) per subscription and take.
    DRAIN_LIMIT = 256

    def __init__(self, **kwargs):
        super().__init__("record", **kwargs)
        ro = dict(read_only=True)
        self.declare_parameter("output", "", ParameterDescriptor(
            description=".mcap file or existing directory; empty: bags/herd_<time>.mcap", **ro))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description="absolute topics to record; empty: all under namespace (+ /clock)",
            **ro))
        self.declare_parameter("namespace", "/herd", ParameterDescriptor(
            description="record every topic under this namespace ('/' = all)", **ro))
        self.declare_parameter("include_clock", True, ParameterDescriptor(
            description="also record /clock when discovering", **ro))
        self.declare_parameter("compression", "lz4", ParameterDescriptor(
            description="chunk compression: " + " | ".join(COMPRESSIONS), **ro))
        self.declare_parameter("chunk_size", 1024 * 1024,
            int_range("bytes per chunk (a chunk is what SIGKILL can lose)", MIN_CHUNK_SIZE, MAX_CHUNK_SIZE, read_only=True))
        self.declare_parameter("flush_interval", 1.0,
            float_range("seconds: a chunk is closed and flushed at least this often", 0.05, 60.0, read_only=True))
        self.declare_parameter("queue_depth", 1000,
            int_range("subscription history depth (absorbs bursts)", 1, 100000, read_only=True))
        self.declare_parameter("discovery_period", 0.2,
            float_range("seconds between graph polls for new topics", 0.01, 10.0, read_only=True))
        self.declare_parameter("duration", 0.0,
            float_range("stop after this many seconds (0: until SIGINT/SIGTERM)", 0.0, 1e7, read_only=True))
        self.declare_parameter("overwrite", False, ParameterDescriptor(
            description="replace an existing output file", **ro))

        g = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            topics = tuple(g("topics") or ())
        except rclpy.exceptions.ParameterUninitializedException:
            topics = ()  # declared by type only: no topics given
        out = str(g("output") or "")
        if not out:
            directory = Path("bags")
            directory.mkdir(exist_ok=True)
            output = default_output(directory)
        elif Path(out).is_dir():
            output = default_output(Path(out))
        else:
            output = Path(out)
        self.config = RecorderConfig(
            output=output, topics=topics, namespace=str(g("namespace")),
            include_clock=bool(g("include_clock")), compression=str(g("compression")),
            chunk_size=int(g("chunk_size")), flush_interval=float(g("flush_interval")),
            queue_depth=int(g("queue_depth")), discovery_period=float(g("discovery_period")),
            duration=float(g("duration")), overwrite=bool(g("overwrite")))
        # Fails here, before any subscription, when the output cannot be written.
        self.writer = BagWriter(self.config.output, compression=self.config.compression,
                                chunk_size=self.config.chunk_size,
                                flush_interval_s=self.config.flush_interval,
                                overwrite=self.config.overwrite)
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self._subscriptions_by_topic = {}
        self._subscriptions_by_channel = {}
        self._requested: dict[str, tuple[QosRecord, str, int]] = {}  # topic: (QoS, type, publishers seen)
        self._warned: set[str] = set()
        self._failed = False
        self.received = 0
        self._started = time.monotonic()
        self._taken_by_timer = _TakenByTimer()
        self._drain_limit = max(self.DRAIN_LIMIT, self.config.queue_depth)
        self.discover()
        self.create_timer(self.config.discovery_period, self.discover)
        self.create_timer(self.DRAIN_PERIOD, self._drain_all)
        self.create_timer(min(self.config.flush_interval / 2.0, 0.25), self._flush_tick)
        what = (", ".join(self.config.topics) if self.config.topics
                else f"topics under {self.config.namespace}"
                     + (" and /clock" if self.config.include_clock else ""))
        self.get_logger().info(f"recording {what} to {self.config.output}")

    @property
    def recorded_topics(self) -> list[str]:
        return sorted(self._subscriptions_by_topic)

    def discover(self) -> None:
        """Subscribe to wanted topics that have a publisher and are not subscribed yet."""
        graph = self.get_topic_names_and_types()
        for name, types in select_topics(graph, self.config.topics, self.config.namespace,
                                         self.config.include_clock):
            if name in self._subscriptions_by_topic:
                self._check_new_publishers(name)
                continue
            if len(types) != 1:
                self._warn_once(name, f"topic {name} has several types {types}; not recorded")
                continue
            infos = [i for i in self.get_publishers_info_by_topic(name)
                     if i.topic_type == types[0]]
            if not infos:
                continue  # subscribers only so far: wait for a publisher to learn its QoS
            self._subscribe(name, types[0], infos)

    def _subscribe(self, name: str, type_name: str, infos) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            self._warn_once(name, f"topic {name}: message type {type_name} is not installed; "
                                  "not recorded")
            return
        offered: list[QosRecord] = [from_rclpy(i.qos_profile) for i in infos]
        type_hash = next((h for h in map(type_hash_text, infos) if h), "")
        try:
            channel = self.writer.add_topic(name, type_name, offered, type_hash)
        except (BagError, LookupError, ValueError) as err:
            self._warn_once(name, f"topic {name}: {err}; not recorded")
            return
        requested = request_qos(offered, self.config.queue_depth)
        # No QoS-event handlers (rclpy's default adds two per subscription, to warn about an
        # incompatible publisher or type; the executor would walk them on every wake-up):
        # ``_check_new_publishers`` gives those warnings from the graph poll instead.
        sub = self.create_subscription(
            cls, name, functools.partial(self._on_message, channel), to_rclpy(requested), raw=True,
            callback_group=self._taken_by_timer,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._subscriptions_by_topic[name] = sub
        self._subscriptions_by_channel[channel] = sub
        self._requested[name] = (requested, type_name, len(infos))
        latched = " (transient_local)" if all(o.latched for o in offered) else ""
        self.get_logger().info(f"subscribed to {name} [{type_name}]{latched}")

    def _check_new_publishers(self, name: str) -> None:
        """When a subscribed topic's publisher count changed: warn (once per topic) about a
        publisher of another type or with a QoS the subscription cannot match."""
        requested, type_name, seen = self._requested[name]
        count = self.count_publishers(name)
        if count == seen:
            return
        self._requested[name] = (requested, type_name, count)
        for info in self.get_publishers_info_by_topic(name):
            offered = from_rclpy(info.qos_profile)
            if info.topic_type != type_name:
                self._warn_once(f"{name}/type", f"topic {name}: a publisher of type {info.topic_type} "
                                                f"appeared; recording {type_name} only")
            elif ((requested.reliability == "reliable" and offered.reliability != "reliable")
                  or (requested.latched and not offered.latched)):
                self._warn_once(f"{name}/qos", f"topic {name}: a new publisher offers incompatible QoS "
                                               f"({offered.reliability}, {offered.durability}; recording "
                                               f"{requested.reliability}, {requested.durability}); "
                                               "its messages are not recorded")

    def _on_message(self, channel: int, data: bytes, info: dict) -> None:
        """Store one message (the subscriptions' callback, should an executor run it)."""
        if self._failed:
            return
        try:
            self._store(channel, data, info)
        except BagError as err:
            self._fail(err)

    def _drain_all(self) -> None:
        """Store what is queued on every subscription (the drain timer; also when stopping)."""
        if self._failed or self.writer.closed:
            return
        try:
            for channel, sub in list(self._subscriptions_by_channel.items()):
                with sub.handle:
                    for _ in range(self._drain_limit):
                        taken = sub.handle.take_message(sub.msg_type, True)
                        if taken is None:
                            break
                        self._store(channel, taken[0], taken[1])
        except BagError as err:
            self._fail(err)

    def _fail(self, err: BagError) -> None:
        self._failed = True
        self.get_logger().fatal(f"{err}; stopping")
        self.context.try_shutdown()

    def _store(self, channel: int, data: bytes, info: dict) -> None:
        if self._use_sim_time:
            log_time = self.get_clock().now().nanoseconds
        else:
            log_time = info.get("received_timestamp") or time.time_ns()
        self.writer.write(channel, data, log_time, info.get("source_timestamp") or log_time,
                          info.get("publication_sequence_number") or 0)
        self.received += 1

    def _flush_tick(self) -> None:
        if self.writer.closed:
            return
        try:
            self.writer.maybe_flush()
        except BagError as err:
            self._fail(err)
            return
        if self.config.duration and time.monotonic() - self._started >= self.config.duration:
            self.get_logger().info(f"duration {self.config.duration} s reached")
            self.context.try_shutdown()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def close(self) -> None:
        """Take what is still queued, then finish the bag file (idempotent)."""
        try:
            self._drain_all()
        except Exception:  # the context may be gone already (a signal): the handles with it
            pass
        for sub in list(self._subscriptions_by_topic.values()):
            self.destroy_subscription(sub)
        self._subscriptions_by_topic.clear()
        self._subscriptions_by_channel.clear()
        if not self.writer.closed:
            self.writer.close()
            counts = ", ".join(f"{t.name}: {t.message_count}"
                               for t in self.writer.topics.values()) or "no topics"
            print(f"record: wrote {self.writer.message_count} messages to "
                  f"{self.writer.path} ({counts})", file=sys.stderr, flush=True)


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    parser = argparse.ArgumentParser(prog="record", description=__doc__.split("\n")[0])
    parser.add_argument("topics", nargs="*", help="absolute topics (default: discover)")
    parser.add_argument("-o", "--output", help=".mcap file or existing directory")
    parser.add_argument("--namespace", help="namespace to record (default /herd)")
    parser.add_argument("--no-clock", action="store_true", help="do not record /clock")
    parser.add_argument("--compression", choices=COMPRESSIONS)
    parser.add_argument("--duration", type=float, help="seconds, then stop")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    out = []
    if args.topics:
        out.append(Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)))
    if args.output is not None:
        out.append(Parameter("output", Parameter.Type.STRING, args.output))
    if args.namespace is not None:
        out.append(Parameter("namespace", Parameter.Type.STRING, args.namespace))
    if args.no_clock:
        out.append(Parameter("include_clock", Parameter.Type.BOOL, False))
    if args.compression is not None:
        out.append(Parameter("compression", Parameter.Type.STRING, args.compression))
    if args.duration is not None:
        out.append(Parameter("duration", Parameter.Type.DOUBLE, args.duration))
    if args.overwrite:
        out.append(Parameter("overwrite", Parameter.Type.BOOL, True))
    return out


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    # rclpy's own handlers would shut the context down and raise KeyboardInterrupt wherever the
    # signal lands, e.g. between taking a message and writing it, or inside a chunk.  Here a
    # signal sets a flag (and wakes the executor); the loop stops between two callbacks.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"signal": None, "wake": None}

    def on_signal(signum, frame):
        stop["signal"] = signum
        if stop["wake"] is not None:
            stop["wake"].trigger()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    node = None
    status = 0
    try:
        overrides = _cli_overrides(rclpy.utilities.remove_ros_args(argv)[1:])
        node = Recorder(parameter_overrides=overrides)
        stop["wake"] = node.create_guard_condition(lambda: None)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while stop["signal"] is None and node.context.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ValueError, rclpy.exceptions.ParameterException,
            rclpy.exceptions.InvalidTopicNameException) as err:
        print(f"record: error: {err}", file=sys.stderr, flush=True)
        status = 1
    except Exception:
        # A signal can shut the context down between two checks of the executor, which then
        # fails creating its wait set (RCLError) instead of raising ExternalShutdownException.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            try:
                node.close()
            except BagError as err:
                print(f"record: error: {err}", file=sys.stderr, flush=True)
                status = 1
            if node._failed:
                status = 1
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
