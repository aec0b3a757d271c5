"""The square's eight symmetries (the dihedral group D4) acting on local views and actions.

Herding has no preferred direction: the flock, the shepherd and the obstacles follow the same
laws when the whole world is turned by 90 degrees or mirrored, and the 8 action directions
(45-degree steps, ``herd_policy.actions``) map onto each other. So an expert's decision in a view
turned by one of these symmetries is the same decision turned the same way, which lets one
labelled state teach eight (data augmentation for imitation).

Frames have row 0 at the top (world +y) and column 0 at the left (world -x)
(``herd_policy.render``), so a counter-clockwise quarter turn of the image (``np.rot90``) is a
counter-clockwise quarter turn of the world: action ``k`` (angle ``45 k`` degrees) becomes
``k + 2``; mirroring the columns sends ``x`` to ``-x``: action ``k`` becomes ``4 - k`` (mod 8).

Not exact to the pixel: the shepherd's pixel is (42, 42) of a frame whose centre is 41.5, so a
turned frame shows the shepherd one pixel off (at most) from where a rendered turned world would;
views also hide what the expert may see beyond their borders.
"""

from __future__ import annotations

import numpy as np

N_SYMMETRIES = 8
"""Transform ``t``: mirror the columns if ``t >= 4``, then ``t % 4`` counter-clockwise quarter turns."""


def transform_frames(frames: np.ndarray, t: int) -> np.ndarray:
    """Frames ``(..., H, W)`` under symmetry ``t`` (a new array)."""
    if not 0 <= t < N_SYMMETRIES:
        raise ValueError(f"symmetry index must be in 0..{N_SYMMETRIES - 1}, got {t}")
    out = np.flip(frames, axis=-1) if t >= 4 else frames
    return np.ascontiguousarray(np.rot90(out, t % 4, axes=(-2, -1)))


def transform_actions(actions: np.ndarray, t: int) -> np.ndarray:
    """Action indices (0..7, 45-degree steps counter-clockwise from +x) under symmetry ``t``."""
    if not 0 <= t < N_SYMMETRIES:
        raise ValueError(f"symmetry index must be in 0..{N_SYMMETRIES - 1}, got {t}")
    a = np.asarray(actions, dtype=np.int64)
    if t >= 4:
        a = (4 - a) % 8
    return (a + 2 * (t % 4)) % 8


def augment(obs: np.ndarray, actions: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each row of ``obs (B, C, H, W)`` with its action under a symmetry drawn uniformly per row."""
    t = rng.integers(0, N_SYMMETRIES, size=len(obs))
    out_obs = np.empty_like(obs)
    out_act = np.empty(len(obs), np.int64)
    for k in range(N_SYMMETRIES):
        rows = np.flatnonzero(t == k)
        if rows.size:
            out_obs[rows] = transform_frames(obs[rows], k)
            out_act[rows] = transform_actions(np.asarray(actions)[rows], k)
    return out_obs, out_act
