"""The flock's neighbour sums in one compiled pass (numba), for large flocks.

``herd_sim.dynamics`` computes separation, alignment and cohesion from pair arrays ``[j, i, b]``:
some twenty numpy passes over ``N^2 B`` elements, which at 30 sheep x 64 environments is most
of a step (bench/bench_sim.py). :func:`neighbour_sums` walks the same pairs once, in the same
order and with the same floating-point operations (sums over the neighbours j from j = 0 up,
as numpy's reduction over the outer axis adds them; no fused multiply-add), so its sums equal
the numpy path's bit for bit (test_dynamics.py holds the two together).

numba is optional: :data:`AVAILABLE` is False where it is not installed (or ``HERD_NO_NUMBA``
is set), and the dynamics keep the numpy path. The first call compiles (~1-2 s; cached on disk
after that); the dynamics only call it from :data:`MIN_SHEEP` sheep up, where it pays.
"""

from __future__ import annotations

import numpy as np

from herd_sim.jit import AVAILABLE, numba

MIN_SHEEP = 8
"""Flocks from this size up use the kernel (below it numpy's per-call cost dominates anyway)."""


def _neighbour_sums(px, py, hx, hy, radius2, inv_r2, count, sep_x, sep_y, ali_x, ali_y, coh_x, coh_y):
    """Pair sums over the neighbours j of each sheep i, per environment b, into the ``(N, B)``
    outputs: ``count`` neighbours; separation ``sum_j (w / d) dx``; alignment
    ``sum_j (w / |dh|) dhx``; cohesion ``sum_j [neighbour] dx`` (y likewise), with
    ``d^2 = dx^2 + dy^2``, ``w = (1 - d^2 / R^2) [neighbour]``, dh the heading difference,
    a zero distance or heading difference (<= 1e-12, <= 1e-9) counting as infinite."""
    n, b = px.shape
    for i in range(n):
        for j in range(n):
            for k in range(b):
                dx = px[j, k] - px[i, k]
                dy = py[j, k] - py[i, k]
                d2 = dx * dx
                d2 = d2 + dy * dy
                nb = 1.0 if (d2 < radius2 and j != i) else 0.0
                w = (1.0 - d2 * inv_r2) * nb
                if j == i:
                    d = np.inf
                else:
                    d = np.sqrt(d2) + 0.0
                    if d <= 1e-12:
                        d = np.inf
                a_sep = w / d
                hdx = hx[j, k] - hx[i, k]
                hdy = hy[j, k] - hy[i, k]
                hd = hdx * hdx
                hd = np.sqrt(hd + hdy * hdy)
                if hd <= 1e-9:
                    hd = np.inf
                a_ali = w / hd
                t_sep_x = a_sep * dx
                t_sep_y = a_sep * dy
                t_ali_x = a_ali * hdx
                t_ali_y = a_ali * hdy
                t_coh_x = dx * nb
                t_coh_y = dy * nb
                if j == 0:  # the sum starts at the first term, as numpy's does (the sign of a zero too)
                    count[i, k] = nb
                    sep_x[i, k] = t_sep_x
                    sep_y[i, k] = t_sep_y
                    ali_x[i, k] = t_ali_x
                    ali_y[i, k] = t_ali_y
                    coh_x[i, k] = t_coh_x
                    coh_y[i, k] = t_coh_y
                else:
                    count[i, k] += nb
                    sep_x[i, k] += t_sep_x
                    sep_y[i, k] += t_sep_y
                    ali_x[i, k] += t_ali_x
                    ali_y[i, k] += t_ali_y
                    coh_x[i, k] += t_coh_x
                    coh_y[i, k] += t_coh_y


_compiled = None


def neighbour_sums(px, py, hx, hy, radius: float):
    """``(count, sep_x, sep_y, ali_x, ali_y, coh_x, coh_y)``, each ``(N, B)`` float64, of the
    agent-major planar positions ``px, py`` and unit headings ``hx, hy`` ``(N, B)`` (zero for
    a sheep at rest). Requires :data:`AVAILABLE`."""
    global _compiled
    if _compiled is None:
        if numba is None:
            raise RuntimeError("herd_sim.pair_kernel needs numba (pip install numba)")
        _compiled = numba.njit(cache=True, fastmath=False, error_model="numpy")(_neighbour_sums)
    n, b = px.shape
    out = np.empty((7, n, b))
    _compiled(np.ascontiguousarray(px, dtype=np.float64), np.ascontiguousarray(py, dtype=np.float64),
              np.ascontiguousarray(hx, dtype=np.float64), np.ascontiguousarray(hy, dtype=np.float64),
              float(radius) * float(radius), 1.0 / (float(radius) * float(radius)), *out)
    return tuple(out)
