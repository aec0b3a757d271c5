"""Sum-tree, proportional sampling, importance weights, frame de-duplication, checkpoints."""

import numpy as np
import pytest

from herd_policy.replay import PrioritizedReplay, ReplayConfig, SumTree, linear_schedule

SHAPE = (6, 6)  # small frames keep the tests fast; the layout is the same at 84 x 84


def test_sum_tree_totals_and_updates():
    tree = SumTree(5)  # not a power of two: 8 leaves, 3 padding
    tree.set(np.arange(5), [1.0, 2.0, 3.0, 4.0, 5.0])
    assert tree.total == 15.0
    tree.set([1, 1, 4], [10.0, 7.0, 0.0])  # repeated index: last wins
    assert tree.total == pytest.approx(1 + 7 + 3 + 4)
    assert tree.get([1, 4]).tolist() == [7.0, 0.0]
    # every internal node equals the sum of its children
    t = tree.tree
    assert np.allclose(t[1:tree.size], t[2:2 * tree.size:2] + t[3:2 * tree.size:2])
    with pytest.raises(ValueError):
        tree.set([5], [1.0])
    with pytest.raises(ValueError):
        tree.set([0], [-1.0])


def test_sum_tree_find_boundaries():
    tree = SumTree(4)
    tree.set(np.arange(4), [1.0, 2.0, 0.0, 4.0])
    values = [0.0, 0.999, 1.0, 2.999, 3.0, 6.999]
    assert tree.find(values).tolist() == [0, 0, 1, 1, 3, 3]  # leaf 2 (priority 0) is never found


def test_sum_tree_proportional_retrieval_chi_square():
    rng = np.random.default_rng(0)
    p = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 5.0, 0.5, 8.5])
    tree = SumTree(8)
    tree.set(np.arange(8), p)
    counts = np.bincount(tree.find(rng.random(200_000) * tree.total), minlength=8)
    expected = 200_000 * p / p.sum()
    nz = expected > 0
    chi2 = np.sum((counts[nz] - expected[nz]) ** 2 / expected[nz])
    assert counts[4] == 0 and chi2 < 24.3  # 7 dof, p = 0.001


def fill(buf, n, rng, env=0):
    """Add n single-env transitions of a never-ending episode whose frames are distinct."""
    from collections import deque
    frames = deque([np.full(SHAPE, 0, np.uint8)] * 4, maxlen=4)
    out = []
    for t in range(n):
        obs = np.stack(frames)
        frames.append(rng.integers(0, 256, SHAPE, dtype=np.uint8))
        nxt = np.stack(frames)
        slot = buf.add(obs[None], [t % 8], [float(t)], nxt[None], [False], env_ids=[env])[0]
        out.append((slot, obs, nxt))
    return out


def small(capacity=64, **kw):
    return PrioritizedReplay(ReplayConfig(capacity=capacity, frame_shape=SHAPE, **kw), rng=123)


def test_proportional_sampling_frequencies_and_weights():
    buf = small(capacity=8, alpha=1.0)
    fill(buf, 8, np.random.default_rng(1))
    td = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 5.0, 0.25, 8.25])
    buf.update_priorities(np.arange(8), td)
    p = td + buf.config.priority_eps
    counts = np.zeros(8)
    for _ in range(4000):
        b = buf.sample(32, beta=0.5)
        counts += np.bincount(b.indices, minlength=8)
    expected = counts.sum() * p / p.sum()
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < 24.3  # stratification lowers the variance further
    # importance weights: (n P)^-beta / max, so w_i / w_j = (P_j / P_i)^beta and max = 1
    b = buf.sample(32, beta=0.5)
    probs = p[b.indices] / p.sum()
    w = (8 * probs) ** -0.5
    assert np.allclose(b.weights, w / w.max(), rtol=1e-5)
    assert b.weights.max() == pytest.approx(1.0) and b.weights.dtype == np.float32


def test_alpha_shapes_priorities_and_new_get_max():
    buf = small(capacity=4, alpha=0.6)
    fill(buf, 2, np.random.default_rng(0))
    assert np.allclose(buf.tree.get([0, 1]), 1.0)  # initial max priority 1
    buf.update_priorities([0, 1], [3.0, -0.5])
    assert np.allclose(buf.tree.get([0, 1]), np.array([3.0, 0.5]) ** 0.6 + 0.0, rtol=1e-5)
    fill(buf, 1, np.random.default_rng(5), env=1)
    assert buf.tree.get([2])[0] == pytest.approx((3.0 + 1e-6) ** 0.6)  # new: max seen so far


def test_beta_annealing():
    buf = small(beta_steps=1000)
    assert buf.beta(0) == pytest.approx(0.4) and buf.beta(500) == pytest.approx(0.7)
    assert buf.beta(1000) == buf.beta(10**6) == pytest.approx(1.0)
    assert linear_schedule(5, 1.0, 0.0, 0) == 0.0


def test_stored_stacks_come_back_exactly_and_one_frame_per_step():
    buf = small(capacity=50)
    rng = np.random.default_rng(2)
    record = {slot: (o, n) for slot, o, n in fill(buf, 40, rng)}
    # start stack of 4 equal frames: 1 frame, + 1 per transition
    assert buf.frames_written == 1 + 40 and len(buf) == 40
    b = buf.sample(32, beta=1.0)
    for k, slot in enumerate(b.indices):
        assert np.array_equal(b.obs[k], record[slot][0]) and np.array_equal(b.next_obs[k], record[slot][1])
        assert b.reward[k] == float(slot) and b.action[k] == slot % 8


def test_interleaved_envs_episode_ends_and_eviction():
    # tiny frame ring: episodes of 1-3 steps with distinct start frames force evictions
    buf = small(capacity=20, frame_reserve=8)
    rng = np.random.default_rng(7)
    record = {}
    stacks = [None, None]
    for t in range(300):
        obs_b, nxt_b, term, trunc = [], [], [], []
        for e in range(2):
            if stacks[e] is None:
                stacks[e] = rng.integers(0, 256, (4,) + SHAPE, dtype=np.uint8)  # 4 distinct frames
            nxt = np.concatenate([stacks[e][1:], rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
            obs_b.append(stacks[e])
            nxt_b.append(nxt)
            end = rng.random() < 0.4
            term.append(end and e == 0)
            trunc.append(end and e == 1)
            stacks[e] = None if end else nxt
        slots = buf.add(np.stack(obs_b), [1, 2], [0.0, 1.0], np.stack(nxt_b), term, trunc, env_ids=[5, 9])
        for k, s in enumerate(slots):
            record[s] = (obs_b[k], nxt_b[k], term[k])
        if len(buf):
            b = buf.sample(8, beta=0.4)
            for k, s in enumerate(b.indices):
                assert buf.alive[s]
                assert np.array_equal(b.obs[k], record[s][0]) and np.array_equal(b.next_obs[k], record[s][1])
                assert b.terminated[k] == float(record[s][2])
    assert buf.evicted > 0 and 0 < len(buf) <= 20


def test_state_dict_round_trip(tmp_path):
    buf = small(capacity=30)
    fill(buf, 45, np.random.default_rng(3))  # wrapped around
    buf.update_priorities(np.arange(10), np.linspace(0.1, 3.0, 10))
    path = tmp_path / "replay.npz"
    buf.save(path)
    clone = PrioritizedReplay.load(path)
    assert clone.config == buf.config and len(clone) == len(buf)
    assert np.array_equal(clone.tree.tree, buf.tree.tree)
    a, b = buf.sample(16, step=100), clone.sample(16, step=100)  # same Generator state
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    # both continue identically (streams restored: the next obs is recognised, 1 frame written)
    rng1, rng2 = np.random.default_rng(9), np.random.default_rng(9)
    n0 = clone.frames_written
    obs = buf.frames[buf.next_serial[(buf.added - 1) % 30] % buf.config.frame_slots]
    nxt = np.concatenate([obs[1:], rng1.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
    nxt2 = np.concatenate([obs[1:], rng2.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
    buf.add(obs[None], [0], [0.0], nxt[None], [False], env_ids=[0])
    clone.add(obs[None], [0], [0.0], nxt2[None], [False], env_ids=[0])
    assert clone.frames_written == n0 + 1
    for x, y in zip(buf.sample(16), clone.sample(16)):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    with pytest.raises(ValueError, match="config"):
        small(capacity=31).load_state_dict(buf.state_dict())


def test_files_of_the_removed_n_step_option_load_at_one_step_only(tmp_path):
    """Replay files written up to commit d7f5dfe carry ``n_step`` (and n-step links): a 1-step
    buffer's file resumes, an n-step one is refused by name."""
    buf = small(capacity=30)
    fill(buf, 12, np.random.default_rng(4))
    state = buf.state_dict()
    for n_step in (1, 3):
        config = {**state["meta"]["config"], "n_step": n_step}
        old = {**state, "succ": np.full(30, -1), "meta": {**state["meta"], "config": config}}
        clone = small(capacity=30)
        if n_step == 1:
            clone.load_state_dict(old)
            assert clone.added == buf.added and np.array_equal(clone.tree.tree, buf.tree.tree)
        else:
            with pytest.raises(ValueError, match="n_step=3"):
                clone.load_state_dict(old)


def test_default_memory_budget():
    cfg = ReplayConfig()
    assert cfg.capacity == 20_000 and cfg.alpha == 0.6 and (cfg.beta_start, cfg.beta_end) == (0.4, 1.0)
    assert cfg.memory_bytes() < 200e6  # ~178 MB of frames at 20k, far under 1.5 GB


def test_errors():
    buf = small()
    with pytest.raises(ValueError, match="empty"):
        buf.sample(4)
    with pytest.raises(ValueError, match="uint8"):
        buf.add(np.zeros((1, 4) + SHAPE), [0], [0.0], np.zeros((1, 4) + SHAPE), [False])
    with pytest.raises(ValueError, match="alpha"):
        ReplayConfig(alpha=1.5)
