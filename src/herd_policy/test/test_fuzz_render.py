"""Fuzzed local-view renderer: any agent positions give a valid frame with the documented marks.

Property (``render_batch``, read against the module docstring of herd_policy.render): for any
finite positions of the shepherd, the sheep, the goal and the sub-goal (inside the world, on
its border, outside it, inside obstacles, or very far away, up to 1e300 px), in either sheep
mode and for either frame centre (shepherd or ``centre_pos``):

- the result is a ``(B, 84, 84)`` uint8 array holding only the documented class values;
- the static layer under the marks is the crop around the (clamped) centre cell;
- shepherd-centred view: the shepherd is exactly the 3 x 3 square at rows/cols 41..43;
- the goal is exactly one GOAL pixel at the documented place: its own pixel when inside the
  frame, else on the border on the side(s) the goal lies (unless a later mark, the shepherd
  square, covers that pixel);
- the sub-goal likewise (SUBGOAL pixel) unless the goal or the shepherd covers it;
- the sheep leave SHEEP marks: in ``pixels`` mode each sheep inside the frame marks its own
  pixel's 3 x 3 square and each outside marks the border on its side; in ``circle`` mode at
  least one SHEEP pixel (its ring or its border mark) survives the later marks unless the
  ring lies under the shepherd's square.
"""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from herd_policy.render import (BACKGROUND, FRAME, GOAL, HALF, OBSTACLE, OUTSIDE, SHEEP, SHEPHERD, SUBGOAL,
                                StaticLayer, render_batch)
from herd_sim.scenarios import make_scene

EXAMPLES = settings().max_examples
WORLD = make_scene("filter-0", 0).world  # obstacles, borders, a 250 x 250 px world
LAYER = StaticLayer.from_world(WORLD)
CLASSES = {BACKGROUND, OUTSIDE, OBSTACLE, SHEEP, SUBGOAL, GOAL, SHEPHERD}
OBSTACLE_POINTS = [tuple(map(float, p.mean(axis=0))) for p in WORLD.obstacles]  # inside obstacles

COORD = st.one_of(
    st.floats(-60.0, 310.0),  # around the world, within a frame of its border
    st.sampled_from([0.0, -0.0, 250.0, 249.99999999999997, 250.00000000000003, 0.5, 249.5, -1e-300]),
    st.floats(-1e12, 1e12),  # far away
    st.floats(-1e300, 1e300),  # absurdly far away, still finite
)
POINT = st.one_of(st.tuples(COORD, COORD), st.sampled_from(OBSTACLE_POINTS))


def _cell(p, width, height):
    """The clamped centre cell (the docstring: outside positions clamp to the nearest inside cell)."""
    return (int(min(max(np.floor(np.clip(p[0], -1e18, 1e18)), 0), width - 1)),
            int(min(max(np.floor(np.clip(p[1], -1e18, 1e18)), 0), height - 1)))


def _expected_pixel(p, cell):
    """``(row, col)`` of point ``p`` when inside the frame, else the border sides it must be on."""
    ix, iy = cell
    col = np.floor(p[0]) - ix + HALF
    row = iy + HALF - np.floor(p[1])
    if 0 <= row < FRAME and 0 <= col < FRAME:
        return (int(row), int(col)), None
    sides = []
    if col >= FRAME:
        sides.append(("col", FRAME - 1))
    if col < 0:
        sides.append(("col", 0))
    if row >= FRAME:
        sides.append(("row", FRAME - 1))
    if row < 0:
        sides.append(("row", 0))
    return None, sides


def _on_any_side(rc, sides):
    """The mark at ``rc`` is on the border, on (one of) the side(s) the point lies beyond."""
    return any((rc[0] if kind == "row" else rc[1]) == index for kind, index in sides)


def _covered_by_shepherd(rc):
    return HALF - 1 <= rc[0] <= HALF + 1 and HALF - 1 <= rc[1] <= HALF + 1


def _check_point_mark(frame, value, p, cell, later_cover):
    """Exactly one ``value`` pixel at the documented place, unless ``later_cover(rc)``."""
    where = np.argwhere(frame == value)
    own, sides = _expected_pixel(p, cell)
    if own is not None:
        if later_cover(own):
            assert len(where) == 0 or (len(where) == 1 and tuple(where[0]) == own)
        else:
            assert [tuple(w) for w in where] == [own], f"{value} at {where.tolist()}, expected {own}"
        return
    if len(where) == 0:
        return  # its border pixel was covered by a later mark (checked by the caller's counts)
    assert len(where) == 1, f"{len(where)} pixels of {value}"
    assert _on_any_side(tuple(where[0]), sides), f"{value} at {where[0].tolist()}, not on {sides}"


def _valid_frame_over_static_crop(frames, centre):
    """The one frame of ``frames``, checked: (1, 84, 84) uint8 of the documented classes, and
    every pixel that is not a mark is the static layer's crop about ``centre``'s cell; returns
    (frame, cell)."""
    assert frames.shape == (1, FRAME, FRAME) and frames.dtype == np.uint8
    f = frames[0]
    assert set(np.unique(f).tolist()) <= CLASSES
    cell = _cell(centre, LAYER.width_cells, LAYER.height_cells)
    static = np.empty((FRAME, FRAME), dtype=np.uint8)
    LAYER.crop(*cell, static)
    marks = np.isin(f, [SHEEP, SUBGOAL, GOAL, SHEPHERD])
    np.testing.assert_array_equal(f[~marks], static[~marks])
    return f, cell


@settings(max_examples=max(10, EXAMPLES))
@given(shepherd=POINT, sheep=st.lists(POINT, min_size=1, max_size=6), goal=POINT,
       subgoal=st.none() | POINT, mode=st.sampled_from(["circle", "pixels"]))
@example(shepherd=(1e300, 1e300), sheep=[(0.0, 0.0)], goal=(125.0, 125.0), subgoal=None, mode="pixels")
@example(shepherd=(100.0, 100.0), sheep=[(1e300, 1e300), (1e300, 1e300)], goal=(100.0, 300.0), subgoal=None,
         mode="circle")
@example(shepherd=(125.0, 125.0), sheep=[(125.0, 125.0), (1e12, 125.0)], goal=(0.0, 0.0), subgoal=None,
         mode="circle")
@example(shepherd=(-1e300, 250.0), sheep=[(-1e300, 1e300), (0.0, 0.0)], goal=(-1e300, -1e300), subgoal=(1e300, 0.0),
         mode="circle")
def test_any_positions_give_a_valid_frame_with_the_documented_marks(shepherd, sheep, goal, subgoal, mode):
    """The shepherd-centred view: valid frame, static crop, shepherd square, goal, sub-goal, sheep."""
    sheep_a = np.array(sheep, dtype=np.float64)[None]
    sub = None if subgoal is None else np.array([subgoal])
    frames = render_batch(LAYER, np.array([shepherd]), sheep_a, np.array([goal]), sub, sheep_mode=mode)
    f, cell = _valid_frame_over_static_crop(frames, shepherd)
    # shepherd: exactly its square
    square = np.zeros((FRAME, FRAME), dtype=bool)
    square[HALF - 1:HALF + 2, HALF - 1:HALF + 2] = True
    np.testing.assert_array_equal(f == SHEPHERD, square)
    # goal: drawn after the sub-goal and the sheep, covered only by the shepherd
    _check_point_mark(f, GOAL, goal, cell, _covered_by_shepherd)
    goal_own, goal_sides = _expected_pixel(goal, cell)
    if goal_own is not None and not _covered_by_shepherd(goal_own):
        assert (f == GOAL).sum() == 1
    elif goal_own is None:
        assert (f == GOAL).sum() == 1  # a border mark is never under the central square
    if subgoal is not None:
        goal_rc = tuple(np.argwhere(f == GOAL)[0]) if (f == GOAL).any() else None
        _check_point_mark(f, SUBGOAL, subgoal, cell, lambda rc: _covered_by_shepherd(rc) or rc == goal_rc)
    # sheep
    covered = np.isin(f, [SUBGOAL, GOAL, SHEPHERD])
    if mode == "pixels":
        for p in sheep:
            own, sides = _expected_pixel(p, cell)
            if own is not None:
                r0, r1 = max(own[0] - 1, 0), min(own[0] + 2, FRAME)
                c0, c1 = max(own[1] - 1, 0), min(own[1] + 2, FRAME)
                patch, hidden = f[r0:r1, c0:c1], covered[r0:r1, c0:c1]
                assert np.all((patch == SHEEP) | hidden), f"sheep {p} not marked at {own}"
            else:
                border = np.zeros((FRAME, FRAME), dtype=bool)
                for kind, index in sides:
                    if kind == "row":
                        border[index] = True
                    else:
                        border[:, index] = True
                assert np.any(f[border] == SHEEP), f"sheep {p}: no SHEEP pixel on its border side {sides}"
    else:
        pos = np.array(sheep, dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            centre = pos.mean(axis=0)
            radius = np.sqrt(np.max(np.sum((pos - centre) ** 2, axis=-1)))
            near = (np.all(np.isfinite(centre)) and np.isfinite(radius)
                    and np.max(np.abs(centre - np.floor(np.clip(shepherd, -1e18, 1e18)) - 0.5)) + max(radius, 1.0) < 2.5)
        assert near or (f == SHEEP).any(), "no SHEEP mark left in circle mode"


@settings(max_examples=max(10, EXAMPLES // 2))
@given(shepherd=POINT, centre=POINT, sheep=st.lists(POINT, min_size=1, max_size=4), goal=POINT)
@example(shepherd=(1e300, -1e300), centre=(125.0, 125.0), sheep=[(125.0, 125.0)], goal=(0.0, 0.0))
def test_a_frame_centred_elsewhere_marks_the_shepherd_and_the_goal(shepherd, centre, sheep, goal):
    """``centre_pos`` view: valid frame, static crop around the centre cell, the shepherd a 3 x 3
    square (clipped at the frame edge) at its pixel or its border side, and one GOAL pixel."""
    frames = render_batch(LAYER, np.array([shepherd]), np.array(sheep)[None], np.array([goal]),
                          centre_pos=np.array([centre]))
    f, cell = _valid_frame_over_static_crop(frames, centre)
    where = np.argwhere(f == SHEPHERD)
    assert 4 <= len(where) <= 9  # a 3 x 3 square, clipped to 2 x 2 at worst (a corner)
    own, sides = _expected_pixel(shepherd, cell)
    if own is not None:
        assert (f[own] == SHEPHERD), f"shepherd pixel {own} not marked"
    else:
        assert any(_on_any_side(tuple(w), sides) for w in where), f"shepherd mark not on {sides}"
    goal_own, _ = _expected_pixel(goal, cell)
    n_goal = int((f == GOAL).sum())
    assert n_goal <= 1
    if n_goal == 0:  # only the shepherd's square (drawn last) may cover it
        assert goal_own is None or f[goal_own] == SHEPHERD
