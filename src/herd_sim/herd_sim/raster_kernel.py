"""The free-space raster's segment test in one compiled pass (numba), for the rule controllers.

``FreeSpace.segment_free`` samples each segment every half cell and looks the samples up in the
clearance raster. The rules ask it hundreds of thousands of times per suite, mostly for one or a
few segments, where numpy's per-call cost is most of the work (bench/bench_rules.py).
:func:`segments_free` answers the same question with the same arithmetic: the samples are
``a + t d`` with ``t`` the values of ``np.linspace(0, 1, n)`` (``i * (1 / (n - 1))``, the last one
exactly 1), the sample count ``n`` set by the longest finite segment of the call, an end whose
clearance exceeds ``max(clearance, 0) + length + 2 cells`` proving its segment free, and a
segment with a non-finite end not free. So its answers equal the numpy path's
(test_worldmodel.py holds the two together).

numba is optional (:mod:`herd_sim.jit`): without it ``FreeSpace`` keeps its numpy path. The first
call compiles (~1 s; cached on disk after that).
"""

from __future__ import annotations

import math

import numpy as np

from herd_sim.jit import AVAILABLE, compiled


@compiled
def _clearance_at(clear, ox, oy, inv, res, x, y):
    cx = (x - ox) * inv
    cy = (y - oy) * inv
    rows, cols = clear.shape
    if 0.0 <= cx < cols and 0.0 <= cy < rows:  # False for NaN
        return clear[int(cy), int(cx)]
    return -res


@compiled
def _sampled_free(clear, ox, oy, res, ax, ay, bx, by, clearance, n):
    """Segment ``a -> b`` (finite ends) free: proven by an end's clearance, else by ``n`` samples."""
    inv = 1.0 / res
    dx = bx - ax
    dy = by - ay
    floor = max(clearance, 0.0) + math.sqrt(dx * dx + dy * dy) + 2.0 * res
    if _clearance_at(clear, ox, oy, inv, res, ax, ay) > floor or _clearance_at(clear, ox, oy, inv, res, bx, by) > floor:
        return True
    step = 1.0 / (n - 1)
    for i in range(n):
        t = 1.0 if i == n - 1 else i * step
        c = _clearance_at(clear, ox, oy, inv, res, ax + t * dx, ay + t * dy)
        if (c <= clearance) if clearance > 0 else (c < 0.0):
            return False
    return True


@compiled
def one_segment_free(clear, ox, oy, res, ax, ay, bx, by, clearance):
    """``FreeSpace.segment_free`` of one segment (scalars in, bool out)."""
    dx = bx - ax
    dy = by - ay
    length = math.sqrt(dx * dx + dy * dy)
    if not math.isfinite(length):  # a non-finite end
        return False
    return _sampled_free(clear, ox, oy, res, ax, ay, bx, by, clearance, max(int(length / (0.5 * res)) + 2, 2))


@compiled
def _segments_free(clear, ox, oy, res, ax, ay, bx, by, clearance, out):
    """``out[k]``: segment ``k`` free, sampled as many times as the call's longest finite one."""
    m = ax.shape[0]
    longest2 = -1.0
    for k in range(m):
        if math.isfinite(ax[k]) and math.isfinite(ay[k]) and math.isfinite(bx[k]) and math.isfinite(by[k]):
            dx = bx[k] - ax[k]
            dy = by[k] - ay[k]
            longest2 = max(longest2, dx * dx + dy * dy)
    longest = math.sqrt(longest2) if longest2 >= 0.0 else 0.0
    for k in range(m):
        finite = math.isfinite(ax[k]) and math.isfinite(ay[k]) and math.isfinite(bx[k]) and math.isfinite(by[k])
        if not finite or not math.isfinite(longest):  # an overflowing length: nothing is free, as in numpy
            out[k] = False
        else:
            n = max(int(longest / (0.5 * res)) + 2, 2)
            out[k] = _sampled_free(clear, ox, oy, res, ax[k], ay[k], bx[k], by[k], clearance, n)


def segments_free(clear: np.ndarray, origin: np.ndarray, resolution: float, ax: np.ndarray, ay: np.ndarray,
                  bx: np.ndarray, by: np.ndarray, clearance: float) -> np.ndarray:
    """Boolean ``(M,)`` of ``FreeSpace.segment_free`` for the segments ``(ax, ay) -> (bx, by)``
    (``(M,)`` float64 each) on the clearance raster ``clear`` (rows, cols) with lower-left
    ``origin`` and cell side ``resolution`` px."""
    out = np.empty(ax.shape[0], dtype=np.bool_)
    _segments_free(clear, float(origin[0]), float(origin[1]), float(resolution), ax, ay, bx, by, float(clearance), out)
    return out
