"""The pure parts of the ``viz`` node (no rclpy): what it serves over the Foxglove WebSocket
protocol, and what it derives for the shipped layout.

- :func:`channel_spec`: a ROS topic -> the channel it is offered as, the way foxglove_bridge
  offers it (message encoding ``cdr``, schema name ``pkg/msg/Type``, schema encoding
  ``ros2msg`` with the text :func:`herd_sim.bag.schema.ros2msg_schema` builds for MCAP), and how
  many of its last messages a late client gets (its publishers' transient-local depth).
- :class:`LatchedRelay`: keeps the last messages of transient-local topics and hands them to a
  client that subscribes later (as a late ROS subscriber gets them from DDS).
- :class:`FlockMetrics` (flock radius, shepherd-flock distance, geodesic distance of the flock
  centre to the goal over the map), :class:`GridGeodesic` and :class:`Trail`: the values no herd
  topic carries, which the node derives from the ones that do.
- :func:`layout_topics`: the topics a Foxglove layout file names.

Wire protocol: foxglove-sdk's server speaks the Foxglove WebSocket protocol v1 under the
subprotocol ``foxglove.sdk.v1`` (:data:`SUBPROTOCOLS`); the Foxglove app offers it. Clients that
offer only the legacy name ``foxglove.websocket.v1`` are refused by the SDK.
"""

from __future__ import annotations

import math
import struct
import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np
# At import, not in the first episode: importing scipy.sparse.csgraph costs ~0.5 s of CPU.
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from herd_sim.bag.qos import QosRecord
from herd_sim.bag.schema import full_type_name, ros2msg_schema
from herd_sim.episode import flock_centre, flock_radius

#: Subprotocols the foxglove-sdk server accepts (the protocol is Foxglove WebSocket v1).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.sdk.v1.1")
DEFAULT_PORT = 8765
#: The most messages kept per transient-local topic (the ``events`` profile keeps 100).
MAX_LATCHED = 100

# Channels the node derives (under its namespace, default /herd): not ROS topics.
METRICS = "viz/metrics"                # JSON: flock radius, shepherd-flock distance, geodesic distance
SHEPHERD_TRAIL = "viz/trail/shepherd"  # foxglove.PosesInFrame: the shepherd's path this episode
FLOCK_TRAIL = "viz/trail/flock"        # foxglove.PosesInFrame: the flock centre's path this episode
SUBGOAL_MARKER = "viz/subgoal"         # foxglove.SceneUpdate: the controller's sub-goal as a sphere
DERIVED = (METRICS, SHEPHERD_TRAIL, FLOCK_TRAIL, SUBGOAL_MARKER)

#: JSON schema of the metrics channel.
METRICS_SCHEMA = {
    "type": "object",
    "title": "herd.viz.Metrics",
    "properties": {
        "header": {"type": "object", "properties": {
            "stamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                        "nsec": {"type": "integer"}}},
            "frame_id": {"type": "string"}}},
        "episode": {"type": "integer", "description": "episode index of the run (0-based)"},
        "flock_radius_px": {"type": "number", "description": "largest sheep distance to the flock centre"},
        "shepherd_flock_distance_px": {"type": "number", "description": "shepherd to flock centre"},
        "geodesic_distance_px": {"type": "number",
                                 "description": "flock centre to the goal around obstacles, on the map grid "
                                                "(8-connected); NaN before a map and goal arrive"},
        "goal_distance_px": {"type": "number", "description": "flock centre to the goal, straight"},
    },
}


def derived_topics(namespace: str = "/herd") -> tuple[str, ...]:
    """Absolute names of the derived channels under ``namespace``."""
    ns = namespace.rstrip("/")
    return tuple(f"{ns}/{name}" for name in DERIVED)


# ---------------------------------------------------------------------------------------------
# ROS topic -> Foxglove channel


@dataclass(frozen=True)
class ChannelSpec:
    """How one ROS topic is offered to Foxglove clients."""

    topic: str
    type_name: str        # pkg/msg/Type (the ROS type, the channel's schema name)
    schema: str           # ros2msg text: the .msg and its dependencies
    latched_depth: int    # 0: volatile; else how many last messages a late client gets
    message_encoding: str = "cdr"
    schema_encoding: str = "ros2msg"

    @property
    def schema_name(self) -> str:
        return self.type_name

    @property
    def latched(self) -> bool:
        return self.latched_depth > 0


def latched_depth(offered: Sequence[QosRecord]) -> int:
    """Messages to keep for late clients: the publishers' depth when every publisher is
    transient-local (keep-all or unknown depth: 1), else 0; at most :data:`MAX_LATCHED`."""
    if not offered or not all(o.latched for o in offered):
        return 0
    depths = [o.depth if o.history == "keep_last" and o.depth > 0 else 1 for o in offered]
    return max(1, min(MAX_LATCHED, max(depths)))


def channel_spec(topic: str, type_name: str, offered: Sequence[QosRecord]) -> ChannelSpec:
    """The channel of ``topic`` (type ``pkg/msg/Type``) with these publisher QoS offers.

    Raises :class:`herd_sim.bag.schema.SchemaError` (a LookupError) when the type's ``.msg``
    is not installed, ValueError for a malformed type name.
    """
    name = full_type_name(type_name)
    return ChannelSpec(topic=topic, type_name=name, schema=ros2msg_schema(name),
                       latched_depth=latched_depth(offered))


# ---------------------------------------------------------------------------------------------
# Latched topics for late clients


class LatchedRelay:
    """The last messages of transient-local channels, replayed when a client subscribes.

    :meth:`message` is called for every message of a channel (it forwards it with ``send`` and
    keeps it when the channel is latched); :meth:`subscribed` may be called from another thread
    (the server's) and only marks the channel; the replay happens in the caller of
    :meth:`flush` or of the channel's next :meth:`message`, before that message, so a client
    gets the kept messages in their order. ``send(key, data, log_time_ns)`` is the caller's.

    The SDK addresses a server, not one of its clients: a replay goes to every client subscribed
    to the channel then, so a client that was already subscribed sees those messages again
    (same log time).
    """

    def __init__(self) -> None:
        self._kept: dict[object, deque] = {}
        self._pending: set = set()
        self._lock = threading.Lock()

    def configure(self, key, depth: int) -> None:
        """Keep the last ``depth`` messages of channel ``key`` (0: keep none)."""
        with self._lock:
            if depth > 0:
                self._kept[key] = deque(self._kept.get(key, ()), maxlen=depth)
            else:
                self._kept.pop(key, None)

    def depth(self, key) -> int:
        kept = self._kept.get(key)
        return 0 if kept is None else int(kept.maxlen or 0)

    def kept(self, key) -> list[tuple[bytes, int]]:
        with self._lock:
            return list(self._kept.get(key, ()))

    def subscribed(self, key) -> bool:
        """A client subscribed to ``key``: replay it at the next flush; True if there is
        anything to replay."""
        with self._lock:
            if key not in self._kept:
                return False
            self._pending.add(key)
            return bool(self._kept[key])

    def pending(self) -> bool:
        return bool(self._pending)

    def message(self, key, data: bytes, log_time: int, send: Callable[[object, bytes, int], None]) -> None:
        """A new message on channel ``key``: replay what a new client is owed, send it, keep it."""
        with self._lock:
            owed = self._take(key)
            kept = self._kept.get(key)
            if kept is not None:
                kept.append((data, log_time))
        for d, t in owed:
            send(key, d, t)
        send(key, data, log_time)

    def flush(self, send: Callable[[object, bytes, int], None]) -> int:
        """Replay every pending channel; returns the number of messages sent."""
        with self._lock:
            owed = [(key, self._take(key)) for key in list(self._pending)]
        n = 0
        for key, msgs in owed:
            for d, t in msgs:
                send(key, d, t)
                n += 1
        return n

    def _take(self, key) -> list[tuple[bytes, int]]:
        if key not in self._pending:
            return []
        self._pending.discard(key)
        return list(self._kept.get(key, ()))


# ---------------------------------------------------------------------------------------------
# Derived values

# A CDR message whose first field is a std_msgs/Header: encapsulation (4 bytes), then the stamp.
_CDR_LE = b"\x00\x01"


def header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` in ns of a serialized message that starts with a Header (little-endian
    CDR, as every herd node writes), without deserializing it; None for anything else."""
    if len(data) < 12 or data[:2] != _CDR_LE:
        return None
    sec, nsec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nsec



class GridGeodesic:
    """Shortest free-space distance to the goal over a blocked-cell raster (8-connected, cell
    centres, px): the flock's way around the obstacles as the map shows it. The planner's own
    geodesic distance (its roadmap's) is not on any topic; this is the map's.

    A raster wider than ``max_cells`` is first coarsened by an integer factor (a coarse cell is
    blocked when any of its cells is): the 250 x 250 px map becomes 125 x 125 cells of 2 px, which
    takes ~5 ms instead of ~100 ms and moves the distance by about 1 %."""

    def __init__(self, blocked: np.ndarray, resolution: float, origin, goal, max_cells: int = 128) -> None:
        blocked = np.asarray(blocked) != 0
        factor = max(1, -(-max(blocked.shape) // max_cells))
        if factor > 1:
            r, c = blocked.shape
            padded = np.ones((-(-r // factor) * factor, -(-c // factor) * factor), dtype=bool)
            padded[:r, :c] = blocked
            blocked = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor).any(axis=(1, 3))
            resolution = float(resolution) * factor
        rows, cols = blocked.shape
        self.resolution = float(resolution)
        self.origin = np.asarray(origin, dtype=np.float64).reshape(2)
        self.shape = (rows, cols)
        free = ~blocked
        idx = np.arange(rows * cols).reshape(rows, cols)
        src, dst, w = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            a = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
            if dr and dc:  # no corner cutting: both side cells free
                a &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
            s = idx[r0:r1, c0:c1][a]
            d = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][a]
            cost = math.hypot(dr, dc) * self.resolution
            src += [s, d]
            dst += [d, s]
            w += [np.full(s.size, cost), np.full(s.size, cost)]
        n = rows * cols
        graph = coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
        goal_cell = self._nearest_free(free, self.cell(goal))
        if goal_cell is None:
            self.distance = np.full((rows, cols), np.inf)
        else:
            self.distance = dijkstra(graph, directed=False, indices=int(idx[goal_cell])).reshape(rows, cols)
        self._free = free

    def cell(self, xy) -> tuple[int, int]:
        p = (np.asarray(xy, dtype=np.float64).reshape(2) - self.origin) / self.resolution
        return (int(np.clip(np.floor(p[1]), 0, self.shape[0] - 1)), int(np.clip(np.floor(p[0]), 0, self.shape[1] - 1)))

    @staticmethod
    def _nearest_free(free: np.ndarray, cell: tuple[int, int], reach: int = 8):
        r, c = cell
        if free[r, c]:
            return cell
        best = None
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < free.shape[0] and 0 <= cc < free.shape[1] and free[rr, cc]:
                    d = dr * dr + dc * dc
                    if best is None or d < best[0]:
                        best = (d, (rr, cc))
        return None if best is None else best[1]

    def at(self, xy) -> float:
        """Distance (px) from the cell of ``xy`` (or the nearest free one) to the goal; NaN if
        none is reachable."""
        cell = self._nearest_free(self._free, self.cell(xy))
        if cell is None:
            return math.nan
        d = float(self.distance[cell])
        return d if math.isfinite(d) else math.nan


def flock_metrics(sheep_xy: np.ndarray, shepherd_xy, goal=None, geodesic: GridGeodesic | None = None) -> dict:
    """The layout's plotted values for one state (px); the definitions are the episode's
    (:func:`herd_sim.episode.flock_centre`, :func:`herd_sim.episode.flock_radius`)."""
    sheep_xy = np.asarray(sheep_xy, dtype=np.float64).reshape(-1, 2)
    if sheep_xy.shape[0] == 0:
        return {"flock_radius_px": math.nan, "shepherd_flock_distance_px": math.nan,
                "goal_distance_px": math.nan, "geodesic_distance_px": math.nan}
    centre = flock_centre(sheep_xy)
    dog = np.asarray(shepherd_xy, dtype=np.float64).reshape(2)
    out = {"flock_radius_px": float(flock_radius(sheep_xy)),
           "shepherd_flock_distance_px": float(np.linalg.norm(dog - centre)),
           "goal_distance_px": math.nan, "geodesic_distance_px": math.nan}
    if goal is not None:
        out["goal_distance_px"] = float(np.linalg.norm(centre - np.asarray(goal, dtype=np.float64).reshape(2)))
    if geodesic is not None:
        out["geodesic_distance_px"] = geodesic.at(centre)
    return out


def json_number(x: float):
    """JSON has no NaN: None (null) instead, which Foxglove's plots skip."""
    return None if x is None or not math.isfinite(x) else x


class Trail:
    """A bounded polyline of one episode's positions (the last ``max_points``)."""

    def __init__(self, max_points: int = 5000) -> None:
        self.points: deque = deque(maxlen=max_points)

    def add(self, xy) -> None:
        p = (float(xy[0]), float(xy[1]))
        if not self.points or self.points[-1] != p:
            self.points.append(p)

    def clear(self) -> None:
        self.points.clear()


# ---------------------------------------------------------------------------------------------
# Layout files


def path_topic(path: str) -> str:
    """The topic of a Foxglove message path (``/herd/episode.values[:]...`` -> ``/herd/episode``;
    ROS topic names hold no '.')."""
    return path.split(".", 1)[0].split("{", 1)[0].split("[", 1)[0]


_TOPIC_KEYS = ("topicPath", "imageTopic", "cameraTopic", "topic", "value")


def layout_topics(layout: dict) -> set[str]:
    """Every topic a Foxglove layout names: 3D panels' ``topics`` keys, image topics, message
    paths of plots, tables and raw-message panels."""
    found: set[str] = set()

    def walk(node, key=None):
        if isinstance(node, dict):
            for k, v in node.items():
                if k == "topics" and isinstance(v, dict):
                    found.update(t for t in v if t.startswith("/"))
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and key in _TOPIC_KEYS and node.startswith("/"):
            found.add(path_topic(node))

    walk(layout.get("configById", {}))
    return found


def herd_topics(namespace: str = "/herd", constants: Iterable[tuple[str, str]] | None = None) -> set[str]:
    """Absolute names of every topic :mod:`herd_sim.topics` declares (services excluded)."""
    from herd_sim import topics as t

    if constants is None:
        constants = [(k, v) for k, v in vars(t).items() if k.isupper() and isinstance(v, str) and k != "NAMESPACE"]
    out = set()
    for k, v in constants:
        if k.endswith("_SERVICE"):
            continue
        out.add(t.absolute(v, namespace))
    return out

