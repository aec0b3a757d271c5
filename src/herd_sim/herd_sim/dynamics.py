"""Flock and shepherd dynamics for B independent environments at once (B = 1 is a single env).

The specification (forces in the group simulator's force units, see ``herd_sim.params``):

For sheep i with position p, velocity v and neighbours N (other sheep within the view radius R):
- separation  ``(1/|N|) sum_j -(w_j k_sep) unit(p_j - p)``, with ``w_j = 1 - |p_j - p|^2 / R^2``;
- alignment   ``(1/|N|) sum_j (w_j k_ali) unit(unit(v_j) - unit(v))``;
- cohesion    ``k_coh |c - p|^2 / R^2 unit(c - p)``, c = the neighbours' mean position;
- obstacle    ``k_obs (1 - t / R) n`` for the first obstacle or wall hit at distance t < R along
  the heading ray, n its outward normal (the ray is sampled on the distance field);
- fear        ``k_fear (1 - |p - s| / R) unit(p - s)`` when the shepherd s is within R.
Fear claims the ``max_force`` budget first; obstacle, separation, alignment and cohesion, in that
order, fill what is left (each scaled down to fit). Damping ``-d v`` (v in m/s) is added outside
the budget. Acceleration = F / m, in m/s^2, times px_per_m. The shepherd gets the controller's
force (scaled down to ``shepherd.max_force`` if larger) plus its own damping.

Integration is semi-implicit Euler at dt: v += a dt, the sheep's speed is capped, p += v dt.
Contact: the motion is sampled at its midpoint and end; at the first sample closer than the
clearance to an obstacle or wall the agent is pushed out along the distance-field normal and the
normal velocity is reflected with the restitution; if that still fails (a corner) the agent stays
at its last valid sample. Agents therefore never end inside an obstacle or outside the world,
provided obstacles are at least twice as thick as one step of the shepherd (3.75 px by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from herd_sim import pair_kernel
from herd_sim.params import SimConfig
from herd_sim.world import GRID_PAD, World

# Bilinear interpolation of a 1-Lipschitz field on a 1 px grid errs by at most sqrt(2)/2 px:
# an interpolated distance above this floor proves the point is outside every obstacle.
CONTACT_FLOOR = 0.72
RAY_SAMPLES = 10
RAY_HIT_EPS = 0.5

# Implementation notes (the physics is the docstring's; this is only how it is laid out):
# - numpy's per-call cost (~0.3-1 us) dominates a single environment, per-element work dominates
#   64+ environments. Everything runs on agent-major planar arrays, x and y apart, environments
#   on the inner axis: per-agent (N, B), pairs [j, i, B] (trailing axes of length 2 or N are
#   numpy's slowest case: every broadcast then loops over 2 or N elements). Sums over the
#   neighbours j reduce the outer axis (row adds in one order whatever B is, so a batch equals
#   its single environments bit for bit), and masks are applied by multiplication where
#   np.where would branch per element.
# - The ray and contact passes interpolate distances only; normals are computed for the few
#   samples that need one (the ray's hit, the agents in contact), from the same differences.


@dataclass
class FlockState:
    """Positions (px) and velocities (px/s) of B environments with N sheep each."""

    sheep_pos: np.ndarray  # (B, N, 2)
    sheep_vel: np.ndarray  # (B, N, 2)
    shepherd_pos: np.ndarray  # (B, 2)
    shepherd_vel: np.ndarray  # (B, 2)

    def copy(self) -> "FlockState":
        return FlockState(self.sheep_pos.copy(), self.sheep_vel.copy(),
                          self.shepherd_pos.copy(), self.shepherd_vel.copy())

    @property
    def batch(self) -> int:
        return self.sheep_pos.shape[0]


@dataclass
class Behavior:
    """Per-environment behaviour coefficients, each ``(B,)``."""

    separation: np.ndarray
    alignment: np.ndarray
    cohesion: np.ndarray
    fear: np.ndarray

    @staticmethod
    def stack(items: list["Behavior"]) -> "Behavior":
        return Behavior(*(np.concatenate([getattr(b, f) for b in items])
                          for f in ("separation", "alignment", "cohesion", "fear")))


class DistanceFields:
    """Signed distance to obstacles and walls of B worlds, queried with bilinear interpolation.

    Holds each distinct ``World.distance_grid`` once (environments of one scene share it).
    Outside the padded grid the query clamps to its border (agents never get there).
    """

    def __init__(self, grids: list[np.ndarray], pad: int = GRID_PAD):
        if not grids:
            raise ValueError("DistanceFields needs at least one grid")
        shape = grids[0].shape
        distinct: dict[int, int] = {}
        bank = []
        index = []
        for g in grids:
            if g.shape != shape:
                raise ValueError(f"all distance grids must share a shape, got {g.shape} and {shape}")
            key = id(g)
            if key not in distinct:
                distinct[key] = len(bank)
                bank.append(g)
            index.append(distinct[key])
        self.rows, self.cols = shape
        self.pad = float(pad)
        self._flat = np.ascontiguousarray(np.stack(bank), dtype=np.float64).ravel()
        self._base = np.asarray(index, dtype=np.int64) * (self.rows * self.cols)
        # The four corners of a cell are gathered with one index from shifted views of the bank.
        c = self.cols
        self._f10, self._f01, self._f11 = self._flat[1:], self._flat[c:], self._flat[c + 1:]
        self._xmax = self.cols - 1.000001
        self._ymax = self.rows - 1.000001
        self._offsets: dict[int, np.ndarray | None] = {}

    @classmethod
    def for_worlds(cls, worlds: list[World]) -> "DistanceFields":
        """Fields of several worlds (one per environment); worlds must share their size."""
        sizes = {(w.width, w.height) for w in worlds}
        if len(sizes) != 1:
            raise ValueError(f"batched worlds must share one size, got {sorted(sizes)}")
        return cls([w.distance_grid for w in worlds])

    def subset(self, envs: np.ndarray) -> "DistanceFields":
        """The fields of the environments ``envs`` (indices into this batch), sharing the grids."""
        sub = object.__new__(DistanceFields)
        sub.__dict__.update(self.__dict__)
        sub._base = self._base[envs]
        sub._offsets = {}
        return sub

    def env_index(self, shape: tuple[int, ...]) -> np.ndarray:
        """Flat environment index for points laid out ``(B, M)``, as ``query_flat`` wants it."""
        return np.broadcast_to(np.arange(len(self._base))[:, None], shape).ravel()

    def offsets(self, m: int) -> np.ndarray | None:
        """Grid offsets ``(M, B)`` of points laid out agent-major ``(M, B)``; None when every
        environment uses the first grid (no offset to add)."""
        if m not in self._offsets:
            shared = not self._base.any()
            self._offsets[m] = None if shared else np.repeat(self._base[None, :], m, axis=0)
        return self._offsets[m]

    def _cells(self, x: np.ndarray, y: np.ndarray, off):
        """Cell fractions and corner values at points (px, any shape; ``off`` broadcasts to it)."""
        x = np.minimum(np.maximum(x + self.pad, 0.0), self._xmax)
        y = np.minimum(np.maximum(y + self.pad, 0.0), self._ymax)
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = np.subtract(x, x0, out=x)
        fy = np.subtract(y, y0, out=y)
        y0 *= self.cols
        y0 += x0
        base = y0.astype(np.intp)  # exact: integers far below 2**53
        if off is not None:
            base += off
        return fx, fy, self._flat.take(base), self._f10.take(base), self._f01.take(base), self._f11.take(base)

    @staticmethod
    def _interp(fx, fy, f00, f10, f01, f11):
        """Bilinear distance and its partial differences (d0, d1: along x on the lower / upper
        row; gy: along y). Reuses the corner arrays."""
        d0 = f10 - f00
        d1 = np.subtract(f11, f01, out=f11)
        lower = fx * d0
        lower += f00
        gy = np.multiply(fx, d1, out=f10)
        gy += f01
        gy -= lower
        dist = np.multiply(fy, gy, out=f00)
        dist += lower
        return dist, d0, d1, gy

    @staticmethod
    def _normal(fy, d0, d1, gy):
        """Unit outward normal ``(nx, ny)``: the normalised bilinear gradient."""
        nx = d1 - d0
        nx *= fy
        nx += d0
        norm = np.sqrt(nx * nx + gy * gy)
        norm += 1e-300
        nx /= norm
        return nx, gy / norm

    def distance(self, x: np.ndarray, y: np.ndarray, off=None) -> np.ndarray:
        """Interpolated distance at points ``(x, y)`` (any shape; ``off``: grid offsets or None)."""
        return self._interp(*self._cells(x, y, off))[0]

    def distance_normal(self, x: np.ndarray, y: np.ndarray, off=None):
        """Distance and unit outward normal ``(nx, ny)`` at points ``(x, y)``."""
        fx, fy, *corners = self._cells(x, y, off)
        dist, d0, d1, gy = self._interp(fx, fy, *corners)
        return dist, self._normal(fy, d0, d1, gy)

    def query(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance ``(B, M)`` and unit outward normal ``(B, M, 2)`` at points ``(B, M, 2)``."""
        dist, normal = self.query_flat(pts.reshape(-1, 2), self.env_index(pts.shape[:2]))
        return dist.reshape(pts.shape[:2]), normal.reshape(pts.shape)

    def query_flat(self, pts: np.ndarray, env: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance ``(K,)`` and unit outward normal ``(K, 2)`` at points ``(K, 2)`` of envs ``(K,)``."""
        dist, (nx, ny) = self.distance_normal(pts[:, 0], pts[:, 1], self._base[env])
        return dist, np.stack([nx, ny], axis=1)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the last axis (zero where the norm is zero) and the norms."""
    n = np.sqrt(np.sum(v * v, axis=-1))
    safe = np.where(n > 1e-12, n, 1.0)
    return np.where((n > 1e-12)[..., None], v / safe[..., None], 0.0), n


_RAY_T: dict[float, np.ndarray] = {}


def _ray_hits(fields: DistanceFields, x, y, hx, hy, active, max_dist: float, off):
    """``first_hit`` on flat rays: origins ``x, y``, unit directions ``hx, hy`` and ``active``
    ``(K,)``, grid offsets ``off`` ``(K,)`` or None. Returns the indices of the rays that hit,
    their hit distances and the normals ``(nx, ny)`` there, or None when no ray hits."""
    d_org = fields.distance(x, y, off)
    idx = np.flatnonzero(active & (d_org < max_dist))  # nothing within reach: no hit
    if idx.size == 0:
        return None
    ts = _RAY_T.get(max_dist)
    if ts is None:
        ts = _RAY_T[max_dist] = np.linspace(0.0, max_dist, RAY_SAMPLES + 1)[:, None]
    k_rays = idx.size
    # Samples (S, K): the rays along the inner axis.
    px = x.take(idx) + ts * hx.take(idx)
    py = y.take(idx) + ts * hy.take(idx)
    fx, fy, *corners = fields._cells(px, py, None if off is None else off.take(idx))
    dist, d0, d1, gy = fields._interp(fx, fy, *corners)
    near = dist < RAY_HIT_EPS
    k = near.argmax(axis=0)  # first near sample (0 when none)
    ray = np.arange(k_rays)
    flat_k = k * k_rays
    flat_k += ray
    got = np.flatnonzero(near.ravel().take(flat_k))
    if got.size == 0:
        return None
    k = k.take(got)
    flat_k = flat_k.take(got)
    back = k > 0
    ts = ts.ravel()
    t_hit = np.minimum(ts.take(k - back) + np.maximum(dist.ravel().take(flat_k - back * k_rays), 0.0),
                       ts.take(k))
    normal = fields._normal(fy.ravel().take(flat_k), d0.ravel().take(flat_k), d1.ravel().take(flat_k),
                            gy.ravel().take(flat_k))
    return idx.take(got), t_hit, normal


def first_hit(fields: DistanceFields, origin: np.ndarray, direction: np.ndarray,
              active: np.ndarray, max_dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First obstacle/wall along rays ``(B, M, 2)`` within ``max_dist``.

    The field is sampled at RAY_SAMPLES + 1 evenly spaced points of each ray in one lookup (a
    fixed cost, whatever the scene). The first sample closer than RAY_HIT_EPS to a surface is
    the hit; its distance is refined by a sphere step from the previous sample (a lower bound
    on the true distance) and its normal is the field's. Samples are at most
    ``max_dist / RAY_SAMPLES`` (2.5 px) apart, so no obstacle at least twice as thick is
    skipped. Returns ``hit (B, M) bool``, ``t (B, M)``, ``normal (B, M, 2)``.
    """
    shape = origin.shape[:-1]
    hit = np.zeros(shape, dtype=bool)
    t = np.full(shape, float(max_dist))
    normal = np.zeros(origin.shape)
    off = fields.offsets(shape[-1])
    o = origin.reshape(-1, 2)
    h = direction.reshape(-1, 2)
    found = _ray_hits(fields, o[:, 0], o[:, 1], h[:, 0], h[:, 1], np.asarray(active, dtype=bool).ravel(),
                      float(max_dist), None if off is None else off.T.ravel())
    if found is not None:
        sel, t_hit, (nx, ny) = found
        hit.ravel()[sel] = True
        t.ravel()[sel] = t_hit
        flat = normal.reshape(-1, 2)
        flat[sel, 0] = nx
        flat[sel, 1] = ny
    return hit, t, normal


_PAIR_MASKS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pair_masks(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(n, n, 1)`` masks over pairs [j, i, .]: True off the diagonal, and +inf on the diagonal."""
    masks = _PAIR_MASKS.get(n)
    if masks is None:
        eye = np.eye(n, dtype=bool)[:, :, None]
        masks = _PAIR_MASKS[n] = (~eye, np.where(eye, np.inf, 0.0))
    return masks


def _pair_sums_numpy(px, py, hx, hy, radius: float, inv_r2: float):
    """:func:`herd_sim.pair_kernel.neighbour_sums` from pair arrays: ``(count, sep_x, sep_y,
    ali_x, ali_y, coh_x, coh_y)``, each ``(N, B)``."""
    n = px.shape[0]
    not_self, self_inf = _pair_masks(n)

    # Pair arrays [j, i, b] = (value of sheep j) - (value of sheep i): environments along the
    # inner axis, and sums over the neighbours j reduce the outer axis (in one order whatever B).
    dx = px[:, None, :] - px
    dy = py[:, None, :] - py
    dist2 = dx * dx
    dist2 += dy * dy
    neighbour = dist2 < radius * radius
    neighbour &= not_self
    count = np.add.reduce(neighbour, axis=0)  # (N, B)
    weight = dist2 * inv_r2
    np.subtract(1.0, weight, out=weight)
    weight *= neighbour  # (+-)0 outside the neighbourhood
    dist = np.sqrt(dist2)
    dist += self_inf  # no self term: w_ii = 0 over an infinite distance
    if (dist <= 1e-12).any():  # coincident neighbours contribute no direction
        dist[dist <= 1e-12] = np.inf
    a_sep = np.divide(weight, dist, out=dist)  # w_ij / |p_j - p_i|: unit vectors

    sep_x = np.add.reduce(np.multiply(a_sep, dx, out=dist2), axis=0)
    sep_y = np.add.reduce(np.multiply(a_sep, dy, out=dist2), axis=0)

    hdx = hx[:, None, :] - hx
    hdy = hy[:, None, :] - hy
    hd = hdx * hdx
    hd += hdy * hdy
    np.sqrt(hd, out=hd)
    hd[hd <= 1e-9] = np.inf
    a_ali = np.divide(weight, hd, out=hd)
    ali_x = np.add.reduce(np.multiply(a_ali, hdx, out=hdx), axis=0)
    ali_y = np.add.reduce(np.multiply(a_ali, hdy, out=hdy), axis=0)

    coh_x = np.add.reduce(np.multiply(dx, neighbour, out=dx), axis=0)
    coh_y = np.add.reduce(np.multiply(dy, neighbour, out=dy), axis=0)
    return count, sep_x, sep_y, ali_x, ali_y, coh_x, coh_y


def _sheep_forces_xy(px, py, vx, vy, dog_x, dog_y, behavior: Behavior, fields: DistanceFields,
                     cfg: SimConfig):
    """``sheep_forces`` without damping on agent-major planar arrays ``(N, B)`` (the shepherd
    ``(1, B)``); returns the force components ``(N, B)``."""
    sp = cfg.sheep
    radius = sp.view_radius
    inv_r2 = 1.0 / (radius * radius)
    n, b = px.shape
    speed = np.sqrt(vx * vx + vy * vy)
    moving = speed > 1e-12
    inv_speed = np.where(moving, 1.0 / np.where(moving, speed, 1.0), 0.0)
    hx, hy = vx * inv_speed, vy * inv_speed
    # The budget's parts, in its order: fear, obstacle, separation, alignment, cohesion.
    part_x = np.empty((5, n, b))
    part_y = np.empty((5, n, b))
    if n >= pair_kernel.MIN_SHEEP and pair_kernel.AVAILABLE:
        # Large flocks: the same sums in one compiled pass over the pairs (bit for bit the numpy path's).
        count, sep_x, sep_y, ali_x, ali_y, cdx, cdy = pair_kernel.neighbour_sums(px, py, hx, hy, radius)
    else:
        count, sep_x, sep_y, ali_x, ali_y, cdx, cdy = _pair_sums_numpy(px, py, hx, hy, radius, inv_r2)
    inv_count = 1.0 / np.maximum(count, 1)  # sums are 0 without neighbours
    k = -inv_count * behavior.separation
    np.multiply(sep_x, k, out=part_x[2])
    np.multiply(sep_y, k, out=part_y[2])
    k = inv_count * behavior.alignment
    np.multiply(ali_x, k, out=part_x[3])
    np.multiply(ali_y, k, out=part_y[3])
    cdx *= inv_count  # c - p
    cdy *= inv_count
    # Cohesion toward the neighbours' mean c: k_coh |c - p|^2 / R^2 unit(c - p) = (k_coh |c - p| / R^2) (c - p).
    k = behavior.cohesion * np.sqrt(cdx * cdx + cdy * cdy) * inv_r2
    np.multiply(k, cdx, out=part_x[4])
    np.multiply(k, cdy, out=part_y[4])

    ax = px - dog_x
    ay = py - dog_y
    d_dog = np.sqrt(ax * ax + ay * ay)
    near = (d_dog < radius) & (d_dog > 1e-12)
    k = np.where(near, behavior.fear * (1.0 - d_dog / radius) / np.where(near, d_dog, 1.0), 0.0)
    np.multiply(k, ax, out=part_x[0])
    np.multiply(k, ay, out=part_y[0])

    part_x[1] = 0.0
    part_y[1] = 0.0
    off = fields.offsets(n)
    found = _ray_hits(fields, px.ravel(), py.ravel(), hx.ravel(), hy.ravel(), (speed > 1e-9).ravel(), radius,
                      None if off is None else off.ravel())
    if found is not None:
        sel, t_hit, (nx, ny) = found
        k = sp.obstacle * (1.0 - t_hit / radius)
        part_x[1].ravel()[sel] = k * nx
        part_y[1].ravel()[sel] = k * ny

    mag = part_x * part_x
    mag += part_y * part_y
    np.sqrt(mag, out=mag)
    take = np.empty_like(mag)
    remaining = np.full((n, b), sp.max_force)
    for i in range(5):
        np.minimum(mag[i], remaining, out=take[i])
        remaining -= take[i]
    scale = np.divide(take, mag, out=np.zeros_like(mag), where=mag > 1e-12)
    part_x *= scale
    part_y *= scale
    return np.add.reduce(part_x, axis=0), np.add.reduce(part_y, axis=0)


def sheep_forces(state: FlockState, behavior: Behavior, fields: DistanceFields,
                 cfg: SimConfig) -> np.ndarray:
    """Total force ``(B, N, 2)`` on every sheep (budgeted behaviours plus damping)."""
    vx, vy = state.sheep_vel[..., 0].T, state.sheep_vel[..., 1].T
    fx, fy = _sheep_forces_xy(np.ascontiguousarray(state.sheep_pos[..., 0].T),
                              np.ascontiguousarray(state.sheep_pos[..., 1].T), vx, vy,
                              state.shepherd_pos[None, :, 0], state.shepherd_pos[None, :, 1], behavior, fields, cfg)
    damping = cfg.sheep.damping / cfg.world.px_per_m
    return np.stack([(fx - damping * vx).T, (fy - damping * vy).T], axis=-1)


def _contact(x, y, vx, vy, fields: DistanceFields, dt: float, clearance: float, restitution: np.ndarray):
    """``_move_with_contact`` on agent-major planar arrays ``(M, B)`` (restitution ``(M, 1)``);
    ``vx``, ``vy`` are updated in place. Returns new positions ``(x, y)`` and the contact mask."""
    m, b = x.shape
    mb = m * b
    # Samples [half / full, M, B] of each coordinate: one distance lookup for all of them.
    sx = np.empty((2, m, b))
    sy = np.empty((2, m, b))
    np.multiply(vx, dt, out=sx[1])
    np.multiply(sx[1], 0.5, out=sx[0])
    sx += x
    np.multiply(vy, dt, out=sy[1])
    np.multiply(sy[1], 0.5, out=sy[0])
    sy += y
    off = fields.offsets(m)
    fx, fy, *corners = fields._cells(sx, sy, off)
    dist, d0, d1, gy = fields._interp(fx, fy, *corners)
    fail_half = dist[0] < clearance
    contact = dist[1] < clearance
    contact |= fail_half
    new_x, new_y = sx[1], sy[1]
    touched = np.flatnonzero(contact)
    if touched.size:  # push out, and reflect, only the agents in contact (usually few)
        fail_t = fail_half.ravel().take(touched)
        at = np.where(fail_t, touched, touched + mb)  # the failed sample: the half step where it failed
        qx = sx.ravel().take(at)
        qy = sy.ravel().take(at)
        off_t = None if off is None else off.ravel().take(touched)
        nx, ny = fields._normal(fy.ravel().take(at), d0.ravel().take(at), d1.ravel().take(at), gy.ravel().take(at))
        push = clearance - dist.ravel().take(at) + 1e-6
        qx += push * nx
        qy += push * ny
        ok = fields.distance(qx, qy, off_t) >= CONTACT_FLOOR
        hx_t = sx.ravel().take(touched)  # the half step
        hy_t = sy.ravel().take(touched)
        new_x.ravel()[touched] = np.where(ok, qx, np.where(fail_t, x.ravel().take(touched), hx_t))
        new_y.ravel()[touched] = np.where(ok, qy, np.where(fail_t, y.ravel().take(touched), hy_t))
        vx_t = vx.ravel().take(touched)
        vy_t = vy.ravel().take(touched)
        vn = vx_t * nx + vy_t * ny
        bounce = (1.0 + restitution.ravel().take(touched // b)) * vn
        reflect = vn < 0.0
        vx.ravel()[touched] = np.where(reflect, vx_t - bounce * nx, vx_t)
        vy.ravel()[touched] = np.where(reflect, vy_t - bounce * ny, vy_t)
    return new_x, new_y, contact


def _move_with_contact(pos: np.ndarray, vel: np.ndarray, fields: DistanceFields, dt: float,
                       clearance: float, restitution: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance agents ``(B, M, 2)`` by ``vel * dt`` against obstacles (restitution ``(M,)``).

    Returns the new positions, velocities and the contact mask ``(B, M)``.
    """
    vx = np.ascontiguousarray(vel[..., 0].T, dtype=np.float64)
    vy = np.ascontiguousarray(vel[..., 1].T, dtype=np.float64)
    x, y, contact = _contact(np.ascontiguousarray(pos[..., 0].T, dtype=np.float64),
                             np.ascontiguousarray(pos[..., 1].T, dtype=np.float64), vx, vy, fields, dt,
                             clearance, np.asarray(restitution, dtype=np.float64).reshape(-1, 1))
    return np.stack([x.T, y.T], axis=-1), np.stack([vx.T, vy.T], axis=-1), contact.T


def clip_force(force: np.ndarray, max_force: float) -> np.ndarray:
    """Validate ``(B, 2)`` controller forces and scale down those above ``max_force``.

    Raises ValueError for non-finite forces: the episode layer decides what to do with them.
    """
    force = np.asarray(force, dtype=np.float64)
    if not np.isfinite(force).all():
        raise ValueError(f"shepherd force must be finite, got {force.tolist()}")
    mag = np.sqrt(np.add.reduce(force * force, axis=-1, keepdims=True))
    overflow = np.isinf(mag)
    if overflow.any():  # |f| beyond ~1e154: f * f overflowed, so measure the force scaled down first
        scale = np.max(np.abs(force), axis=-1, keepdims=True)
        unit = force / np.where(scale > 0, scale, 1.0)
        mag = np.where(overflow, scale * np.sqrt(np.add.reduce(unit * unit, axis=-1, keepdims=True)), mag)
    # max / max(mag, max) is exactly 1 unless mag > max_force, and then scales the force to max_force.
    return force * (max_force / np.maximum(mag, max_force))


_RESTITUTION: dict[tuple[int, float, float], np.ndarray] = {}


def step(state: FlockState, force: np.ndarray, behavior: Behavior, fields: DistanceFields,
         cfg: SimConfig) -> FlockState:
    """Advance every environment by one step of ``cfg.world.dt``; returns a new state.

    force: ``(B, 2)`` shepherd force in force units; magnitudes above ``shepherd.max_force`` are
    scaled down, non-finite values raise ValueError (state untouched).
    """
    force = clip_force(force, cfg.shepherd.max_force)
    dt, ppm = cfg.world.dt, cfg.world.px_per_m
    sp, dp = cfg.sheep, cfg.shepherd
    b, n = state.sheep_pos.shape[:2]

    # Agent-major planar arrays [x / y, agent, env]; agent N is the shepherd (they share one contact pass).
    pos = np.empty((2, n + 1, b))
    pos[:, :n] = state.sheep_pos.transpose(2, 1, 0)
    pos[:, n] = state.shepherd_pos.T
    x, y = pos
    sv = state.sheep_vel
    vx, vy = sv[..., 0].T, sv[..., 1].T
    fx, fy = _sheep_forces_xy(x[:n], y[:n], vx, vy, x[n:], y[n:], behavior, fields, cfg)
    # v += a dt with a = (F - d v) ppm / m, then the speed cap (the scale is exactly 1 below it).
    damping = sp.damping / ppm
    for f, v in ((fx, vx), (fy, vy)):
        f -= damping * v
        f *= ppm / sp.mass
        f *= dt
        f += v
    cap = sp.max_speed / np.maximum(np.sqrt(fx * fx + fy * fy), sp.max_speed)
    vel = np.empty((2, n + 1, b))
    np.multiply(fx, cap, out=vel[0, :n])
    np.multiply(fy, cap, out=vel[1, :n])
    dog_acc = (force * ppm - dp.damping * state.shepherd_vel) / dp.mass
    vel[:, n] = (state.shepherd_vel + dog_acc * dt).T

    key = (n, sp.restitution, dp.restitution)
    restitution = _RESTITUTION.get(key)
    if restitution is None:
        restitution = _RESTITUTION[key] = np.array([sp.restitution] * n + [dp.restitution])[:, None]
    new_x, new_y, _ = _contact(x, y, vel[0], vel[1], fields, dt, cfg.world.clearance, restitution)
    out = np.empty((2, b, n + 1, 2))  # [pos / vel, B, agent, x / y]
    out[0, ..., 0] = new_x.T
    out[0, ..., 1] = new_y.T
    out[1] = vel.transpose(2, 1, 0)
    return FlockState(out[0, :, :n], out[1, :, :n], out[0, :, n], out[1, :, n])
