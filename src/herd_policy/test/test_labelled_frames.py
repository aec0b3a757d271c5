"""DAgger's data set: every observation comes back exactly, each frame is stored once, and the
shards load back to the same data set or fail naming the file."""

import numpy as np
import pytest

from herd_policy.labelled_frames import DatasetError, LabelledFrames, shard_path
from herd_policy.render import FrameStack

SHAPE = (6, 5)


def _streams(n_envs, steps, rng, reset_p=0.2):
    """Observations as a FrameStack makes them (episodes restart at random), with random labels."""
    stack = FrameStack(n_envs, 4, SHAPE)
    obs = stack.reset(rng.integers(0, 255, (n_envs,) + SHAPE, dtype=np.uint8))
    out = []
    for _ in range(steps):
        out.append((obs, rng.integers(0, 8, n_envs)))
        obs = stack.push(rng.integers(0, 255, (n_envs,) + SHAPE, dtype=np.uint8))
        done = rng.random(n_envs) < reset_p
        if done.any():
            obs = stack.reset(rng.integers(0, 255, (n_envs,) + SHAPE, dtype=np.uint8), envs=done)
    return out


def test_observations_come_back_exactly_and_a_continuing_stream_costs_one_frame():
    rng = np.random.default_rng(0)
    data = LabelledFrames(4, SHAPE)
    steps = _streams(3, 40, rng)
    for r, (obs, labels) in enumerate(steps):
        data.add(obs, labels, streams=range(3), round_=r // 10)
    assert len(data) == 120
    every = np.concatenate([o for o, _ in steps])
    # rows were added step by step, 3 per step: sample k of step t is row 3 t + k
    np.testing.assert_array_equal(data.observations(np.arange(120)), every)
    np.testing.assert_array_equal(data.labels(), np.concatenate([lab for _, lab in steps]))
    np.testing.assert_array_equal(data.rounds(), np.repeat(np.arange(4), 30))
    restarted = sum(int(np.sum(~np.all(steps[t][0][:, :3] == steps[t - 1][0][:, 1:], axis=(1, 2, 3))))
                    for t in range(1, 40))
    assert restarted > 5  # episodes did restart
    # a continuing row adds its newest frame; a (re)started one its single repeated first frame
    assert data.n_frames == 120


def test_rows_without_streams_store_their_distinct_frames():
    data = LabelledFrames(4, SHAPE)
    obs = np.zeros((2, 4) + SHAPE, np.uint8)
    obs[0, 2:] = 7  # frames 0,0,7,7: two distinct runs
    obs[1] = np.arange(4)[:, None, None]  # four distinct frames
    data.add(obs, np.array([1, 2]))
    assert data.n_frames == 2 + 4
    np.testing.assert_array_equal(data.observations([0, 1]), obs)


def test_bad_rows_are_refused():
    data = LabelledFrames(4, SHAPE)
    good = np.zeros((2, 4) + SHAPE, np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        data.add(good.astype(np.float32), np.array([0, 1]))
    with pytest.raises(ValueError, match="labels"):
        data.add(good, np.array([0, 8]))
    with pytest.raises(ValueError, match="labels"):
        data.add(good, np.array([0]))
    with pytest.raises(ValueError, match="empty"):
        data.sample(4, np.random.default_rng(0))
    assert len(data) == 0


def test_uniform_sampling_covers_the_data_set():
    rng = np.random.default_rng(1)
    data = LabelledFrames(4, SHAPE)
    for obs, labels in _streams(2, 50, rng):
        data.add(obs, labels, streams=range(2))
    obs, labels = data.sample(5000, np.random.default_rng(2))
    assert obs.shape == (5000, 4) + SHAPE and labels.shape == (5000,)
    # each of the 8 labels appears about as often as in the data set
    want = np.bincount(data.labels(), minlength=8) / len(data)
    got = np.bincount(labels, minlength=8) / 5000
    assert np.abs(got - want).max() < 0.03


def test_shards_load_back_the_same_data_set_and_ignore_unlisted_ones(tmp_path):
    rng = np.random.default_rng(3)
    data = LabelledFrames(4, SHAPE)
    steps = _streams(2, 30, rng)
    for t, (obs, labels) in enumerate(steps):
        data.add(obs, labels, streams=range(2), round_=t // 10)
        if t % 10 == 9:
            data.save_shard(tmp_path)  # streams continue across shards: indices point back
    assert data.n_shards == 3
    two = LabelledFrames.load(tmp_path, 2)
    assert len(two) == 40
    np.testing.assert_array_equal(two.observations(np.arange(40)), data.observations(np.arange(40)))
    three = LabelledFrames.load(tmp_path, 3)
    np.testing.assert_array_equal(three.observations(np.arange(60)), data.observations(np.arange(60)))
    np.testing.assert_array_equal(three.labels(), data.labels())
    # the loaded set grows and saves on as the original would
    three.add(steps[-1][0], steps[-1][1])
    three.save_shard(tmp_path)
    assert LabelledFrames.load(tmp_path, 4).n_samples == 62


def test_missing_corrupt_or_foreign_shards_name_the_file(tmp_path):
    data = LabelledFrames(4, SHAPE)
    data.add(np.zeros((1, 4) + SHAPE, np.uint8), np.array([3]))
    data.save_shard(tmp_path)
    with pytest.raises(DatasetError, match="data_0001.npz is missing"):
        LabelledFrames.load(tmp_path, 2)
    shard_path(tmp_path, 0).write_bytes(b"not a zip file")
    with pytest.raises(DatasetError, match="data_0000.npz is corrupt"):
        LabelledFrames.load(tmp_path, 1)
    np.savez(shard_path(tmp_path, 0), format=np.array("something-else"))
    with pytest.raises(DatasetError, match="not a herd-labelled-frames"):
        LabelledFrames.load(tmp_path, 1)
    with pytest.raises(DatasetError, match="no data shards"):
        LabelledFrames.load(tmp_path / "empty", 0)
