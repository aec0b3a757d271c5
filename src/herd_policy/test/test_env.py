"""The learning environment's contract (spaces, auto-reset, reward wiring, determinism)."""

import numpy as np
import pytest

from herd_policy.env import EnvConfig, HerdEnv, HerdVecEnv
from herd_policy.render import SHEPHERD
from herd_sim.params import SimConfig

SIM = SimConfig().replace(episode={"violations": True, "max_steps": 200})


def test_observation_is_a_uint8_stack_with_the_shepherd_in_the_middle():
    env = HerdVecEnv(2, SIM, seed=1)
    obs = env.observation()
    assert obs.shape == (2, 4, 84, 84) and obs.dtype == np.uint8
    assert np.all(obs[:, :, 41:44, 41:44] == SHEPHERD)


def test_same_seed_same_rollout():
    a, b = HerdVecEnv(2, SIM, seed=5), HerdVecEnv(2, SIM, seed=5)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.integers(0, 8, 2)
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[1], rb[1])


def test_finished_environments_reset_and_report_their_episode():
    env = HerdVecEnv(3, SIM, seed=2)
    seen = []
    for _ in range(120):
        _, reward, term, trunc, infos = env.step(np.zeros(3, dtype=int))
        assert np.all(np.isfinite(reward))
        for i, info in enumerate(infos):
            if info:
                assert term[i] or trunc[i]
                assert info["final_observation"].shape == (4, 84, 84)
                seen.append(info["episode"]["status"])
    assert seen and set(seen) <= {"violation", "timeout", "success"}
    assert env.episode_counter > 3


def _away_action(env):
    """The action pointing the shepherd straight away from the flock centre."""
    s = env.sim.state
    away = s.shepherd_pos[0] - s.sheep_pos[0].mean(axis=0)
    return np.array([int(round(np.degrees(np.arctan2(away[1], away[0])) / 45.0)) % 8])


def test_violation_patience_charges_the_penalties_then_the_termination_once():
    sim = SimConfig().replace(episode={"violations": True, "max_steps": 2000, "violation_patience": 50})
    env = HerdVecEnv(1, sim, EnvConfig(scenarios=("filter-0",)), seed=3)
    past, final = [], None
    for _ in range(300):
        _, reward, term, _, infos = env.step(_away_action(env))
        if infos[0]:
            final = (infos[0]["episode"]["status"], float(reward[0]))
            break
        if env.sim.violating_steps[0] > 0:
            past.append(float(reward[0]))
    assert final is not None and final[0] == "violation"
    # 50 steps past a limit = 10 decisions that still run: per-threshold penalties (-10 or -20,
    # plus a moving reward of at most ~12 in size), never the -50 termination penalty ...
    assert len(past) >= 9 and all(-45.0 < r < 0.0 for r in past), past
    # ... which the decision that ends the episode gets.
    assert final[1] < -35.0, final


def test_bad_actions_are_refused():
    env = HerdVecEnv(1, SIM, seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.array([8]))


def test_gymnasium_single_env_view():
    env = HerdEnv(SIM, EnvConfig(scenarios=("open",)))
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and obs.shape == (4, 84, 84)
