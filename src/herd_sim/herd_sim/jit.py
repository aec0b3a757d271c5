"""Optional compilation with numba: one place that decides whether it is used.

numba is optional at run time: :data:`AVAILABLE` is False where it is not installed or where
``HERD_NO_NUMBA`` is set, and every compiled kernel of the project (``pair_kernel``,
``raster_kernel`` here, the rule controllers' grouping kernel) then runs, or is replaced by, plain Python
or numpy code with the same answers. Kernels compile on their first call and are cached on disk.
"""

from __future__ import annotations

import os

try:
    if os.environ.get("HERD_NO_NUMBA"):
        raise ImportError("HERD_NO_NUMBA is set")
    import numba
except ImportError:  # pragma: no cover - depends on the environment
    numba = None

AVAILABLE = numba is not None


def compiled(fn):
    """``fn`` compiled on its first call, with IEEE arithmetic as written (no fast-math, so no
    fused multiply-add or reassociation: the same values as the Python it is written in);
    ``fn`` itself without numba."""
    return fn if numba is None else numba.njit(cache=True, fastmath=False, error_model="numpy")(fn)
