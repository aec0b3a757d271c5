"""How a controller gets the planner node's product: the geodesic field of an episode's map and goal.

The planner node (herd_planner) publishes, for every new (map, goal), what its geodesic field's
queries read, latched; a controller node hands it to its controller at the episode's start, and
the controller answers its sub-goal / geodesic distance / milestone queries locally from it (the
same query code on the same float64 tables as in-process, so the answers are bit-identical). This
module is the part of that contract that herd_sim, below every planner and controller package,
owns: names and the wire format (which herd_planner fills in), the field as the controller node
receives it (:class:`PlannerField`), and the small interface a controller implements to take it
(:class:`PlannerFieldUser`). herd_sim knows nothing of what the columns mean.

Wire format (four latched topics, names in :mod:`herd_sim.topics`; :data:`FIELD_CLOUDS`):

- ``planner/field`` sensor_msgs/PointCloud2, organized ``rows x cols`` (one point per lattice
  point, row-major from the bottom row), little-endian, named integer/float columns: the
  lattice tables (``lattice``);
- ``planner/field/chain`` sensor_msgs/PointCloud2, ``1 x (N + 1)``: the roadmap chain (``chain``);
- ``planner/field/explicit`` sensor_msgs/PointCloud2, ``1 x K``: lattice rows given by value
  (``explicit``);
- ``planner/field/info`` diagnostic_msgs/DiagnosticStatus: ``key`` (names the field: a hash of
  the raster, the goal and the planner parameters), ``raster`` (:func:`raster_key` of the map it
  was built on), ``goal_x``/``goal_y`` (exact: Python float reprs), ``error`` ('' or why there is
  no field for this map and goal, level ERROR) and the planner's own values (parameters,
  geometry, timings).

The clouds carry the field's key as ``header.frame_id`` (they are tables, not points in a frame),
so a receiver pairs the messages of one field (:class:`FieldAssembler`).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

PLANNER_MODES = ("node", "inprocess")
"""A controller node's ``planner`` parameter: ``node`` = take the planner node's field (wait for it
at each episode start, bounded), ``inprocess`` = plan from the controller's own roadmap."""

FIELD_CLOUDS = ("lattice", "chain", "explicit")
"""The clouds of one field, in publishing order (topics: ``topics.PLANNER_FIELD``,
``PLANNER_FIELD_CHAIN``, ``PLANNER_FIELD_EXPLICIT``; the info ``PLANNER_FIELD_INFO`` goes last)."""

INFO_NAME = "herd/planner/field"
STATUS_NAME = "herd/controller/status"

# numpy dtype char -> sensor_msgs/PointField datatype (INT8=1 UINT8=2 INT16=3 UINT16=4 INT32=5
# UINT32=6 FLOAT32=7 FLOAT64=8)
_DATATYPES = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
_DTYPES = {v: k for k, v in _DATATYPES.items()}


def raster_key(blocked, resolution: float = 1.0, origin=(0.0, 0.0)) -> str:
    """Content hash of a blocked-cell raster ``(rows, cols)`` (nonzero = blocked), its cell size and
    origin: equal for the planner's and the controller's copy of the same ``map``."""
    b = np.asarray(blocked) != 0
    h = hashlib.sha1()
    h.update(np.asarray(b.shape, dtype="<i8").tobytes())
    h.update(np.asarray([resolution, *np.asarray(origin, dtype=np.float64).reshape(2)], dtype="<f8").tobytes())
    h.update(np.packbits(b).tobytes())
    return h.hexdigest()


def goal_key(goal) -> tuple[float, float]:
    g = np.asarray(goal, dtype=np.float64).reshape(2)
    return float(g[0]), float(g[1])


@dataclass(frozen=True, eq=False)
class PlannerField:
    """One published field as received: what the planner node computed for (raster, goal).

    ``clouds``: {cloud name (:data:`FIELD_CLOUDS`): {column name: 1-D array}}; ``shapes``: {cloud
    name: (height, width)}; ``info``: the info message's values (strings); ``error``: non-empty
    when the planner has no field for this map and goal (then there are no clouds)."""

    key: str
    raster: str
    goal: np.ndarray
    info: dict
    clouds: dict = field(default_factory=dict)
    shapes: dict = field(default_factory=dict)
    error: str = ""
    received: float = 0.0  # time.monotonic() when assembled

    def answers(self, raster: str, goal) -> bool:
        """Whether this is the field of ``raster`` (:func:`raster_key`) and ``goal``, exactly."""
        return self.raster == raster and goal_key(self.goal) == goal_key(goal)


@runtime_checkable
class PlannerFieldUser(Protocol):
    """A controller that can take the planner node's field instead of planning in-process.

    The host (the controller node's shell) calls ``use_planner_field(field, world)`` right before
    ``reset(world, ...)``: with the :class:`PlannerField` of the episode's map and goal, or with
    None (plan in-process: no field, or ``planner:=inprocess``). It returns '' when the controller
    will answer the episode's roadmap queries from that field, else why not (e.g. its planner
    parameters differ from the field's): it then plans in-process with its own parameters and the
    host counts a fallback. The field holds for that one episode (in-process callers never call
    this). ``needs_planner_field`` False (e.g. a rule on its lattice roadmap) means the host need
    not wait for a field."""

    @property
    def needs_planner_field(self) -> bool: ...

    def use_planner_field(self, field: PlannerField | None, world) -> str: ...


# -- messages -----------------------------------------------------------------------------------
def columns_cloud(columns: list[tuple[str, np.ndarray]], height: int, width: int, frame_id: str, stamp=None):
    """A sensor_msgs/PointCloud2 of named 1-D columns (each ``height * width`` values, packed in
    the given order, little-endian; float64 / int8..int32 / uint8..uint32)."""
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    n = int(height) * int(width)
    names, formats, offsets, fields, off = [], [], [], [], 0
    for name, col in columns:
        col = np.asarray(col)
        code = col.dtype.str[1:] if col.dtype != np.bool_ else "u1"
        if code not in _DATATYPES:
            raise ValueError(f"column {name}: dtype {col.dtype} has no PointField datatype")
        if col.shape != (n,):
            raise ValueError(f"column {name} has shape {col.shape}, expected ({n},)")
        names.append(name)
        formats.append("<" + code)
        offsets.append(off)
        fields.append(PointField(name=name, offset=off, datatype=_DATATYPES[code], count=1))
        off += np.dtype(code).itemsize
    rec = np.zeros(n, dtype=np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off}))
    for name, col in columns:
        rec[name] = col
    msg = PointCloud2(height=int(height), width=int(width), fields=fields, is_bigendian=False, point_step=off,
                      row_step=off * int(width), data=rec.tobytes(), is_dense=True)
    msg.header = Header(frame_id=frame_id)
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def cloud_columns(msg) -> dict[str, np.ndarray]:
    """Inverse of :func:`columns_cloud`: {name: ``(height * width,)`` array}; ValueError for a
    cloud whose layout does not add up."""
    n = int(msg.height) * int(msg.width)
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _DTYPES or f.count != 1:
            raise ValueError(f"field {f.name}: unsupported datatype {f.datatype} x {f.count}")
        names.append(f.name)
        formats.append((">" if msg.is_bigendian else "<") + _DTYPES[f.datatype])
        offsets.append(f.offset)
    step = int(msg.point_step)
    data = memoryview(msg.data).cast("B") if not isinstance(msg.data, (bytes, bytearray)) else msg.data
    if len(data) != n * step or (names and max(o + np.dtype(fm).itemsize for o, fm in zip(offsets, formats)) > step):
        raise ValueError(f"cloud of {msg.height} x {msg.width} points of {step} bytes carries {len(data)} bytes")
    rec = np.frombuffer(data, dtype=np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                              "itemsize": step}), count=n)
    return {name: np.ascontiguousarray(rec[name]).astype(rec[name].dtype.newbyteorder("="), copy=False)
            for name in names}


def info_message(values: dict, error: str = ""):
    """The ``planner/field/info`` DiagnosticStatus (level ERROR with a non-empty ``error``)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    values = dict(values, error=error)
    return DiagnosticStatus(level=bytes([2 if error else 0]), name=INFO_NAME, message=error or "field",
                            hardware_id="herd_planner",
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


class FieldAssembler:
    """Pairs the messages of one field by key; :meth:`add_info` and :meth:`add_cloud` each return
    the :class:`PlannerField` once all of it is in (an ``error`` info alone makes one), else None.
    ValueError for a malformed message."""

    def __init__(self, clouds: tuple = FIELD_CLOUDS, clock=time.monotonic):
        self._names = tuple(clouds)
        self._clock = clock
        self._info: dict | None = None
        self._clouds: dict[str, tuple[str, dict, tuple]] = {}
        self._done: str | None = None

    def add_info(self, values: dict) -> PlannerField | None:
        for k in ("key", "raster", "goal_x", "goal_y"):
            if k not in values:
                raise ValueError(f"planner field info without {k!r}")
        self._info = dict(values)
        return self._assemble()

    def add_cloud(self, name: str, msg) -> PlannerField | None:
        if name not in self._names:
            raise ValueError(f"unknown planner field cloud {name!r}; the field has {self._names}")
        self._clouds[name] = (msg.header.frame_id, cloud_columns(msg), (int(msg.height), int(msg.width)))
        return self._assemble()

    def _assemble(self) -> PlannerField | None:
        info = self._info
        if info is None:
            return None
        key = info["key"]
        goal = np.array([float(info["goal_x"]), float(info["goal_y"])])
        error = info.get("error", "")
        if error:
            if self._done == key:
                return None
            self._done = key
            return PlannerField(key, info["raster"], goal, info, error=error, received=self._clock())
        if self._done == key or any(n not in self._clouds or self._clouds[n][0] != key for n in self._names):
            return None
        self._done = key
        return PlannerField(key, info["raster"], goal, info, {n: self._clouds[n][1] for n in self._names},
                            {n: self._clouds[n][2] for n in self._names}, received=self._clock())


def controller_status(values: dict, message: str = ""):
    """The ``controller/status`` DiagnosticStatus of one episode (level WARN on a fallback)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    level = 1 if values.get("planner_source") == "fallback" else 0
    return DiagnosticStatus(level=bytes([level]), name=STATUS_NAME, message=message or str(values.get("planner_source", "")),
                            hardware_id="herd_sim", values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
