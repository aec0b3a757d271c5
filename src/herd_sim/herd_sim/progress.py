"""Progress bars for long commands (``train``, ``evaluate``, ``experiments``, ``bag_report``).

One helper, :func:`progress`: a tqdm bar with count, rate and ETA on stderr when stderr is a
terminal, and a silent stand-in otherwise, so CI logs and redirected output stay short. Pure
Python (tqdm only, imported when a bar is made).
"""

from __future__ import annotations

import sys


def enabled_by_default() -> bool:
    """Bars are drawn when stderr is a terminal."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def progress(total: int | None, enabled: bool | None = None, unit: str = "ep", initial: int = 0,
             desc: str | None = None, unit_scale: bool = False):
    """A tqdm bar over ``total`` units (episodes by default) starting at ``initial``.

    ``enabled`` None: on a terminal only (:func:`enabled_by_default`); a disabled bar accepts the
    same calls (``update``, ``write``, ``close``, ``with``) and prints nothing. ``unit_scale``:
    counts as 1.2M rather than 1234567 (decisions).
    """
    from tqdm import tqdm

    enabled = enabled_by_default() if enabled is None else enabled
    return tqdm(total=total, initial=initial, unit=unit, desc=desc, disable=not enabled,
                unit_scale=unit_scale, smoothing=0.05, dynamic_ncols=True, file=sys.stderr)
