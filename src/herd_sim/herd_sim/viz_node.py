"""``viz``: the running stack live in Foxglove, over the Foxglove WebSocket protocol (foxglove-sdk).

Usage::

    viz [--port 8765] [--address 127.0.0.1] [--ros-args -p name:=value ...]

then in Foxglove: Open connection -> Foxglove WebSocket -> ``ws://localhost:8765`` (the layout
``share/herd_sim/foxglove/herd.json`` shows the scene, the local view, the plots and the episode).

Every topic under ``namespace`` (default ``/herd``) that has a publisher is offered as a channel,
the way foxglove_bridge offers ROS 2 topics: message encoding ``cdr`` (the serialized message as
DDS carried it, taken with ``raw=True``: nothing is deserialized on the way), schema name
``pkg/msg/Type`` and schema encoding ``ros2msg`` (:func:`herd_sim.bag.schema.ros2msg_schema`,
the text the recorder writes into bags), so Foxglove's ROS panels work unchanged. Topics are
discovered from the graph like the recorder's (:func:`herd_sim.bag.topics.select_topics`), so the
planner's roadmap markers and path, the controller's sub-goal and the DQN's local view appear
whenever those nodes run.

Transient-local topics (map, goal, markers, roadmap, path, episode events) are subscribed at once
and their last messages (the publishers' depth) kept: a client that subscribes later gets them
first (:class:`herd_sim.viz.LatchedRelay`). Other topics are subscribed in ROS only while a
client is subscribed to them, best-effort by default (``best_effort_streams``): the simulator
never waits for this node's acknowledgements, and with no client this node costs the graph
nothing but the latched topics. A thread of its own takes them every ``poll_period`` (30 ms),
all topics at once, instead of one executor wake-up per message (an rclpy wake-up costs ~0.5 ms,
and a lockstep run publishes hundreds of states per second). By default (``latest_only``) a
poll forwards only the newest message of each streamed topic, ~33 per second per topic, what a
display shows; ``latest_only:=false`` forwards every one.

The node also serves four channels that no ROS topic carries, derived from the state topics
while a client subscribes to them (:data:`herd_sim.viz.DERIVED`): ``viz/metrics`` (JSON: flock
radius, shepherd-flock distance, geodesic distance of the flock centre to the goal on the map
grid, straight distance), ``viz/trail/shepherd`` and ``viz/trail/flock`` (foxglove.PosesInFrame,
this episode's paths) and ``viz/subgoal`` (foxglove.SceneUpdate: the sub-goal as a sphere; the 3D
panel draws no PointStamped). The same thread computes them from the latest messages, at most
every ``derive_period`` (older ones are skipped).

Nothing here can slow the lockstep loop but CPU: messages are only handed to the server's queues
(foxglove-sdk's, per client, dropping the oldest when a client is slow) and to the derived
values' latest-message slots; no publisher ever waits for this node.

Parameters (read-only): ``address`` (default 127.0.0.1; 0.0.0.0 serves other machines too),
``port`` (8765; 0 = any free port, logged), ``namespace`` (/herd), ``topics`` (string[]: exactly
these instead of discovering), ``include_clock`` (false), ``discovery_period`` (s, 0.5),
``queue_depth`` (50), ``best_effort_streams`` (true), ``poll_period`` (s, 0.03),
``latest_only`` (true), ``derived`` (true), ``derive_period`` (s between derived updates, 0.1),
``trail_period`` (s between trail updates, 0.5), ``trail_points`` (5000).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import threading
import time
from collections import deque

import numpy as np
import rclpy
import rclpy.exceptions
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

import foxglove
from foxglove import Channel, Schema
from foxglove.channels import PosesInFrameChannel, SceneUpdateChannel
from foxglove.messages import (Color, Pose, PosesInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
                               Timestamp, Vector3)

from herd_sim import topics as T
from herd_sim import viz
from herd_sim.bag.qos import from_rclpy, request_qos, to_rclpy
from herd_sim.bag.reader import message_class
from herd_sim.bag.schema import SchemaError
from herd_sim.bag.topics import select_topics
from herd_sim.messages import grid_to_array, status_values
from herd_sim.ros_params import float_range, int_range
DEFAULT_NICE = 10
"""Niceness the node adds to its priority by default (``--nice``)."""


def _never(_msg) -> None:  # the streams node is never spun: its subscriptions are taken from
    raise AssertionError("viz_streams is not spun")


class _Listener:
    """foxglove-sdk server callbacks (called on the server's thread): count and hand over."""

    def __init__(self, node: "VizNode") -> None:
        self.node = node

    def on_subscribe(self, client, channel) -> None:
        self.node._client_subscribed(channel.id, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.node._client_subscribed(channel.id, -1)


class _Topic:
    """One ROS topic served as a channel."""

    def __init__(self, spec: viz.ChannelSpec, channel, cls, offered) -> None:
        self.spec = spec
        self.channel = channel
        self.cls = cls
        self.offered = offered
        self.sub = None
        self.clients = 0


class VizNode(Node):
    """Serves the herd topics to Foxglove clients (see the module docstring)."""

    DRAIN_LIMIT = 64

    def __init__(self, **kwargs):
        super().__init__("viz", **kwargs)
        ro = dict(read_only=True)
        self.declare_parameter("address", "127.0.0.1", ParameterDescriptor(
            description="interface to listen on (0.0.0.0: every interface)", **ro))
        self.declare_parameter("port", viz.DEFAULT_PORT,
                               int_range("WebSocket port (0: any free port)", 0, 65535, read_only=True))
        self.declare_parameter("namespace", "/herd", ParameterDescriptor(
            description="serve every topic under this namespace ('/' = all)", **ro))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description="absolute topics to serve; empty: all under namespace", **ro))
        self.declare_parameter("include_clock", False, ParameterDescriptor(
            description="also serve /clock when discovering", **ro))
        self.declare_parameter("discovery_period", 0.5,
                               float_range("seconds between graph polls for new topics", 0.01, 10.0, read_only=True))
        self.declare_parameter("queue_depth", 50,
                               int_range("subscription depth of the streamed topics", 1, 10000, read_only=True))
        self.declare_parameter("best_effort_streams", True, ParameterDescriptor(
            description="subscribe volatile topics best-effort (publishers never wait for this node)", **ro))
        self.declare_parameter("poll_period", 0.03,
                               float_range("seconds between takes of the streamed topics", 0.001, 1.0, read_only=True))
        self.declare_parameter("latest_only", True, ParameterDescriptor(
            description="per poll, forward only the newest message of each streamed topic (false: every one)", **ro))
        self.declare_parameter("derived", True, ParameterDescriptor(
            description="serve viz/metrics, viz/trail/*, viz/subgoal", **ro))
        self.declare_parameter("derive_period", 0.1,
                               float_range("seconds between derived updates", 0.0, 10.0, read_only=True))
        self.declare_parameter("trail_period", 0.5,
                               float_range("seconds between trail updates", 0.0, 60.0, read_only=True))
        self.declare_parameter("trail_points", 5000,
                               int_range("points per trail (the latest)", 2, 1000000, read_only=True))
        g = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            self.explicit = tuple(g("topics") or ())
        except rclpy.exceptions.ParameterUninitializedException:
            self.explicit = ()
        self.namespace = str(g("namespace"))
        if not self.namespace.startswith("/"):
            raise ValueError(f"namespace {self.namespace!r} must start with '/'")
        for t in self.explicit:
            if not t.startswith("/"):
                raise ValueError(f"topic {t!r} must be absolute (start with '/')")
        self.include_clock = bool(g("include_clock"))
        self.queue_depth = int(g("queue_depth"))
        self.best_effort = bool(g("best_effort_streams"))
        self.latest_only = bool(g("latest_only"))

        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._by_channel: dict[int, _Topic] = {}
        self._resubscribe: set[str] = set()   # topics whose ROS subscription is to be (un)made
        self._warned: set[str] = set()
        self.relay = viz.LatchedRelay()
        self._wake = self.create_guard_condition(self._on_wake)

        # Streamed (volatile) topics are taken by a timer, every poll_period, from the subscriptions
        # of a node no executor spins: one wake-up per period instead of one per message (the
        # executor's per-wake cost is this node's largest), however fast the lockstep runs.
        self._streams = rclpy.create_node("viz_streams", context=self.context, start_parameter_services=False,
                                          use_global_arguments=False)  # absolute topics; no -r __node clash
        self.fox = foxglove.Context()
        self.deriver = _Deriver(self, float(g("derive_period")), float(g("trail_period")),
                                int(g("trail_points"))) if bool(g("derived")) else None
        self.server = foxglove.start_server(name="herd", host=str(g("address")), port=int(g("port")),
                                            server_listener=_Listener(self), context=self.fox)
        self.port = self.server.port
        self.discover()
        self.create_timer(float(g("discovery_period")), self.discover)
        # A thread of its own, not an executor timer: an rclpy executor wake-up costs ~0.5 ms here.
        # It takes messages only while some streamed topic is subscribed (a client's, or the
        # derived values').
        self.poll_period = float(g("poll_period"))
        self._streaming = False
        self._stopping = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name="viz-poll", daemon=True)
        self._poller.start()
        self.get_logger().info(f"serving {self.namespace} topics on ws://{g('address')}:{self.port} "
                               f"(Foxglove: open connection -> ws://localhost:{self.port})")

    # -- discovery ---------------------------------------------------------------------
    def discover(self) -> None:
        """Offer a channel for every wanted topic with a publisher; subscribe latched ones."""
        graph = self.get_topic_names_and_types()
        for name, types in select_topics(graph, self.explicit, self.namespace, self.include_clock):
            if name in self._topics:
                continue
            if len(types) != 1:
                self._warn_once(name, f"topic {name} has several types {types}; not served")
                continue
            infos = [i for i in self.get_publishers_info_by_topic(name) if i.topic_type == types[0]]
            if not infos:
                continue  # subscribers only so far: wait for a publisher to learn its QoS
            self._add_topic(name, types[0], [from_rclpy(i.qos_profile) for i in infos])

    def _add_topic(self, name: str, type_name: str, offered) -> None:
        try:
            spec = viz.channel_spec(name, type_name, offered)
            cls = message_class(spec.type_name)
        except (SchemaError, ImportError, AttributeError, ValueError) as err:
            self._warn_once(name, f"topic {name} [{type_name}]: {err}; not served")
            return
        channel = Channel(name, schema=Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                                              data=spec.schema.encode()),
                          message_encoding=spec.message_encoding, context=self.fox)
        topic = _Topic(spec, channel, cls, offered)
        with self._lock:
            self._topics[name] = topic
            self._by_channel[channel.id()] = topic
        self.relay.configure(name, spec.latched_depth)
        if spec.latched or self._demanded(name):
            self._subscribe(topic)
            self._update_streaming()
        self.get_logger().info(f"offering {name} [{spec.type_name}]" + (" (latched)" if spec.latched else ""))

    def _demanded(self, name: str) -> bool:
        topic = self._topics.get(name)
        if topic is None:
            return False
        if topic.spec.latched or topic.clients > 0:
            return True
        return self.deriver is not None and self.deriver.wanted and name in self.deriver.inputs

    def _subscribe(self, topic: _Topic) -> None:
        if topic.sub is not None:
            return
        if topic.spec.latched:
            qos = to_rclpy(request_qos(topic.offered, max(1, topic.spec.latched_depth)))
            topic.sub = self.create_subscription(topic.cls, topic.spec.topic,
                                                 functools.partial(self._on_message, topic), qos, raw=True)
        else:
            qos = QoSProfile(depth=self.queue_depth, history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy.VOLATILE,
                             reliability=ReliabilityPolicy.BEST_EFFORT if self.best_effort
                             else to_rclpy(request_qos(topic.offered, self.queue_depth)).reliability)
            topic.sub = self._streams.create_subscription(topic.cls, topic.spec.topic, _never, qos, raw=True)

    def _unsubscribe(self, topic: _Topic) -> None:
        if topic.sub is not None:
            (self if topic.spec.latched else self._streams).destroy_subscription(topic.sub)
            topic.sub = None

    # -- clients (server thread) -------------------------------------------------------
    def _client_subscribed(self, channel_id: int, delta: int) -> None:
        with self._lock:
            topic = self._by_channel.get(channel_id)
            if topic is not None:
                topic.clients = max(0, topic.clients + delta)
                self._resubscribe.add(topic.spec.topic)
                if delta > 0:
                    self.relay.subscribed(topic.spec.topic)
        if topic is None and self.deriver is not None:
            self.deriver.client_subscribed(channel_id, delta)
            with self._lock:
                self._resubscribe.update(self.deriver.inputs)
        self._wake.trigger()  # the rest happens on the executor's thread

    def _on_wake(self) -> None:
        with self._lock:
            names, self._resubscribe = self._resubscribe, set()
        for name in names:
            topic = self._topics.get(name)
            if topic is None:
                continue
            if self._demanded(name):
                self._subscribe(topic)
            else:
                self._unsubscribe(topic)
        self._update_streaming()
        self.relay.flush(self._send)

    def _update_streaming(self) -> None:
        self._streaming = any(t.sub is not None and not t.spec.latched for t in self._topics.values())

    # -- messages ----------------------------------------------------------------------
    def _send(self, name: str, data: bytes, log_time: int) -> None:
        self._topics[name].channel.log(data, log_time=log_time)

    def _on_message(self, topic: _Topic, data: bytes, info: dict) -> None:
        self._forward(topic, data, info)

    def _poll_loop(self) -> None:
        while not self._stopping.wait(self.poll_period):
            if not self._streaming:
                continue
            try:
                self._poll()
            except Exception as err:  # noqa: BLE001 (a bad message must not stop the node)
                self.get_logger().warning(f"forwarding: {type(err).__name__}: {err}", throttle_duration_sec=5.0)

    def _poll(self) -> None:
        """Take every queued message of the streamed topics; forward them in arrival order."""
        batch = []
        with self._lock:
            topics = list(self._topics.values())
        for topic in topics:
            sub = topic.sub
            if sub is None or topic.spec.latched:
                continue
            with sub.handle:
                for _ in range(self.DRAIN_LIMIT):
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    batch.append((taken[1].get("received_timestamp") or 0, topic, taken[0], taken[1]))
        if self.latest_only:  # the newest of each topic (every one still reaches the derived values)
            newest = {}
            for item in batch:
                newest[item[1].spec.topic] = item
            for _, topic, data, info in batch:
                if newest[topic.spec.topic][2] is not data:
                    self._offer(topic, data, info)
            batch = list(newest.values())
        batch.sort(key=lambda item: item[0])
        for _, topic, data, info in batch:
            self._forward(topic, data, info)
        if self.deriver is not None and self.deriver.wanted:
            self.deriver.update()

    def _forward(self, topic: _Topic, data: bytes, info: dict) -> None:
        log_time = info.get("received_timestamp") or time.time_ns()
        if topic.clients > 0 or topic.spec.latched:
            self.relay.message(topic.spec.topic, data, log_time, self._send)
        self._offer(topic, data, info, log_time)

    def _offer(self, topic: _Topic, data: bytes, info: dict, log_time: int | None = None) -> None:
        name = topic.spec.topic
        if self.deriver is not None and name in self.deriver.inputs and (self.deriver.wanted or topic.spec.latched):
            self.deriver.offer(name, data, log_time or info.get("received_timestamp") or time.time_ns())

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def close(self) -> None:
        self._stopping.set()
        self._poller.join(timeout=2.0)
        self.server.stop()
        self._streams.destroy_node()


class _Deriver:
    """The derived channels, from the latest state messages: :meth:`offer` keeps the latest of
    each input, :meth:`update` (the node's poll timer, at most every ``period``) derives."""

    def __init__(self, node: VizNode, period: float, trail_period: float, trail_points: int) -> None:
        ns = node.namespace.rstrip("/")
        self.topic = {k: f"{ns}/{name}" for k, name in (("sheep", T.SHEEP), ("shepherd", T.SHEPHERD),
                                                        ("subgoal", T.SUBGOAL), ("map", T.MAP), ("goal", T.GOAL),
                                                        ("episode", T.EPISODE))}
        self.inputs = frozenset(self.topic.values())
        self._classes = {k: message_class(v) for k, v in _TYPES.items()}
        self.period, self.trail_period = period, trail_period
        metrics, shepherd_trail, flock_trail, subgoal = viz.derived_topics(node.namespace)
        ctx = node.fox
        self.metrics = Channel(metrics, schema=Schema(name="herd.viz.Metrics", encoding="jsonschema",
                                                      data=json.dumps(viz.METRICS_SCHEMA).encode()),
                               message_encoding="json", context=ctx)
        self.trails = {"shepherd": (PosesInFrameChannel(shepherd_trail, context=ctx), viz.Trail(trail_points)),
                       "flock": (PosesInFrameChannel(flock_trail, context=ctx), viz.Trail(trail_points))}
        self.subgoal = SceneUpdateChannel(subgoal, context=ctx)
        self._ids = {self.metrics.id(), self.subgoal.id(), *(ch.id() for ch, _ in self.trails.values())}
        self._clients = 0
        self._latest: dict[str, tuple[bytes, int]] = {}
        self._sheep: deque = deque(maxlen=32)  # (stamp, data, log_time): paired with the shepherd's stamp
        self._last_update = 0.0
        self._lock = threading.Lock()
        self._logger = node.get_logger()
        # state of the current episode
        self._map = self._goal = self._geodesic = None
        self._episode_key = None
        self._episode = 0
        self._last_trail = 0.0
        self._done_stamp = None

    @property
    def wanted(self) -> bool:
        return self._clients > 0

    def client_subscribed(self, channel_id: int, delta: int) -> None:
        if channel_id in self._ids:
            self._clients = max(0, self._clients + delta)

    def offer(self, topic: str, data: bytes, log_time: int) -> None:
        """Keep the latest message of an input (the executor's thread or the poller's)."""
        with self._lock:
            if topic == self.topic["sheep"]:
                self._sheep.append((viz.header_stamp_ns(data), data, log_time))
            self._latest[topic] = (data, log_time)

    def update(self) -> None:
        """Derive from what was offered since the last update (at most every ``period``)."""
        now = time.monotonic()
        if not self._latest or now - self._last_update < self.period:
            return
        self._last_update = now
        with self._lock:
            latest, self._latest = self._latest, {}
            sheep = list(self._sheep)
        try:
            self._update(latest, sheep)
        except Exception as err:  # a bad message must not stop the node
            self._logger.warning(f"derived values: {type(err).__name__}: {err}", throttle_duration_sec=5.0)

    def _decode(self, latest, key):
        item = latest.get(self.topic[key])
        if item is None:
            return None, 0
        return deserialize_message(item[0], self._classes[key]), item[1]

    def _update(self, latest: dict, sheep: list) -> None:
        episode, _ = self._decode(latest, "episode")
        if episode is not None:
            values = status_values(episode)
            key = (values.get("scenario"), values.get("seed"), values.get("episode"))
            if "episode" in values and key != self._episode_key:
                self._episode_key = key
                self._episode = int(values["episode"]) if str(values["episode"]).isdigit() else 0
                for _, trail in self.trails.values():
                    trail.clear()
        grid, _ = self._decode(latest, "map")
        goal, _ = self._decode(latest, "goal")
        if grid is not None:
            self._map, self._geodesic = grid_to_array(grid), None
        if goal is not None:
            self._goal, self._geodesic = (goal.point.x, goal.point.y), None
        if not self.wanted:
            return
        if self._geodesic is None and self._map is not None and self._goal is not None:
            blocked, resolution, origin = self._map
            self._geodesic = viz.GridGeodesic(blocked, resolution, origin, self._goal)
        sub, _ = self._decode(latest, "subgoal")
        if sub is not None:
            ns = sub.header.stamp
            self.subgoal.log(SceneUpdate(entities=[SceneEntity(
                id="subgoal", frame_id=sub.header.frame_id or "world",
                timestamp=Timestamp(sec=ns.sec, nsec=ns.nanosec), frame_locked=True,
                spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=sub.point.x, y=sub.point.y, z=0.0),
                                                   orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                                         size=Vector3(x=6.0, y=6.0, z=6.0), color=Color(r=1.0, g=0.55, b=0.0, a=0.9))])]))
        dog, log_time = self._decode(latest, "shepherd")
        if dog is None:
            return
        stamp = dog.header.stamp.sec * 1_000_000_000 + dog.header.stamp.nanosec
        match = next((s for s in reversed(sheep) if s[0] == stamp), None)
        if match is None or stamp == self._done_stamp:
            return
        self._done_stamp = stamp
        flock = deserialize_message(match[1], self._classes["sheep"])
        xy = np.array([[p.position.x, p.position.y] for p in flock.poses], dtype=np.float64).reshape(-1, 2)
        dog_xy = (dog.pose.position.x, dog.pose.position.y)
        values = viz.flock_metrics(xy, dog_xy, self._goal, self._geodesic)
        header = {"stamp": {"sec": dog.header.stamp.sec, "nsec": dog.header.stamp.nanosec}, "frame_id": "world"}
        self.metrics.log({"header": header, "episode": self._episode,
                          **{k: viz.json_number(v) for k, v in values.items()}}, log_time=log_time)
        self.trails["shepherd"][1].add(dog_xy)
        if xy.size:
            self.trails["flock"][1].add(xy.mean(axis=0))
        now = time.monotonic()
        if now - self._last_trail >= self.trail_period:
            self._last_trail = now
            ts = Timestamp(sec=dog.header.stamp.sec, nsec=dog.header.stamp.nanosec)
            for channel, trail in self.trails.values():
                poses = [Pose(position=Vector3(x=x, y=y, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
                         for x, y in trail.points]
                channel.log(PosesInFrame(timestamp=ts, frame_id="world", poses=poses), log_time=log_time)


_TYPES = {"sheep": "geometry_msgs/msg/PoseArray", "shepherd": "geometry_msgs/msg/PoseStamped",
          "subgoal": "geometry_msgs/msg/PointStamped", "map": "nav_msgs/msg/OccupancyGrid",
          "goal": "geometry_msgs/msg/PointStamped", "episode": "diagnostic_msgs/msg/DiagnosticStatus"}


def _cli_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="viz", description=__doc__.split("\n")[0])
    parser.add_argument("--port", type=int, help=f"WebSocket port (default {viz.DEFAULT_PORT}; 0: any free)")
    parser.add_argument("--address", help="interface to listen on (default 127.0.0.1)")
    parser.add_argument("--namespace", help="namespace to serve (default /herd)")
    parser.add_argument("--nice", type=int, default=DEFAULT_NICE,
                        help=f"niceness added to this process's scheduling priority (default {DEFAULT_NICE}; "
                             "0: the shell's). A display yields the CPU to the control loop")
    args = parser.parse_args(argv)
    if not 0 <= args.nice <= 19:
        parser.error(f"--nice must be in [0, 19], got {args.nice}")
    return args


def _parameters(args: argparse.Namespace) -> list[Parameter]:
    out = []
    if args.port is not None:
        out.append(Parameter("port", Parameter.Type.INTEGER, args.port))
    if args.address is not None:
        out.append(Parameter("address", Parameter.Type.STRING, args.address))
    if args.namespace is not None:
        out.append(Parameter("namespace", Parameter.Type.STRING, args.namespace))
    return out


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    cli = _cli_args(rclpy.utilities.remove_ros_args(argv)[1:])
    if cli.nice:
        # Before rclpy.init: DDS's threads inherit it. On a machine with fewer cores than busy
        # processes the lockstep loop's hand-overs (simulator -> controller -> simulator) then
        # never wait behind this node's receiving and forwarding (bench/bench_viz.py).
        os.nice(cli.nice)
    rclpy.init(args=argv)
    node = None
    status = 0
    try:
        node = VizNode(parameter_overrides=_parameters(cli))
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, RuntimeError, rclpy.exceptions.ParameterException) as err:
        print(f"viz: error: {err}", file=sys.stderr, flush=True)
        status = 1
    except Exception:
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
