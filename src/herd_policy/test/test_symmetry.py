"""The D4 symmetries: a turned or mirrored local view shows the world turned the same way, and
the actions turn with it."""

import numpy as np
import pytest

from herd_policy.actions import DIRECTIONS
from herd_policy.render import SHEEP, StaticLayer, render
from herd_policy.symmetry import N_SYMMETRIES, augment, transform_actions, transform_frames
from herd_sim.world import World

OPEN = World(250.0, 250.0, (), np.array([125.0, 240.0]), 5.0)
S = np.array([125.5, 125.5])


@pytest.fixture(scope="module")
def layer():
    return StaticLayer.from_world(OPEN)


def _sheep_centroid(frame):
    rows, cols = np.nonzero(frame == SHEEP)
    return np.array([rows.mean(), cols.mean()])


@pytest.mark.parametrize("t", range(N_SYMMETRIES))
def test_a_sheep_in_direction_k_lands_where_a_sheep_in_the_turned_direction_renders(layer, t):
    for k in range(8):
        sheep = S + 20.0 * DIRECTIONS[k]
        seen = transform_frames(render(layer, S, sheep[None], OPEN.goal, sheep_mode="pixels"), t)
        k2 = int(transform_actions(np.array([k]), t)[0])
        want = render(layer, S, (S + 20.0 * DIRECTIONS[k2])[None], OPEN.goal, sheep_mode="pixels")
        # the shepherd's pixel is off the frame's centre by half a pixel: at most 1 px apart
        assert np.abs(_sheep_centroid(seen) - _sheep_centroid(want)).max() <= 1.0, (t, k, k2)


def test_the_eight_symmetries_are_distinct_and_each_has_an_inverse():
    frame = np.arange(84 * 84, dtype=np.int64).reshape(84, 84)
    images = {transform_frames(frame, t).tobytes() for t in range(N_SYMMETRIES)}
    assert len(images) == 8
    for t in range(N_SYMMETRIES):
        perm = transform_actions(np.arange(8), t)
        assert sorted(perm) == list(range(8))  # a permutation of the actions
        back = [u for u in range(N_SYMMETRIES) if np.array_equal(transform_actions(perm, u), np.arange(8))]
        assert len(back) == 1 and np.array_equal(transform_frames(transform_frames(frame, t), back[0]), frame)
    np.testing.assert_array_equal(transform_actions(np.arange(8), 1), (np.arange(8) + 2) % 8)
    np.testing.assert_array_equal(transform_actions(np.arange(8), 4), [4, 3, 2, 1, 0, 7, 6, 5])


def test_augment_transforms_each_row_with_its_action_and_uses_every_symmetry():
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 255, (400, 4, 84, 84), dtype=np.uint8)
    act = rng.integers(0, 8, 400)
    out, out_act = augment(obs, act, np.random.default_rng(1))
    used = set()
    for i in range(400):
        t = [u for u in range(N_SYMMETRIES) if np.array_equal(transform_frames(obs[i], u), out[i])]
        assert len(t) == 1 and out_act[i] == transform_actions(act[i:i + 1], t[0])[0]
        used.add(t[0])
    assert used == set(range(8))
    with pytest.raises(ValueError):
        transform_frames(obs[0], 8)
