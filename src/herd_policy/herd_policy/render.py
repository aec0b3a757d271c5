"""The shepherd's local view: an 84 x 84 uint8 frame, as in the paper's Observation Space.

Geometry (world units are px, origin bottom-left, y up; the frame is a 1:1 crop, 1 frame pixel
= 1 world px):

- Let ``(ix, iy) = floor(shepherd)``. Frame pixel ``(row r, col c)`` shows the world cell
  ``x in [ix - 42 + c, ix - 41 + c)``, ``y in [iy + 42 - r, iy + 43 - r)``: row 0 is the top
  (highest y), the shepherd's own cell is pixel ``(42, 42)`` and the frame spans
  ``x in [ix - 42, ix + 42)``, ``y in [iy - 41, iy + 43)``.
- A world point ``(x, y)`` falls in pixel ``(iy + 42 - floor(y), floor(x) - ix + 42)``. For
  continuous drawing (the sheep circle, border intersections) the point's sub-pixel frame
  coordinates are ``u = x - ix + 41.5`` (column) and ``v = iy + 42.5 - y`` (row), pixel centres
  at integer ``(u, v)``.

What is drawn, in this order (later items overwrite earlier ones):

1. static: free space ``BACKGROUND``, the area outside the world ``OUTSIDE``, obstacles
   ``OBSTACLE`` (solid polygons). Pre-rendered once per world into a :class:`StaticLayer`
   padded by 42 px, then sliced; a cell is outside when its centre is outside the world
   rectangle, else obstacle when its centre is strictly inside an obstacle polygon (obstacle
   parts beyond the walls show as outside).
2. sheep ``SHEEP``, one of two representations:
   - ``"circle"``: a 1 px hollow circle, centre = sheep mean, radius = max sheep distance to
     the mean (at least ``min_circle_radius`` px so one sheep stays visible). When part of the
     ring is in the frame that part is drawn; when none of it is, a 3 x 3 mark (clipped to the
     frame) is drawn where the segment shepherd -> centre crosses the frame border.
   - ``"pixels"``: 3 x 3 px per sheep centred on its pixel (clipped at the frame edge); a sheep
     whose pixel is outside the frame is drawn as a 3 x 3 mark at the border crossing of the
     segment shepherd -> sheep.
3. sub-goal ``SUBGOAL``, 1 px; outside the frame: at the border crossing of shepherd -> sub-goal.
4. goal ``GOAL``, 1 px; outside the frame: at the border crossing of shepherd -> goal.
5. shepherd ``SHEPHERD``, 3 x 3 px at rows/cols 41..43.

"Border crossing" = the last pixel centre on the segment inside the frame: the segment in
``(u, v)`` is clipped to the box ``[0, 83]^2`` and the exit point rounded, so the mark is on
row 0 / row 83 / col 0 / col 83, on the side the point lies.

:class:`FrameStack` keeps the last 4 frames of B environments, ``(B, 4, 84, 84)``, oldest first.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from herd_sim.episode import flock_centre, flock_radius

FRAME = 84
"""Side of the local view in px."""
HALF = FRAME // 2
"""Index of the shepherd's pixel (row and column) and the static layer's padding in px."""

# Pixel values per class (uint8). Spread over the range so each class stays distinct after the
# network's /255 scaling; the draw order above resolves overlaps.
BACKGROUND = 0
"""Free space inside the world."""
OUTSIDE = 64
"""Cells outside the world rectangle (beyond the walls)."""
OBSTACLE = 96
"""Cells inside an obstacle polygon."""
SHEEP = 160
"""The sheep circle, sheep squares and their border marks."""
SUBGOAL = 200
"""The sub-goal pixel (the point on the available path used by the reward)."""
GOAL = 230
"""The final goal pixel (its centre; the goal radius is not drawn)."""
SHEPHERD = 255
"""The shepherd's 3 x 3 square at the centre."""

SHEEP_MODES = ("circle", "pixels")

_SHIFT = 8  # cv2 fixed-point bits for sub-pixel circle centres and radii
_ONE = 1 << _SHIFT
_CV_LIMIT = float(2**31 - 1) / _ONE / 2  # frame px: larger circle centres or radii overflow cv2's ints
_SQUARE = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])  # (9, 2) row/col offsets


def flock_circle(sheep_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's sheep circle: centre ``(..., 2)`` = mean of ``sheep_pos (..., N, 2)`` px and
    radius ``(...)`` = largest sheep distance to that centre, px (herd_sim's definitions)."""
    sheep_pos = np.asarray(sheep_pos, dtype=np.float64)
    return flock_centre(sheep_pos), flock_radius(sheep_pos)


@dataclass(frozen=True, eq=False)
class StaticLayer:
    """Obstacles and the outside of one world, rasterized once with a 42 px margin.

    Attributes:
        image: ``(ceil(H) + 84, ceil(W) + 84)`` uint8, row 0 = top. Entry ``[j, i]`` is the cell
            ``x in [i - 42, i - 41)``, ``y in [ceil(H) + 41 - j, ceil(H) + 42 - j)``.
        width_cells, height_cells: ``ceil(W)``, ``ceil(H)`` of the world, in px.
    """

    image: np.ndarray
    width_cells: int
    height_cells: int

    @staticmethod
    def from_world(world) -> "StaticLayer":
        """The layer of ``world`` (a ``herd_sim.world.World`` or anything with ``occupancy``):
        a cell is an obstacle when its centre is not free (``World.occupancy(1.0)``: within 0 px
        of an obstacle, so seams between the convex pieces of one obstacle are filled too). This
        is exactly the raster the simulator publishes on ``map``, so views rendered in-process
        and behind ROS are identical."""
        return StaticLayer.from_occupancy(world.occupancy(1.0))

    @staticmethod
    def from_occupancy(blocked: np.ndarray) -> "StaticLayer":
        """The layer of a 1 px-per-cell blocked raster ``(rows, cols)`` (row 0 at y = 0, nonzero =
        obstacle), i.e. what the ``map`` OccupancyGrid carries (``World.occupancy(1.0)``)."""
        blocked = np.asarray(blocked)
        if blocked.ndim != 2 or min(blocked.shape) < 1:
            raise ValueError(f"blocked raster must be 2-D and non-empty, got shape {blocked.shape}")
        hc, wc = blocked.shape
        img = np.full((hc + 2 * HALF, wc + 2 * HALF), OUTSIDE, dtype=np.uint8)
        img[HALF:HALF + hc, HALF:HALF + wc] = np.where(blocked[::-1] != 0, OBSTACLE, BACKGROUND)
        img.setflags(write=False)
        return StaticLayer(img, wc, hc)

    def crop(self, cell_x: int, cell_y: int, out: np.ndarray) -> None:
        """Copy the 84 x 84 window whose pixel (42, 42) is the cell ``(cell_x, cell_y)`` into ``out``.

        The cell must be inside the world (``0 <= cell_x < width_cells``, same for y)."""
        top = self.height_cells - 1 - cell_y
        out[...] = self.image[top:top + FRAME, cell_x:cell_x + FRAME]


def _as_batch(a, shape_tail: tuple, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (B, {', '.join(map(str, shape_tail))}), got {a.shape}")
    return a


def _mark_pixels(uv: np.ndarray, start_uv: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Pixels ``(..., 2)`` (row, col) that mark points: the point's own pixel when inside the frame,
    else the border crossing of the segment ``start -> point``.

    ``uv (..., 2)`` are the points' frame coordinates, ``start_uv`` the shepherd's (broadcast),
    ``px (..., 2)`` the points' (row, col) pixels from the floor mapping.
    """
    inside = np.all((px >= 0) & (px < FRAME), axis=-1)
    d = uv - start_uv
    # Largest t in [0, 1] keeping start + t d in [0, FRAME-1]^2 (start is inside that box).
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = np.where(d > 0, (FRAME - 1 - start_uv) / d, np.inf)
        t_lo = np.where(d < 0, (0.0 - start_uv) / d, np.inf)
    t = np.minimum(np.min(np.minimum(t_hi, t_lo), axis=-1), 1.0)
    edge_uv = np.clip(np.rint(start_uv + t[..., None] * d), 0, FRAME - 1)
    edge_rc = edge_uv[..., ::-1].astype(np.int64)  # (u, v) -> (row, col)
    return np.where(inside[..., None], px, edge_rc)


def render_batch(layers: StaticLayer | Sequence[StaticLayer], shepherd_pos, sheep_pos, goal,
                 subgoal=None, sheep_mode: str = "circle", min_circle_radius: float = 1.0,
                 out: np.ndarray | None = None, centre_pos=None) -> np.ndarray:
    """Render B local views.

    Args:
        layers: one :class:`StaticLayer` shared by all environments or a sequence of B.
        shepherd_pos: ``(B, 2)`` px, inside the world (positions outside are clamped to the
            nearest inside cell for the crop).
        sheep_pos: ``(B, N, 2)`` px.
        goal: ``(B, 2)`` px, the final goal centre.
        subgoal: ``(B, 2)`` px or None; rows with NaN are not drawn.
        sheep_mode: one of :data:`SHEEP_MODES` (see the module docstring).
        min_circle_radius: px, the smallest circle radius drawn.
        out: optional ``(B, 84, 84)`` uint8 array to fill.
        centre_pos: ``(B, 2)`` px or None: the point the frame is centred on (its cell at pixel
            (42, 42), in place of the shepherd's; e.g. the flock centre). The shepherd is then a
            3 x 3 square at its own pixel, or a border mark as other points are; the border
            crossings are of segments from this point. None: the shepherd-centred view.

    Returns:
        ``(B, 84, 84)`` uint8 frames, row 0 = top.
    """
    if sheep_mode not in SHEEP_MODES:
        raise ValueError(f"sheep_mode must be one of {SHEEP_MODES}, got {sheep_mode!r}")
    shepherd = _as_batch(shepherd_pos, (2,), "shepherd_pos")
    b = shepherd.shape[0]
    sheep = np.asarray(sheep_pos, dtype=np.float64)
    if sheep.ndim != 3 or sheep.shape[0] != b or sheep.shape[2] != 2 or sheep.shape[1] < 1:
        raise ValueError(f"sheep_pos must have shape ({b}, N>=1, 2), got {sheep.shape}")
    goal = _as_batch(goal, (2,), "goal")
    if goal.shape[0] != b:
        raise ValueError(f"goal must have shape ({b}, 2), got {goal.shape}")
    if isinstance(layers, StaticLayer):
        layers = [layers] * b
    elif len(layers) != b:
        raise ValueError(f"need 1 or {b} static layers, got {len(layers)}")
    if out is None:
        out = np.empty((b, FRAME, FRAME), dtype=np.uint8)
    elif out.shape != (b, FRAME, FRAME) or out.dtype != np.uint8:
        raise ValueError(f"out must be a ({b}, {FRAME}, {FRAME}) uint8 array, got {out.shape} {out.dtype}")

    centre_of_frame = shepherd if centre_pos is None else _as_batch(centre_pos, (2,), "centre_pos")
    if centre_of_frame.shape[0] != b:
        raise ValueError(f"centre_pos must have shape ({b}, 2), got {centre_of_frame.shape}")
    # (B, 2) the centre's cell (ix, iy); clipped first so that a far-away centre clamps to the
    # nearest inside cell (an int64 cast of a float beyond 2**63 would wrap to the far side).
    cells = np.floor(np.clip(centre_of_frame, -1e18, 1e18)).astype(np.int64)
    for k, layer in enumerate(layers):
        cx = min(max(int(cells[k, 0]), 0), layer.width_cells - 1)
        cy = min(max(int(cells[k, 1]), 0), layer.height_cells - 1)
        cells[k] = (cx, cy)
        layer.crop(cx, cy, out[k])
    ix, iy = cells[:, 0].astype(np.float64), cells[:, 1].astype(np.float64)

    def to_uv(p):  # (B, ..., 2) world px -> frame (u, v)
        shape = (b,) + (1,) * (p.ndim - 2)
        return np.stack([p[..., 0] - ix.reshape(shape) + (HALF - 0.5),
                         iy.reshape(shape) + (HALF + 0.5) - p[..., 1]], axis=-1)

    def to_px(p):  # (B, ..., 2) world px -> (row, col) via the floor mapping
        shape = (b,) + (1,) * (p.ndim - 2)
        col = np.floor(p[..., 0]) - ix.reshape(shape) + HALF
        row = iy.reshape(shape) + HALF - np.floor(p[..., 1])
        return np.stack([row, col], axis=-1).astype(np.int64)

    start_uv = to_uv(centre_of_frame)  # (B, 2): where the border marks' segments start
    env = np.arange(b)

    # -- sheep ---------------------------------------------------------------------------
    if sheep_mode == "pixels":
        marks = _mark_pixels(to_uv(sheep), start_uv[:, None, :], to_px(sheep))  # (B, N, 2)
        _draw_squares(out, env[:, None], marks, SHEEP)
    else:
        centre, radius = flock_circle(sheep)
        radius = np.maximum(radius, min_circle_radius)
        c_uv = to_uv(centre)
        # Some ring point lies in the box of pixel centres [0, 83]^2 iff the nearest box point is
        # within r and the farthest box corner at least r away; cv2 then draws a pixel there.
        nearest = np.clip(c_uv, 0.0, FRAME - 1.0)
        d_near = np.linalg.norm(c_uv - nearest, axis=1)
        far = np.where(c_uv > (FRAME - 1) / 2.0, 0.0, FRAME - 1.0)
        d_far = np.linalg.norm(c_uv - far, axis=1)
        visible = (d_near <= radius) & (d_far >= radius)
        for k in np.flatnonzero(visible):
            if max(abs(c_uv[k, 0]), abs(c_uv[k, 1]), radius[k]) < _CV_LIMIT:
                cv2.circle(out[k], (int(round(c_uv[k, 0] * _ONE)), int(round(c_uv[k, 1] * _ONE))),
                           int(round(radius[k] * _ONE)), SHEEP, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT)
            else:
                _draw_ring(out[k], c_uv[k], radius[k], SHEEP)
        hidden = np.flatnonzero(~visible)
        if hidden.size:
            marks = _mark_pixels(c_uv[hidden], start_uv[hidden], to_px(centre)[hidden])  # (M, 2)
            _draw_squares(out, hidden[:, None], marks[:, None, :], SHEEP)

    # -- sub-goal and goal: 1 px each (one vectorized pass for both) ----------------------
    points, drawn = [goal], [np.ones(b, dtype=bool)]
    if subgoal is not None:
        sub = _as_batch(subgoal, (2,), "subgoal")
        if sub.shape[0] != b:
            raise ValueError(f"subgoal must have shape ({b}, 2), got {sub.shape}")
        ok = np.all(np.isfinite(sub), axis=1)
        points.insert(0, np.where(ok[:, None], sub, shepherd))  # NaN rows: not drawn
        drawn.insert(0, ok)
    pts = np.stack(points, axis=1)  # (B, P, 2): [subgoal,] goal
    rc = _mark_pixels(to_uv(pts), start_uv[:, None, :], to_px(pts))
    for k, value in enumerate([SUBGOAL, GOAL][-len(points):]):
        ok = drawn[k]
        out[env[ok], rc[ok, k, 0], rc[ok, k, 1]] = value

    # -- shepherd --------------------------------------------------------------------------
    if centre_pos is None:
        out[:, HALF - 1:HALF + 2, HALF - 1:HALF + 2] = SHEPHERD
    else:
        marks = _mark_pixels(to_uv(shepherd), start_uv, to_px(shepherd))  # (B, 2)
        _draw_squares(out, env[:, None], marks[:, None, :], SHEPHERD)
    return out


def _draw_ring(frame: np.ndarray, centre_uv: np.ndarray, radius: float, value: int) -> None:
    """A ring too large for cv2's fixed-point ints (a flock spread over millions of px): the pixels
    whose centres are within half a px of it, and at least the one nearest to it."""
    v, u = np.mgrid[0:FRAME, 0:FRAME].astype(np.float64)
    off = np.abs(np.hypot(u - centre_uv[0], v - centre_uv[1]) - radius)
    ring = off <= 0.5
    ring.ravel()[np.argmin(off)] = True
    frame[ring] = value


def _draw_squares(out: np.ndarray, env: np.ndarray, rc: np.ndarray, value: int) -> None:
    """Set 3 x 3 squares centred on ``rc (B', M, 2)`` (row, col) in ``out[env]``, clipped to the frame."""
    rows = np.clip(rc[..., None, 0] + _SQUARE[:, 0], 0, FRAME - 1)  # (B', M, 9)
    cols = np.clip(rc[..., None, 1] + _SQUARE[:, 1], 0, FRAME - 1)
    out[np.broadcast_to(env[..., None], rows.shape), rows, cols] = value


def render(layer: StaticLayer, shepherd_pos, sheep_pos, goal, subgoal=None,
           sheep_mode: str = "circle", min_circle_radius: float = 1.0) -> np.ndarray:
    """One local view ``(84, 84)`` uint8: :func:`render_batch` with B = 1.

    ``shepherd_pos (2,)``, ``sheep_pos (N, 2)``, ``goal (2,)``, ``subgoal (2,)`` or None, px."""
    sub = None if subgoal is None else np.asarray(subgoal, dtype=np.float64).reshape(1, 2)
    return render_batch(layer, np.asarray(shepherd_pos, dtype=np.float64).reshape(1, 2),
                        np.asarray(sheep_pos, dtype=np.float64)[None], np.asarray(goal, dtype=np.float64).reshape(1, 2),
                        sub, sheep_mode, min_circle_radius)[0]


class FrameStack:
    """The last ``depth`` frames of B environments, oldest first: ``(B, depth, 84, 84)`` uint8.

    ``reset`` fills every slot of the chosen environments with their first frame (the usual
    frame-stack start); ``push`` shifts in one new frame per environment. Both return a copy.
    """

    def __init__(self, batch: int, depth: int = 4, frame_shape: tuple[int, int] = (FRAME, FRAME)):
        if batch < 1 or depth < 1:
            raise ValueError(f"batch and depth must be >= 1, got batch={batch}, depth={depth}")
        self.depth = depth
        self._buf = np.zeros((batch, depth) + tuple(frame_shape), dtype=np.uint8)

    @property
    def batch(self) -> int:
        return self._buf.shape[0]

    def reset(self, frames: np.ndarray, envs=None) -> np.ndarray:
        """Fill all slots of ``envs`` (indices or a bool mask; None = all) with ``frames``.

        ``frames`` is ``(B, 84, 84)`` (rows of the other environments are ignored) or
        ``(len(envs), 84, 84)``. Returns the stacked observation ``(B, depth, 84, 84)``."""
        frames = np.asarray(frames, dtype=np.uint8)
        sel = np.arange(self.batch) if envs is None else np.arange(self.batch)[envs]
        src = frames[sel] if frames.ndim == 3 and frames.shape[0] == self.batch else frames
        if src.shape != (len(sel),) + self._buf.shape[2:]:
            raise ValueError(f"reset frames must be ({len(sel)} or {self.batch}, 84, 84), got {frames.shape}")
        self._buf[sel] = src[:, None]
        return self._buf.copy()

    def push(self, frames: np.ndarray) -> np.ndarray:
        """Append ``frames (B, 84, 84)`` as the newest slot; returns ``(B, depth, 84, 84)``."""
        frames = np.asarray(frames, dtype=np.uint8)
        if frames.shape != (self.batch,) + self._buf.shape[2:]:
            raise ValueError(f"push frames must be {(self.batch,) + self._buf.shape[2:]}, got {frames.shape}")
        self._buf[:, :-1] = self._buf[:, 1:].copy()
        self._buf[:, -1] = frames
        return self._buf.copy()

    def observation(self) -> np.ndarray:
        """The current stacks ``(B, depth, 84, 84)`` (a copy)."""
        return self._buf.copy()
