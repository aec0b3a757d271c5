"""Pixel tests of the local-view renderer and the frame stack."""

import numpy as np
import pytest

from herd_policy.render import (BACKGROUND, FRAME, GOAL, OBSTACLE, OUTSIDE, SHEEP, SHEEP_MODES, SHEPHERD, SUBGOAL,
                                FrameStack, StaticLayer, flock_circle, render, render_batch)
from herd_sim.geometry import rectangle
from herd_sim.scenarios import make_scene
from herd_sim.world import World

OPEN = World(250.0, 250.0, (), np.array([200.0, 200.0]), 25.0)
# Square obstacle covering x in [120, 140], y in [90, 110] (integer edges: exact rasterization).
BOX = World(250.0, 250.0, (rectangle((130.0, 100.0), 20.0, 20.0),), np.array([200.0, 200.0]), 25.0)
S = np.array([100.5, 100.5])  # shepherd at a cell centre: frame coordinates u = v = 42
FAR_SHEEP = np.array([[30.0, 30.0], [32.0, 31.0]])  # far outside the frame (bottom-left)


@pytest.fixture(scope="module")
def open_layer():
    return StaticLayer.from_world(OPEN)


def values(frame):
    return {int(v): int(n) for v, n in zip(*np.unique(frame, return_counts=True))}


def test_shepherd_square_at_centre(open_layer):
    f = render(open_layer, S, FAR_SHEEP, OPEN.goal)
    assert f.shape == (FRAME, FRAME) and f.dtype == np.uint8
    assert np.all(f[41:44, 41:44] == SHEPHERD)
    assert values(f)[SHEPHERD] == 9


def test_a_frame_centred_on_the_shepherd_is_the_default_view():
    rng = np.random.default_rng(4)
    layer = StaticLayer.from_world(BOX)
    shepherd = rng.uniform(10, 240, size=(6, 2))
    sheep = rng.uniform(10, 240, size=(6, 1, 2)) + rng.normal(0, 5, size=(6, 3, 2))
    goal, sub = np.tile(BOX.goal, (6, 1)), rng.uniform(0, 250, size=(6, 2))
    np.testing.assert_array_equal(render_batch(layer, shepherd, sheep, goal, sub, centre_pos=shepherd),
                                  render_batch(layer, shepherd, sheep, goal, sub))


def test_a_flock_centred_frame_draws_the_shepherd_where_it_stands(open_layer):
    sheep = np.array([[120.5, 90.5], [110.5, 90.5]])  # centre (115.5, 90.5): pixel (42, 42), radius 5
    centre = sheep.mean(axis=0)
    near = np.array([125.5, 100.5])  # 10 px right, 10 px up of the centre: pixel (32, 52)
    f = render_batch(open_layer, near[None], sheep[None], OPEN.goal[None], centre_pos=centre[None])[0]
    assert np.all(f[31:34, 51:54] == SHEPHERD) and values(f)[SHEPHERD] == 9
    assert f[42, 37] == SHEEP and f[42, 47] == SHEEP  # the flock circle about the frame's centre
    far = np.array([115.5, 200.5])  # 110 px above the centre: a mark on the top border, centre column
    g = render_batch(open_layer, far[None], sheep[None], OPEN.goal[None], centre_pos=centre[None])[0]
    assert np.all(g[0:2, 41:44] == SHEPHERD) and SHEPHERD not in g[2:]
    with pytest.raises(ValueError, match="centre_pos"):
        render_batch(open_layer, near[None], sheep[None], OPEN.goal[None], centre_pos=np.zeros((2, 2)))


@pytest.mark.parametrize("goal, pixel", [
    ((200.5, 100.5), (42, 83)),  # far right: right border, shepherd's row
    ((100.5, 200.5), (0, 42)),  # far up: top row (row 0 = highest y)
    ((100.5, 0.5), (83, 42)),  # far down
    ((0.5, 100.5), (42, 0)),  # far left
    ((0.5, 0.5), (83, 1)),  # down-left diagonal: t = 41/100 -> (u, v) = (1, 83)
    ((120.5, 110.5), (32, 62)),  # inside the frame: its own pixel
])
def test_goal_pixel_and_border_mark(open_layer, goal, pixel):
    f = render(open_layer, S, FAR_SHEEP, np.array(goal))
    assert values(f)[GOAL] == 1
    assert f[pixel] == GOAL


def test_subgoal_pixel_and_nan(open_layer):
    f = render(open_layer, S, FAR_SHEEP, OPEN.goal, subgoal=np.array([110.5, 90.5]))
    assert f[52, 52] == SUBGOAL and values(f)[SUBGOAL] == 1
    g = render(open_layer, S, FAR_SHEEP, OPEN.goal, subgoal=np.array([np.nan, np.nan]))
    assert SUBGOAL not in values(g)
    h = render(open_layer, S, FAR_SHEEP, OPEN.goal, subgoal=np.array([100.5, 300.0]))  # off-frame above
    assert h[0, 42] == SUBGOAL


def test_circle_radius_in_pixels(open_layer):
    centre = np.array([80.5, 120.5])  # pixel (row 22, col 22)
    sheep = centre + np.array([[10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [0.0, -10.0]])
    c, r = flock_circle(sheep)
    assert np.allclose(c, centre) and r == pytest.approx(10.0)
    f = render(open_layer, S, sheep, OPEN.goal)
    for p in [(22, 32), (22, 12), (12, 22), (32, 22)]:  # the ring's extreme pixels
        assert f[p] == SHEEP
    assert f[22, 22] == BACKGROUND  # hollow
    rows, cols = np.nonzero(f == SHEEP)
    dist = np.hypot(rows - 22, cols - 22)
    assert dist.min() >= 9.0 and dist.max() <= 11.0 and len(rows) > 40


def test_circle_partially_inside_is_clipped(open_layer):
    sheep = np.array([[150.5, 100.5 + 20.0], [150.5, 100.5 - 20.0]])  # centre u = 92 (off-frame), r = 20
    f = render(open_layer, S, sheep, OPEN.goal)
    rows, cols = np.nonzero(f == SHEEP)
    assert len(rows) > 0 and cols.min() >= 72  # only the left arc of the ring: u >= 92 - 20
    assert np.all(np.abs(np.hypot(cols - 92, rows - 42) - 20) <= 1.0)


def test_circle_completely_outside_marks_border(open_layer):
    sheep = np.array([[200.5, 100.5], [202.5, 100.5]])  # centre 101 px to the right, r = 1
    f = render(open_layer, S, sheep, OPEN.goal)
    rows, cols = np.nonzero(f == SHEEP)
    assert set(cols) == {82, 83} and set(rows) == {41, 42, 43}  # 3 x 3 mark clipped to 3 x 2


def test_pixel_mode_squares_and_border_marks(open_layer):
    sheep = np.array([[90.5, 110.5], [100.5, 250.0 - 0.5]])  # one inside (row 32, col 32), one far up
    f = render(open_layer, S, sheep, OPEN.goal, sheep_mode="pixels")
    assert np.all(f[31:34, 31:34] == SHEEP)
    assert np.all(f[0:2, 41:44] == SHEEP)  # border mark on the top row, clipped to 2 x 3
    assert values(f)[SHEEP] == 9 + 6


def test_obstacle_pixels_exact_for_axis_aligned_box():
    layer = StaticLayer.from_world(BOX)
    f = render(layer, S, FAR_SHEEP, BOX.goal)
    assert f[42, 72] == OBSTACLE  # the cell (130, 100)
    # Cells x 120..139 -> cols 62..81 and y 90..109 -> rows 33..52.
    expected = np.zeros((FRAME, FRAME), dtype=bool)
    expected[33:53, 62:82] = True
    assert np.array_equal(f == OBSTACLE, expected)


def test_obstacle_pixels_match_geometry_on_filter_scene():
    scene = make_scene("filter-0", 0)
    layer = StaticLayer.from_world(scene.world)
    shepherd = np.array([125.3, 125.7])
    f = render(layer, shepherd, FAR_SHEEP, scene.world.goal)
    ix, iy = 125, 125
    cols, rows = np.meshgrid(np.arange(FRAME), np.arange(FRAME))
    centres = np.stack([ix - 42 + cols + 0.5, iy + 42 - rows + 0.5], axis=-1).reshape(-1, 2)
    truth = ~scene.world.is_free(centres).reshape(FRAME, FRAME)
    mask = np.ones((FRAME, FRAME), dtype=bool)
    mask[41:44, 41:44] = False  # the shepherd square covers the static layer there
    assert truth[mask].sum() > 500
    # A cell is an obstacle pixel exactly when its centre is not free (seams included).
    assert np.array_equal((f == OBSTACLE)[mask], truth[mask])


def test_outside_world_near_walls(open_layer):
    f = render(open_layer, np.array([5.5, 100.5]), FAR_SHEEP, OPEN.goal)
    # cells x = 5 - 42 + c < 0  <=>  c <= 36
    assert np.all(f[:, :37] == OUTSIDE) and np.all(f[:, 37] != OUTSIDE)
    g = render(open_layer, np.array([100.5, 245.5]), FAR_SHEEP, OPEN.goal)
    # cells y = 245 + 42 - r >= 250  <=>  r <= 37
    assert np.all(g[:38] == OUTSIDE) and np.all(g[38] != OUTSIDE)
    h = render(open_layer, np.array([250.0, 0.0]), FAR_SHEEP, OPEN.goal)  # on the corner: clamped
    assert np.all(h[41:44, 41:44] == SHEPHERD) and h[0, 83] == OUTSIDE and h[83, 0] == OUTSIDE


def test_batched_render_equals_per_env():
    worlds = [OPEN, BOX, make_scene("fences-3", 1).world]
    layers = [StaticLayer.from_world(w) for w in worlds]
    rng = np.random.default_rng(3)
    shepherd = rng.uniform(20, 230, size=(3, 2))
    sheep = shepherd[:, None, :] + rng.uniform(-40, 40, size=(3, 5, 2))
    goal = np.stack([w.goal for w in worlds])
    subgoal = shepherd + rng.uniform(-60, 60, size=(3, 2))
    for mode in SHEEP_MODES:
        batch = render_batch(layers, shepherd, sheep, goal, subgoal, sheep_mode=mode)
        for k in range(3):
            single = render(layers[k], shepherd[k], sheep[k], goal[k], subgoal[k], sheep_mode=mode)
            assert np.array_equal(batch[k], single)


def test_sheep_always_visible_fuzz(open_layer):
    rng = np.random.default_rng(0)
    for _ in range(200):
        shepherd = rng.uniform(1, 249, size=(1, 2))
        sheep = rng.uniform(1, 249, size=(1, 1, 2)) + rng.normal(0, 8, size=(1, 4, 2))
        for mode in SHEEP_MODES:
            f = render_batch(open_layer, shepherd, sheep, OPEN.goal[None], sheep_mode=mode)
            assert (f == SHEEP).any()


def test_bad_inputs_raise(open_layer):
    with pytest.raises(ValueError, match="sheep_mode"):
        render(open_layer, S, FAR_SHEEP, OPEN.goal, sheep_mode="blobs")
    with pytest.raises(ValueError, match="sheep_pos"):
        render_batch(open_layer, S[None], FAR_SHEEP, OPEN.goal[None])


def test_frame_stack_order_and_reset():
    stack = FrameStack(2)
    a = np.full((2, FRAME, FRAME), 1, np.uint8)
    obs = stack.reset(a)
    assert obs.shape == (2, 4, FRAME, FRAME) and np.all(obs == 1)
    for v in (2, 3):
        obs = stack.push(np.full((2, FRAME, FRAME), v, np.uint8))
    assert [int(obs[0, k, 0, 0]) for k in range(4)] == [1, 1, 2, 3]  # oldest first
    obs[0] = 99  # a copy: the stack is untouched
    obs = stack.reset(np.full((1, FRAME, FRAME), 7, np.uint8), envs=[1])
    assert [int(obs[1, k, 0, 0]) for k in range(4)] == [7, 7, 7, 7]
    assert [int(obs[0, k, 0, 0]) for k in range(4)] == [1, 1, 2, 3]


def test_layer_from_the_published_map_equals_the_layer_from_the_world():
    from herd_sim.messages import grid_to_array, occupancy_grid, sim_time
    from herd_sim.scenarios import make_scene

    world = make_scene("filter-0", 0).world
    blocked, resolution, origin = grid_to_array(occupancy_grid(world, sim_time(0, 0.05)))
    assert resolution == 1.0 and np.array_equal(origin, [0.0, 0.0])
    assert np.array_equal(StaticLayer.from_world(world).image, StaticLayer.from_occupancy(blocked).image)
