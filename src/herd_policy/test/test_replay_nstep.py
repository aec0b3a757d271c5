"""N-step returns of the replay: sums along each stream, stopping at episode ends and at the
newest stored transition, never across environments, restarts or overwritten slots."""

import numpy as np
import pytest

from herd_policy.replay import PrioritizedReplay, ReplayConfig

SHAPE = (5, 5)


def nstep_buffer(capacity=64, n_step=3, **kw):
    return PrioritizedReplay(ReplayConfig(capacity=capacity, frame_shape=SHAPE, n_step=n_step, **kw), rng=4)


class Streams:
    """Drives several environments' episodes into a buffer and remembers every transition, so
    the expected n-step return of any slot can be computed by walking its own episode."""

    def __init__(self, buf, n_envs, rng, p_end=0.15):
        self.buf, self.rng, self.p_end = buf, rng, p_end
        self.stacks = [None] * n_envs
        self.episode = [[] for _ in range(n_envs)]  # per env: transitions of the running episode
        self.by_slot = {}  # slot -> (episode list, position in it)

    def _frame(self):
        return self.rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)

    def step(self):
        n = len(self.stacks)
        obs_b, nxt_b, rew, term, trunc = [], [], [], [], []
        for e in range(n):
            if self.stacks[e] is None:
                self.stacks[e] = np.repeat(self._frame(), 4, axis=0)
                self.episode[e] = []
            nxt = np.concatenate([self.stacks[e][1:], self._frame()])
            end = self.rng.random() < self.p_end
            kind = self.rng.integers(2)
            obs_b.append(self.stacks[e])
            nxt_b.append(nxt)
            rew.append(float(self.rng.integers(-5, 6)))
            term.append(bool(end and kind == 0))
            trunc.append(bool(end and kind == 1))
        slots = self.buf.add(np.stack(obs_b), np.zeros(n, int), rew, np.stack(nxt_b), term, trunc,
                             env_ids=np.arange(n))
        for e, s in enumerate(slots):
            self.episode[e].append({"reward": rew[e], "term": term[e], "next": nxt_b[e]})
            self.by_slot[int(s)] = (self.episode[e], len(self.episode[e]) - 1)
            self.stacks[e] = None if term[e] or trunc[e] else nxt_b[e]

    def expected(self, slot, gamma):
        """(return, next stack, terminated, discount) of the n-step row starting at ``slot``."""
        episode, i = self.by_slot[int(slot)]
        ret, disc = 0.0, 1.0
        for k in range(self.buf.config.n_step):
            t = episode[i + k]
            ret += disc * t["reward"]
            disc *= gamma
            if t["term"] or i + k + 1 >= len(episode):
                break
        return ret, t["next"], t["term"], disc


def test_single_stream_sums_three_rewards_and_bootstraps_from_the_third_next_obs():
    buf = nstep_buffer(n_step=3)
    frames = [np.full(SHAPE, v, np.uint8) for v in range(1, 20)]
    hist = [np.stack([frames[max(0, t + j - 3)] for j in range(4)]) for t in range(9)]  # obs_t = hist[t]
    for t in range(8):
        buf.add(hist[t][None], [t % 8], [float(t + 1)], hist[t + 1][None], [False], env_ids=[0])
    r, last, done, disc = buf.n_step_returns([0, 5, 6, 7], gamma=0.5)
    assert r.tolist() == [1 + 0.5 * 2 + 0.25 * 3, 6 + 0.5 * 7 + 0.25 * 8, 7 + 0.5 * 8, 8.0]
    assert last.tolist() == [2, 7, 7, 7]  # the newest transitions have no successor yet: shorter
    assert disc.tolist() == [0.125, 0.125, 0.25, 0.5] and not done.any()
    b = buf.sample(8, beta=1.0, gamma=0.5)
    for k, s in enumerate(b.indices):
        end = min(int(s) + 2, 7)
        assert np.array_equal(b.next_obs[k], hist[end + 1]) and np.array_equal(b.obs[k], hist[int(s)])
        assert b.action[k] == s % 8  # the first transition's action, and its label
    assert b.discount.dtype == np.float32 and b.reward.dtype == np.float32


def test_many_streams_with_episode_ends_match_a_reference_walk_also_after_wrapping():
    rng = np.random.default_rng(11)
    buf = nstep_buffer(capacity=40, n_step=4, frame_reserve=60)
    streams = Streams(buf, n_envs=3, rng=rng)
    gamma = 0.9
    for step in range(200):  # 600 transitions through 40 slots
        streams.step()
        live = np.flatnonzero(buf.alive)
        ret, last, done, disc = buf.n_step_returns(live, gamma)
        b = buf.sample(16, beta=1.0, gamma=gamma)
        for k, s in enumerate(b.indices):
            want_r, want_next, want_term, want_disc = streams.expected(s, gamma)
            assert b.reward[k] == pytest.approx(want_r, rel=1e-6, abs=1e-5)
            assert np.array_equal(b.next_obs[k], want_next)
            assert b.terminated[k] == float(want_term)
            assert b.discount[k] == pytest.approx(want_disc, rel=1e-6)
    assert buf.added == 600 and len(buf) == 40


def test_terminated_rows_stop_and_time_limits_bootstrap():
    buf = nstep_buffer(n_step=5)
    rng = np.random.default_rng(0)

    def episode(env, rewards, end):
        stack = np.repeat(rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8), 4, axis=0)
        first = None
        for t, r in enumerate(rewards):
            nxt = np.concatenate([stack[1:], rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
            last = t == len(rewards) - 1
            slot = buf.add(stack[None], [0], [r], nxt[None], [last and end == "term"], [last and end == "trunc"],
                           env_ids=[env])[0]
            first = slot if first is None else first
            stack = nxt
        return first

    a = episode(0, [1.0, 1.0], "term")
    b = episode(0, [2.0, 2.0], "trunc")
    c = episode(0, [3.0, 3.0, 3.0], "term")  # the same env id: episodes must not chain
    r, last, done, disc = buf.n_step_returns([a, b, c], gamma=0.5)
    assert r.tolist() == [1.5, 3.0, 3 + 1.5 + 0.75]
    assert done.tolist() == [True, False, True]  # the time limit bootstraps (discount 0.25)
    assert disc[1] == pytest.approx(0.25)


def test_a_restarted_environment_does_not_link_two_episodes():
    # the caller restarts env 0 without ending its episode (e.g. training resumed): the new obs
    # differs from the stream's last next_obs, so the old transition's return stops there
    buf = nstep_buffer(n_step=3)
    rng = np.random.default_rng(1)
    s0 = np.repeat(rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8), 4, axis=0)
    n0 = np.concatenate([s0[1:], rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
    s1 = np.repeat(rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8), 4, axis=0)
    n1 = np.concatenate([s1[1:], rng.integers(0, 256, (1,) + SHAPE, dtype=np.uint8)])
    buf.add(s0[None], [0], [1.0], n0[None], [False], env_ids=[0])
    buf.add(s1[None], [0], [7.0], n1[None], [False], env_ids=[0])
    r, last, _, disc = buf.n_step_returns([0], gamma=0.5)
    assert r.tolist() == [1.0] and last.tolist() == [0] and disc.tolist() == [0.5]


def test_links_survive_a_checkpoint_and_keep_growing(tmp_path):
    rng = np.random.default_rng(5)
    buf = nstep_buffer(capacity=30, n_step=3)
    streams = Streams(buf, n_envs=2, rng=rng, p_end=0.05)
    for _ in range(20):
        streams.step()
    buf.save(tmp_path / "r.npz")
    clone = PrioritizedReplay.load(tmp_path / "r.npz")
    live = np.flatnonzero(buf.alive)
    for x, y in zip(buf.n_step_returns(live, 0.9), clone.n_step_returns(live, 0.9)):
        assert np.array_equal(x, y)
    # the clone links its streams' next transitions to the restored newest ones
    streams.buf = clone
    streams.step()
    for s in np.flatnonzero(clone.alive):
        r, _, _, disc = clone.n_step_returns([s], 0.9)
        want_r, _, _, want_disc = streams.expected(s, 0.9)
        assert r[0] == pytest.approx(want_r, rel=1e-6, abs=1e-5) and disc[0] == pytest.approx(want_disc)


def test_one_step_buffers_are_unchanged_and_n_step_needs_gamma():
    one = PrioritizedReplay(ReplayConfig(capacity=8, frame_shape=SHAPE), rng=0)
    streams = Streams(one, n_envs=1, rng=np.random.default_rng(2), p_end=0.0)
    for _ in range(4):
        streams.step()
    b = one.sample(4, gamma=0.5)
    assert b.discount is None and b.reward.tolist() == one.reward[b.indices].tolist()
    many = nstep_buffer(n_step=2)
    Streams(many, n_envs=1, rng=np.random.default_rng(2)).step()
    with pytest.raises(ValueError, match="gamma"):
        many.sample(2)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n_step"):
            ReplayConfig(n_step=bad)
