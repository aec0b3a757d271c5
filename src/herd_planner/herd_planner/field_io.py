"""A geodesic field <-> what the planner node publishes (herd_sim.planning's wire format).

No rclpy; the message classes are imported only by :func:`field_messages`. The planner node calls
:func:`field_messages` for each (map, goal); a controller turns the :class:`herd_sim.planning.PlannerField`
its node received back into a :class:`~herd_planner.geodesic.GeodesicField` with
:func:`field_from_published` (given the FreeSpace of the same raster, which it holds: the ``map``)
and queries it locally, bit for bit as the planner's own field (``GeodesicField.from_tables``).

Encoding (exact: every float64 of the tables travels as the same float64, or is a copy of a
chain entry that travels so): a lattice point's first path point and remaining distance are, for
almost every point, its anchor node's coordinates and geodesic distance, and its sub-goal is a
chain vertex; so the lattice cloud carries indices into the chain, and the few rows that are not
such copies (via points and their sub-goals) travel by value. :func:`encode` checks every row
bit for bit and sends by value whatever its indices would not reproduce.

- ``lattice`` (``rows x cols``): ``status`` (INT8), ``via`` (UINT8), ``node`` (INT16: the anchor
  node, -1 none), ``sub_node`` (INT16: the chain vertex that is the sub-goal, -1 none): 6 bytes
  a lattice point;
- ``chain`` (``N + 1``, the goal last): ``x``, ``y``, ``distance`` (FLOAT64), ``pred`` (INT32);
- ``explicit`` (``K`` rows): ``index`` (INT32, the lattice point), ``first_x``, ``first_y``,
  ``rest``, ``sub_x``, ``sub_y`` (FLOAT64): the rows given by value.

Reconstruction: ``node < 0``: first NaN, rest inf, sub NaN (blocked / unreachable); else first =
chain[node] (x, y), rest = chain[node].distance, sub = chain[sub_node] (x, y); then the explicit
rows overwrite theirs.

Info values: ``key`` (:func:`field_key`), ``raster``, ``goal_x``, ``goal_y``, the lattice's
``rows``, ``cols``, ``origin_x``, ``origin_y``, ``resolution``, the free space's ``width``,
``height``, ``clearance``, ``nodes`` (N), ``explicit`` (K), ``build_s``, and ``param.<name>``
for every PlannerParams field (floats as Python reprs: exact).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from herd_planner.geodesic import FieldTables, GeodesicField
from herd_planner.params import SPECS, PlannerParams
from herd_planner.roadmap import FreeSpace

LATTICE_COLUMNS = (("status", "i1"), ("via", "u1"), ("node", "<i2"), ("sub_node", "<i2"))
CHAIN_COLUMNS = (("x", "<f8"), ("y", "<f8"), ("distance", "<f8"), ("pred", "<i4"))
EXPLICIT_COLUMNS = (("index", "<i4"), ("first_x", "<f8"), ("first_y", "<f8"), ("rest", "<f8"), ("sub_x", "<f8"),
                    ("sub_y", "<f8"))
MAX_CHAIN = 2 ** 15 - 1  # INT16 node indices (PlannerParams.n_nodes <= 20000)

CACHE_ONLY = ("field_cache",)
"""PlannerParams fields that do not change a field (not in its key, not compared)."""


def field_params(params: PlannerParams) -> dict:
    """The parameters a field depends on: every PlannerParams field but :data:`CACHE_ONLY`."""
    return {k: v for k, v in dataclasses.asdict(params).items() if k not in CACHE_ONLY}


def params_differences(a: PlannerParams, b: PlannerParams) -> dict:
    """{name: (a's value, b's value)} for the field-relevant parameters that differ."""
    fa, fb = field_params(a), field_params(b)
    return {k: (fa[k], fb[k]) for k in fa if fa[k] != fb[k]}


def field_key(raster: str, goal, params: PlannerParams) -> str:
    """Names the field of (raster, goal, parameters): a hash of the raster's key, the goal's exact
    float64 bytes and the field-relevant parameters."""
    h = hashlib.sha1(raster.encode())
    h.update(np.asarray(goal, dtype="<f8").reshape(2).tobytes())
    h.update(repr(sorted(field_params(params).items())).encode())
    return h.hexdigest()


def params_from_info(info: dict) -> PlannerParams:
    """The PlannerParams of a field's info values (ValueError when missing or invalid)."""
    values = {}
    for f in dataclasses.fields(PlannerParams):
        raw = info.get(f"param.{f.name}")
        if raw is None:
            raise ValueError(f"planner field info has no param.{f.name}")
        values[f.name] = int(raw) if SPECS[f.name].integer else float(raw)
    return PlannerParams(**values)


# -- encoding -----------------------------------------------------------------------------------
def _same_bits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise: the same float64 bit pattern (NaN payloads and signed zeros included)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64) == np.ascontiguousarray(b, dtype=np.float64).view(np.uint64)


def _reconstruct(node, sub_node, nodes, distance):
    m = node.shape[0]
    first = np.full((m, 2), np.nan)
    rest = np.full(m, np.inf)
    sub = np.full((m, 2), np.nan)
    has = node >= 0
    first[has] = nodes[node[has]]
    rest[has] = distance[node[has]]
    hs = sub_node >= 0
    sub[hs] = nodes[sub_node[hs]]
    return first, rest, sub


def _sub_nodes(t: FieldTables) -> np.ndarray:
    """Per lattice point the chain vertex (walking from its anchor) equal to its sub-goal, else -1."""
    out = np.full(t.node.shape[0], -1, dtype=np.int64)
    cand = np.asarray(t.node, dtype=np.int64).copy()
    todo = np.flatnonzero(cand >= 0)
    for _ in range(t.nodes.shape[0] + 1):
        if todo.size == 0:
            break
        v = cand[todo]
        hit = _same_bits(t.nodes[v], t.sub[todo]).all(axis=1)
        out[todo[hit]] = v[hit]
        todo = todo[~hit]
        nxt = t.pred[cand[todo]]
        ok = nxt >= 0
        todo = todo[ok]
        cand[todo] = nxt[ok]
    return out


def encode(t: FieldTables) -> tuple[list, list, list]:
    """(lattice, chain, explicit) columns of ``t``: lists of (name, 1-D array) in wire dtypes."""
    n1 = t.nodes.shape[0]
    if n1 > MAX_CHAIN:
        raise ValueError(f"a chain of {n1} nodes does not fit INT16 indices (at most {MAX_CHAIN})")
    node = np.asarray(t.node, dtype=np.int64)
    sub_node = _sub_nodes(t)
    first, rest, sub = _reconstruct(node, sub_node, t.nodes, t.node_distance)
    exact = (_same_bits(first, t.first).all(axis=1) & _same_bits(rest, t.rest)
             & _same_bits(sub, t.sub).all(axis=1))
    idx = np.flatnonzero(~exact)
    lattice = [("status", t.status), ("via", t.via), ("node", node), ("sub_node", sub_node)]
    chain = [("x", t.nodes[:, 0]), ("y", t.nodes[:, 1]), ("distance", t.node_distance), ("pred", t.pred)]
    explicit = [("index", idx), ("first_x", t.first[idx, 0]), ("first_y", t.first[idx, 1]), ("rest", t.rest[idx]),
                ("sub_x", t.sub[idx, 0]), ("sub_y", t.sub[idx, 1])]

    def typed(cols, spec):
        return [(n, np.ascontiguousarray(c, dtype=dt)) for (n, c), (_, dt) in zip(cols, spec)]

    return typed(lattice, LATTICE_COLUMNS), typed(chain, CHAIN_COLUMNS), typed(explicit, EXPLICIT_COLUMNS)


def field_info(field: GeodesicField, raster: str, explicit: int | None = None) -> dict:
    """The info values of ``field`` built on raster ``raster`` (strings, exact)."""
    t = field.tables()
    info = {"key": field_key(raster, t.goal, t.params), "raster": raster,
            "goal_x": repr(float(t.goal[0])), "goal_y": repr(float(t.goal[1])),
            "rows": str(t.shape[0]), "cols": str(t.shape[1]),
            "origin_x": repr(float(t.origin[0])), "origin_y": repr(float(t.origin[1])),
            "resolution": repr(t.resolution), "width": repr(float(t.extent[0])), "height": repr(float(t.extent[1])),
            "clearance": repr(t.clearance), "nodes": str(t.nodes.shape[0] - 1), "build_s": f"{t.build_time_s:.6f}"}
    if explicit is not None:
        info["explicit"] = str(explicit)
    for k, v in dataclasses.asdict(t.params).items():
        info[f"param.{k}"] = repr(v)
    return info


def field_messages(field: GeodesicField, raster: str, stamp=None, extra: dict | None = None):
    """(lattice PointCloud2, chain PointCloud2, explicit PointCloud2, info DiagnosticStatus) of
    ``field`` (herd_sim.planning.FIELD_CLOUDS order, then the info)."""
    from herd_sim.planning import columns_cloud, info_message

    t = field.tables()
    lattice, chain, explicit = encode(t)
    info = field_info(field, raster, len(explicit[0][1]))
    info.update(extra or {})
    key = info["key"]
    rows, cols = t.shape
    return (columns_cloud(lattice, rows, cols, key, stamp), columns_cloud(chain, 1, len(chain[0][1]), key, stamp),
            columns_cloud(explicit, 1, len(explicit[0][1]), key, stamp), info_message(info))


# -- decoding -----------------------------------------------------------------------------------
def tables_from_published(published) -> FieldTables:
    """The FieldTables of a received :class:`herd_sim.planning.PlannerField` (ValueError when
    incomplete or inconsistent, or it carries an error)."""
    if published.error:
        raise ValueError(f"the planner has no field for this map and goal: {published.error}")
    info, clouds = published.info, published.clouds
    for part, spec in (("lattice", LATTICE_COLUMNS), ("chain", CHAIN_COLUMNS), ("explicit", EXPLICIT_COLUMNS)):
        missing = [n for n, _ in spec if n not in clouds.get(part, {})]
        if missing:
            raise ValueError(f"planner field {part} without column(s) {missing}")
    lat, ch, ex = clouds["lattice"], clouds["chain"], clouds["explicit"]
    rows, cols = int(info["rows"]), int(info["cols"])
    if tuple(published.shapes.get("lattice", ())) != (rows, cols):
        raise ValueError(f"planner field lattice is {published.shapes.get('lattice')}, its info says {(rows, cols)}")
    m, n1 = rows * cols, ch["x"].shape[0]
    node, sub_node = lat["node"].astype(np.int64), lat["sub_node"].astype(np.int64)
    index = ex["index"].astype(np.int64)
    if (node.min(initial=-1) < -1 or node.max(initial=-1) >= n1 or sub_node.min(initial=-1) < -1
            or sub_node.max(initial=-1) >= n1 or (index.size and (index.min() < 0 or index.max() >= m))):
        raise ValueError("planner field indices out of range")
    nodes = np.column_stack([ch["x"], ch["y"]]).astype(np.float64)
    distance = ch["distance"].astype(np.float64)
    first, rest, sub = _reconstruct(node, sub_node, nodes, distance)
    first[index] = np.column_stack([ex["first_x"], ex["first_y"]])
    rest[index] = ex["rest"]
    sub[index] = np.column_stack([ex["sub_x"], ex["sub_y"]])
    return FieldTables(
        goal=np.array([float(info["goal_x"]), float(info["goal_y"])]), params=params_from_info(info),
        clearance=float(info["clearance"]), resolution=float(info["resolution"]), shape=(rows, cols),
        origin=np.array([float(info["origin_x"]), float(info["origin_y"])]),
        extent=np.array([float(info["width"]), float(info["height"])]),
        first=first, rest=rest, sub=sub, status=lat["status"].astype(np.int8), node=node,
        via=lat["via"].astype(bool), nodes=nodes, node_distance=distance, pred=ch["pred"].astype(np.int64),
        build_time_s=float(info.get("build_s", 0.0)))


def field_from_published(published, free: FreeSpace) -> GeodesicField:
    """A read-only GeodesicField from a received PlannerField and the FreeSpace of its raster."""
    return GeodesicField.from_tables(tables_from_published(published), free)
