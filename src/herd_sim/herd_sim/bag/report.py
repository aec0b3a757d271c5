"""The paper's per-episode metrics from a bag alone (no rclpy, no ROS graph).

:func:`report_bag` reads a herd bag (as written by ``record``) and returns a
:class:`BagReport`: one :class:`EpisodeReport` per episode found in it, each computed from the
recorded *state topics* (never copied from the simulator's summary):

- ``success``: every sheep strictly inside the goal circle at the episode's last recorded state
  (goal centre from ``goal``, radius from the ``episode`` start status ``goal_radius``, px);
- ``steps``: completion time in simulation steps, ``(last state stamp - first state stamp) / dt``
  (``dt`` in s from the ``episode`` status, else the default 0.05 s);
- ``shepherd_path_m``: length of the polyline through the recorded shepherd poses, m;
- ``flock_path_m``: length of the polyline through the recorded flock centres (mean sheep
  position), m.

Positions are world units (px) as published; metres = px / ``px_per_m`` (default 5 px per m).
These are the definitions of :mod:`herd_sim.episode`: the simulator samples its path lengths at
the states it publishes (every decision and the final state), so a complete bag gives the
simulator's numbers.  Where the simulator's end-of-episode summary (``episode`` topic) is in the
bag its values are kept next to the computed ones and compared (:attr:`EpisodeReport.agrees`).

Episodes are split by stamps: the simulator publishes ``goal`` (latched) with the stamp of each
episode's first state, and stamps keep increasing across episodes, so episode k holds the states
with ``goal_k.stamp <= stamp < goal_{k+1}.stamp``.  Without ``goal`` messages the ``episode``
start statuses split the states by publish time (an episode's first state is published after its
'running' status); with neither, the whole bag is one episode.

Topics read (under ``namespace``, default ``/herd``): ``sheep`` (PoseArray; ``sheep/state``
PointCloud2 when absent), ``shepherd`` (PoseStamped; ``shepherd/odom`` when absent), ``goal``,
``map``, ``episode``.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from herd_sim.params import WorldParams

from .errors import BagCorruptError, BagError, BagTruncatedError
from .reader import iter_messages, open_bag, resolve_bag_path, salvage

#: Summary path lengths are printed with 6 decimals (m); this is what "agrees" tolerates.
PATH_TOLERANCE_M = 1e-6


class NoStatesError(BagError):
    """The bag is readable but holds no herd state messages (nothing to report)."""


# ---------------------------------------------------------------------------------------------
# results


@dataclass
class EpisodeReport:
    """Metrics of one episode of a bag.

    Attributes:
        index: position of the episode in the bag (0-based).
        episode: the simulator's episode index (``episode`` status), else ``index``.
        scenario, seed: from the ``episode`` status (``None`` when the bag has none).
        status: the summary's status; without a summary ``"success"`` when the last state is in
            the goal, ``"unfinished"`` when not, ``"unknown"`` when the goal is not known.
        success: computed (see module doc); ``None`` without goal centre or radius.
        steps: computed completion time in steps.
        shepherd_path_m, flock_path_m: computed path lengths, m.
        first_stamp_ns, last_stamp_ns: stamps of the first and last recorded state, ns.
        states: number of distinct state stamps recorded.
        dt: simulation step, s.  goal: ``(2,)`` px or ``None``.  goal_radius: px or ``None``.
        summary: the simulator's end-of-episode values (parsed), ``None`` when not recorded.
        agrees: computed metrics equal the summary's (success, steps exactly; paths within
            ``PATH_TOLERANCE_M``); ``None`` without a summary.
        disagreements: one line per differing metric.
        shepherd_xy, centre_xy: ``(T, 2)`` trajectories, px.  sheep_final: ``(N, 2)`` px.
        grid: the episode's ``map`` OccupancyGrid message (or ``None``), for pictures.
    """

    index: int
    episode: int
    scenario: str | None
    seed: int | None
    status: str
    success: bool | None
    steps: int
    shepherd_path_m: float
    flock_path_m: float
    first_stamp_ns: int
    last_stamp_ns: int
    states: int
    dt: float
    goal: np.ndarray | None
    goal_radius: float | None
    summary: dict | None = None
    start: dict | None = None
    agrees: bool | None = None
    disagreements: list[str] = field(default_factory=list)
    shepherd_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    centre_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    sheep_final: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    grid: Any = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """JSON-ready metrics (no trajectories), summary values included."""
        return {
            "index": self.index, "episode": self.episode, "scenario": self.scenario,
            "seed": self.seed, "status": self.status, "success": self.success,
            "steps": self.steps, "shepherd_path_m": self.shepherd_path_m,
            "flock_path_m": self.flock_path_m, "first_stamp_ns": self.first_stamp_ns,
            "last_stamp_ns": self.last_stamp_ns, "states": self.states, "dt": self.dt,
            "goal": None if self.goal is None else [float(v) for v in self.goal],
            "goal_radius": self.goal_radius, "summary": self.summary,
            "agrees": self.agrees, "disagreements": list(self.disagreements)}


@dataclass
class BagReport:
    """All episodes of one bag, plus warnings (salvaged data, assumptions made).

    ``resent_states``: state messages whose stamp was already recorded (the lockstep simulator
    re-sends an unanswered state with the same stamp); only the first copy of a stamp counts.
    ``run_summary``: the simulator's final 'finished' status values, when recorded.
    """

    path: Path
    episodes: list[EpisodeReport]
    warnings: list[str] = field(default_factory=list)
    salvaged: bool = False
    run_summary: dict | None = None
    resent_states: int = 0

    def to_dict(self) -> dict:
        return {"bag": str(self.path), "salvaged": self.salvaged, "warnings": list(self.warnings),
                "run_summary": self.run_summary, "resent_states": self.resent_states,
                "episodes": [e.to_dict() for e in self.episodes]}


# ---------------------------------------------------------------------------------------------
# small pure helpers


def parse_value(text: str) -> Any:
    """A status value string as int, float or str (the simulator writes them with ``str``)."""
    for kind in (int, float):
        try:
            return kind(text)
        except (TypeError, ValueError):
            pass
    return text


def path_length_m(xy: np.ndarray, px_per_m: float) -> float:
    """Length of the polyline ``(T, 2)`` px in metres (0 for fewer than two points)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if xy.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1) / px_per_m))


def all_inside(sheep_xy: np.ndarray, goal: np.ndarray, radius: float) -> bool:
    """Every sheep ``(N, 2)`` strictly inside the circle ``goal (2,)``, ``radius`` (px)."""
    d2 = np.sum((np.asarray(sheep_xy, dtype=np.float64) - np.asarray(goal)) ** 2, axis=-1)
    return bool(np.all(d2 < radius ** 2))


def steps_between(first_ns: int, last_ns: int, dt: float) -> int:
    """Simulation steps between two stamps (ns) with step ``dt`` (s), rounded to the nearest."""
    return int(round((last_ns - first_ns) / (dt * 1e9)))


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _cloud_xy(msg) -> np.ndarray:
    """``(N, 2)`` positions of a ``sheep/state`` cloud (float64 x, y, vx, vy)."""
    from herd_sim.messages import sheep_from_cloud

    return sheep_from_cloud(msg)[0]


# ---------------------------------------------------------------------------------------------
# reading


@dataclass
class _Status:
    values: dict
    publish_ns: int


@dataclass
class _Record:
    """One episode as the ``episode`` topic tells it: a start status and maybe an end one."""

    start: _Status | None = None
    end: _Status | None = None

    @property
    def publish_ns(self) -> int:
        return (self.start or self.end).publish_ns


@dataclass
class _Contents:
    sheep: dict = field(default_factory=dict)  # stamp ns -> (N, 2) px
    shepherd: dict = field(default_factory=dict)  # stamp ns -> (2,) px
    state_publish_ns: dict = field(default_factory=dict)  # stamp ns -> earliest publish ns
    goals: list = field(default_factory=list)  # (stamp ns, (2,) px, publish ns)
    maps: list = field(default_factory=list)  # (stamp ns, OccupancyGrid)
    statuses: list = field(default_factory=list)  # _Status in bag order
    duplicates: int = 0


def _read(path: Path, namespace: str) -> _Contents:
    ns = namespace.rstrip("/")
    t = {name: f"{ns}/{name}" for name in ("sheep", "sheep/state", "shepherd", "shepherd/odom",
                                           "goal", "map", "episode")}
    index = open_bag(path)
    present = set(index.topics)
    sheep_topic = t["sheep"] if t["sheep"] in present else t["sheep/state"]
    dog_topic = t["shepherd"] if t["shepherd"] in present else t["shepherd/odom"]
    wanted = [sheep_topic, dog_topic, t["goal"], t["map"], t["episode"]]
    c = _Contents()
    for topic, msg, log_ns, pub_ns in iter_messages(path, wanted, decode="dynamic"):
        try:
            _take(c, t, sheep_topic, dog_topic, topic, msg, log_ns, pub_ns)
        except (ValueError, TypeError, AttributeError, IndexError, KeyError) as err:
            # a record of another type or layout than the herd topic's (e.g. a wrong schema)
            raise BagCorruptError(f"bag {str(path)!r}: message on {topic!r} at {log_ns} is not a herd "
                                  f"{index.topics[topic].type}: {type(err).__name__}: {err}") from None
    return c


def _take(c: _Contents, t: dict, sheep_topic: str, dog_topic: str, topic: str, msg, log_ns: int,
          pub_ns: int) -> None:
    """Add one decoded message of a herd topic to the contents."""
    pub_ns = pub_ns or log_ns
    if topic == sheep_topic or topic == dog_topic:
        stamp = _stamp_ns(msg.header)
        if topic == sheep_topic:
            xy = (np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=np.float64)
                  .reshape(-1, 2) if topic == t["sheep"] else _cloud_xy(msg))
            store = c.sheep
        else:
            pose = msg.pose.pose if topic == t["shepherd/odom"] else msg.pose
            xy = np.array([pose.position.x, pose.position.y], dtype=np.float64)
            store = c.shepherd
        if stamp in store:
            c.duplicates += 1
            return  # a re-sent state (same stamp, same content): the first copy counts
        store[stamp] = xy
        c.state_publish_ns[stamp] = min(pub_ns, c.state_publish_ns.get(stamp, pub_ns))
    elif topic == t["goal"]:
        c.goals.append((_stamp_ns(msg.header), np.array([msg.point.x, msg.point.y]), pub_ns))
    elif topic == t["map"]:
        c.maps.append((_stamp_ns(msg.header), msg))
    else:
        values = {kv.key: parse_value(kv.value) for kv in msg.values}
        c.statuses.append(_Status(values, pub_ns))


def _records(statuses: list[_Status]) -> tuple[list[_Record], dict | None]:
    """Pair start ('running') and end statuses in bag order; the 'finished' one separately."""
    records: list[_Record] = []
    finished = None
    for s in statuses:
        status = s.values.get("status")
        if status == "finished":
            finished = dict(s.values)
        elif status == "running":
            records.append(_Record(start=s))
        else:
            last = records[-1] if records else None
            same = (last is not None and last.end is None and last.start is not None
                    and last.start.values.get("episode") == s.values.get("episode")
                    and last.start.values.get("seed") == s.values.get("seed"))
            if same:
                last.end = s
            else:
                records.append(_Record(end=s))
    return records, finished


def _segments(c: _Contents,
              records: list[_Record]) -> list[tuple[int, _Record | None, tuple | None]]:
    """Episode boundaries: ``(first stamp ns, record or None, goal or None)`` in stamp order."""
    goals: dict[int, tuple] = {}
    for g in c.goals:
        goals.setdefault(g[0], g)  # a latched goal received twice keeps its first copy
    stamps = sorted(set(c.sheep) | set(c.shepherd))
    if goals:
        out = []
        used = -1
        for stamp in sorted(goals):
            goal = goals[stamp]
            # The start status published next to this goal: nearest publish time, in order.
            best = None
            for i in range(used + 1, len(records)):
                if records[i].start is None:
                    continue
                if best is None or (abs(records[i].publish_ns - goal[2])
                                    < abs(records[best].publish_ns - goal[2])):
                    best = i
            record = None
            if best is not None:
                record, used = records[best], best
            out.append((stamp, record, goal))
        if stamps and stamps[0] < out[0][0]:
            out.insert(0, (stamps[0], None, None))  # states before the first goal
        return out
    starts = [r for r in records if r.start is not None]
    if starts:
        out = []
        for r in starts:
            later = [s for s in stamps if c.state_publish_ns[s] >= r.start.publish_ns]
            if later:
                out.append((later[0], r, None))
        if out and stamps and stamps[0] < out[0][0]:
            out.insert(0, (stamps[0], None, None))
        if out:
            # publish-time order can only be trusted up to stamp order: keep them increasing
            return [seg for k, seg in enumerate(out) if k == 0 or seg[0] > out[k - 1][0]]
    return [(stamps[0] if stamps else 0, records[0] if len(records) == 1 else None, None)]


def _episode(index: int, first: int, end: int | None, record: _Record | None,
             goal: tuple | None, c: _Contents, px_per_m: float,
             warnings: list[str]) -> EpisodeReport | None:
    def inside(s):
        return s >= first and (end is None or s < end)

    sheep_stamps = sorted(s for s in c.sheep if inside(s))
    dog_stamps = sorted(s for s in c.shepherd if inside(s))
    stamps = sorted(set(sheep_stamps) | set(dog_stamps))
    start = dict(record.start.values) if record is not None and record.start else None
    summary = dict(record.end.values) if record is not None and record.end else None
    info = start or summary or {}
    number = info.get("episode") if isinstance(info.get("episode"), int) else index
    if not stamps:
        warnings.append(f"episode {number}: no states recorded; skipped")
        return None
    dt = info.get("dt")
    if not isinstance(dt, (int, float)) or not dt > 0:
        dt = WorldParams().dt
        warnings.append(f"episode {number}: no dt in the bag; assuming {dt} s per step")
    dt = float(dt)
    radius = info.get("goal_radius")
    radius = float(radius) if isinstance(radius, (int, float)) and radius > 0 else None
    goal_xy = None if goal is None else goal[1]
    shepherd_xy = np.array([c.shepherd[s] for s in dog_stamps]).reshape(-1, 2)
    centres = np.array([c.sheep[s].mean(axis=0) for s in sheep_stamps]).reshape(-1, 2)
    final = c.sheep[sheep_stamps[-1]] if sheep_stamps else np.zeros((0, 2))
    success = None
    if goal_xy is not None and radius is not None and sheep_stamps:
        success = all_inside(final, goal_xy, radius)
    steps = steps_between(stamps[0], stamps[-1], dt)
    if abs((stamps[-1] - stamps[0]) / (dt * 1e9) - steps) > 1e-3:
        warnings.append(f"episode {number}: state stamps are not whole steps of dt = {dt} s")
    # The map published with this episode (stamp = its first state), else the latest before.
    before = [m for m in c.maps if m[0] <= first]
    grid = (max(before, key=lambda m: m[0])[1] if before
            else min(c.maps, key=lambda m: m[0])[1] if c.maps else None)
    status = (str(summary["status"]) if summary and "status" in summary
              else {True: "success", False: "unfinished", None: "unknown"}[success])
    rep = EpisodeReport(
        index=index, episode=number, scenario=info.get("scenario"),
        seed=info.get("seed") if isinstance(info.get("seed"), int) else None, status=status,
        success=success, steps=steps, shepherd_path_m=path_length_m(shepherd_xy, px_per_m),
        flock_path_m=path_length_m(centres, px_per_m), first_stamp_ns=stamps[0],
        last_stamp_ns=stamps[-1], states=len(stamps), dt=dt, goal=goal_xy, goal_radius=radius,
        summary=summary, start=start, shepherd_xy=shepherd_xy, centre_xy=centres,
        sheep_final=final, grid=grid)
    if summary is not None:
        rep.disagreements = compare_with_summary(rep, summary)
        rep.agrees = not rep.disagreements
    return rep


def compare_with_summary(rep: EpisodeReport, summary: dict,
                         tolerance_m: float = PATH_TOLERANCE_M) -> list[str]:
    """Lines naming each computed metric that differs from the simulator's summary.

    ``success`` (where the bag gives goal and radius) and ``steps`` must be equal; path
    lengths (m) within ``tolerance_m``."""
    out = []
    if rep.success is not None and "status" in summary:
        said = summary["status"] == "success"
        if said != rep.success:
            out.append(f"success: bag {rep.success}, summary status {summary['status']!r}")
    if "steps" in summary and summary["steps"] != rep.steps:
        out.append(f"steps: bag {rep.steps}, summary {summary['steps']}")
    for key in ("shepherd_path_m", "flock_path_m"):
        if key in summary:
            said = summary[key]
            mine = getattr(rep, key)
            if not isinstance(said, (int, float)) or not abs(said - mine) <= tolerance_m:
                out.append(f"{key}: bag {mine:.6f}, summary {said}")
    return out


def report_bag(path: str | os.PathLike, *, namespace: str = "/herd",
               px_per_m: float | None = None, salvage_truncated: bool = True) -> BagReport:
    """Per-episode metrics of the bag at ``path`` (``.mcap`` file or bag directory).

    ``px_per_m``: world units per metre (default 5, the paper's).  A truncated bag (recorder
    killed) is salvaged into a temporary file when ``salvage_truncated``: its complete chunks
    are reported and a warning says so.  Raises BagNotFoundError, BagTruncatedError (nothing
    salvageable, or ``salvage_truncated`` false), BagCorruptError, other BagErrors for a file
    that is no readable ROS 2 bag, and NoStatesError when the bag holds no herd states.
    """
    ppm = float(px_per_m) if px_per_m is not None else WorldParams().px_per_m
    if not ppm > 0:
        raise ValueError(f"px_per_m must be positive, got {px_per_m}")
    src = resolve_bag_path(path)
    warnings: list[str] = []
    salvaged = False
    try:
        contents = _read(src, namespace)
    except BagTruncatedError as err:
        if not salvage_truncated:
            raise
        with tempfile.TemporaryDirectory(prefix="bag_report_") as tmp:
            fixed = Path(tmp) / "salvaged.mcap"
            found = salvage(src, fixed)
            if not found.messages:
                raise BagTruncatedError(f"{err}; no complete chunk could be salvaged") from None
            contents = _read(fixed, namespace)
        salvaged = True
        warnings.append(f"bag {str(src)!r} is truncated (was the recorder killed?): reporting the "
                        f"{found.messages} messages of its {found.chunks_kept} complete chunks; "
                        "the end of the recording is lost")
    if not contents.sheep and not contents.shepherd:
        ns = namespace.rstrip("/")
        raise NoStatesError(f"bag {str(src)!r} holds no herd states (no messages on {ns}/sheep, "
                       f"{ns}/sheep/state, {ns}/shepherd or {ns}/shepherd/odom)")
    records, finished = _records(contents.statuses)
    segments = _segments(contents, records)
    episodes = []
    for k, (first, record, goal) in enumerate(segments):
        end = segments[k + 1][0] if k + 1 < len(segments) else None
        rep = _episode(len(episodes), first, end, record, goal, contents, ppm, warnings)
        if rep is not None:
            episodes.append(rep)
    return BagReport(path=src, episodes=episodes, warnings=warnings, salvaged=salvaged,
                     run_summary=finished, resent_states=contents.duplicates)


# ---------------------------------------------------------------------------------------------
# pictures


def world_from_grid(grid, goal: Iterable[float] | None = None,
                    goal_radius: float | None = None):
    """A picture world from an OccupancyGrid: ``(World, blocked (rows, cols) uint8)``.

    The grid's extent (cells x resolution, px) is the world rectangle; the occupied (>= 50) and
    unknown cells are the obstacles, returned as the mask to draw (``plot_run(background=)``)
    because :class:`~herd_sim.world.World` holds convex polygons only.  Raises ValueError for
    a grid that is empty, inconsistent or not at the origin (0, 0).
    """
    from herd_sim.world import World

    rows, cols = int(grid.info.height), int(grid.info.width)
    data = np.asarray(grid.data, dtype=np.int16)
    if rows * cols == 0 or data.size != rows * cols:
        raise ValueError(f"occupancy grid of {rows} x {cols} cells carries {data.size} values")
    res = float(grid.info.resolution)
    if not res > 0:
        raise ValueError(f"occupancy grid resolution must be positive, got {res}")
    origin = (float(grid.info.origin.position.x), float(grid.info.origin.position.y))
    if origin != (0.0, 0.0):
        raise ValueError(f"occupancy grid origin must be (0, 0), got {origin}")
    blocked = ((data >= 50) | (data < 0)).reshape(rows, cols).astype(np.uint8)
    kwargs = {}
    if goal is not None:
        kwargs["goal"] = np.asarray(goal, dtype=np.float64)
    if goal_radius is not None:
        kwargs["goal_radius"] = float(goal_radius)
    return World(cols * res, rows * res, **kwargs), blocked


def world_from_bag(path: str | os.PathLike | BagReport, episode: int = 0, **kwargs):
    """``(World, blocked mask or None)`` to draw episode ``episode`` (position in the bag).

    ``path`` is a bag (read with :func:`report_bag`, ``kwargs`` passed on) or a report already
    made.  Without a usable ``map`` the world is the default 250 x 250 px square, no mask.
    """
    rep = path if isinstance(path, BagReport) else report_bag(path, **kwargs)
    if not 0 <= episode < len(rep.episodes):
        raise IndexError(f"bag {str(rep.path)!r} has {len(rep.episodes)} episodes, "
                         f"no episode {episode}")
    return _episode_world(rep.episodes[episode])


def _episode_world(ep: EpisodeReport):
    from herd_sim.world import World

    goal = ep.goal
    radius = ep.goal_radius
    if ep.grid is not None:
        try:
            return world_from_grid(ep.grid, goal, radius)
        except ValueError:
            pass
    size = WorldParams().size
    kwargs = {}
    if goal is not None:
        kwargs["goal"] = goal
    if radius is not None:
        kwargs["goal_radius"] = radius
    return World(size, size, **kwargs), None


def plot_episode(ep: EpisodeReport, path: str | os.PathLike, title: str | None = None) -> Path:
    """Write the paper-style PNG of one episode (shepherd path red, flock centre grey) on its
    map's occupied cells.  Raises ValueError when the file cannot be written."""
    from herd_sim.plot import plot_run

    world, blocked = _episode_world(ep)
    if title is None:
        parts = [f"episode {ep.episode}"]
        if ep.scenario is not None:
            parts.append(f"{ep.scenario} seed {ep.seed}")
        title = (" | ".join(parts) + f"\n{ep.status}, {ep.steps} steps, shepherd "
                 f"{ep.shepherd_path_m:.1f} m, flock centre {ep.flock_path_m:.1f} m")
    return plot_run(world, path, shepherd_xy=ep.shepherd_xy, centre_xy=ep.centre_xy,
                    sheep_xy=ep.sheep_final, title=title, background=blocked)


# ---------------------------------------------------------------------------------------------
# text


def format_table(report: BagReport) -> str:
    """The per-episode table ``bag_report`` prints (paths in m, time in steps)."""
    head = ("episode", "scenario", "seed", "status", "success", "steps", "shepherd m", "flock m",
            "summary agrees")
    rows = []
    for e in report.episodes:
        agree = {True: "yes", False: "no", None: "-"}[e.agrees]
        rows.append((str(e.episode), e.scenario or "-", "-" if e.seed is None else str(e.seed),
                     e.status, {True: "yes", False: "no", None: "-"}[e.success], str(e.steps),
                     f"{e.shepherd_path_m:.3f}", f"{e.flock_path_m:.3f}", agree))
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows]
    for e in report.episodes:
        for d in e.disagreements:
            lines.append(f"episode {e.episode}: {d}")
    return "\n".join(lines)
