"""The herding task as a reinforcement-learning environment (batched and gymnasium).

Spec (one environment; :class:`HerdVecEnv` runs B of them in one batched simulator):
- observation: ``(4, 84, 84)`` uint8, the last 4 local views (``herd_policy.render``): shepherd,
  goal, sub-goal, the flock (circle or pixels), obstacles and the outside of the world. Views,
  sub-goals and geodesic distances come from ``herd_policy.observation.Observer``, which the
  deployed DQN controller uses too: planned and drawn on the world's 1 px occupancy raster (the
  ``map`` topic's), never on the exact obstacle geometry, so training sees what deployment sees;
- action (``EnvConfig.action_space``): ``force`` (the paper's): ``Discrete(8)``, a force of fixed
  magnitude in one of 8 directions with clipped Gaussian angle noise (``herd_policy.actions``),
  held for ``frame_skip`` simulation steps; ``steering``: ``Discrete(angles x rings)``, a point on
  a ring about the flock circle (``herd_policy.steering_actions``) that the complex rule's tracker
  steers to (``herd_policy.steering_executor``), its force held for the decision;
- view centre (``EnvConfig.view_centre``): the shepherd (the paper's local view) or the flock
  centre (the frame then moves with the steering points: docs/results/realizability_steering.md);
- reward: Algorithm 1 of the paper (projection reward toward the sub-goal + geodesic path reward)
  plus violation penalties and the goal reward (``herd_policy.reward``);
- terminated: all sheep in the goal, or a violation (training runs with ``violations`` on; with
  ``violation_patience`` a crossed limit costs the per-threshold penalties until the episode ends);
  truncated: the episode's step limit.
Episodes are drawn from ``scenarios`` in turn (filter-0, filter-1, ... alternate start and goal),
with seeds from the environment's seed stream, and reset automatically (the returned
observation of a finished environment is the first of its next episode; ``info`` has the final
one for bootstrapping).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from herd_planner.params import PlannerParams
from herd_policy.actions import N_ACTIONS, ActionParams, action_to_force
from herd_policy.observation import Observer
from herd_policy.render import FRAME, SHEEP_MODES, FrameStack
from herd_policy.reward import RewardParams, decision_reward, moving_reward, threshold_penalties
from herd_policy.steering_actions import SteeringActionParams
from herd_sim.control import observe
from herd_sim.episode import HerdSim, flock_centre, make_episode
from herd_sim.params import SimConfig


@dataclass(frozen=True)
class EnvConfig:
    """What the learning environment is made of."""

    scenarios: tuple = ("filter-0", "filter-1")
    """Scenario kinds, used in turn per episode."""
    sheep_mode: str = "circle"
    """Local-view flock representation: 'circle' or 'pixels' (``herd_policy.render``).
    The reward is the circle's (Algorithm 1 on the flock centre) in every mode."""
    reward: RewardParams = field(default_factory=RewardParams)
    actions: ActionParams = field(default_factory=ActionParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    frame_stack: int = 4
    action_space: str = "force"
    """``force``: 8 force directions (``actions``, the paper's); ``steering``: the steering points
    of ``steering``, executed by the complex rule's tracker."""
    steering: SteeringActionParams = field(default_factory=SteeringActionParams)
    """The steering-point action set (``action_space: steering`` only)."""
    view_centre: str = "shepherd"
    """What the local view is centred on: ``shepherd`` (the paper's) or ``flock``."""

    ACTION_SPACES = ("force", "steering")

    def __post_init__(self):
        if self.sheep_mode not in SHEEP_MODES:
            raise ValueError(f"sheep_mode must be one of {SHEEP_MODES}, got {self.sheep_mode!r}")
        if not self.scenarios:
            raise ValueError("scenarios must name at least one scenario kind")
        if self.action_space not in self.ACTION_SPACES:
            raise ValueError(f"action_space must be one of {self.ACTION_SPACES}, got {self.action_space!r}")
        if self.view_centre not in Observer.CENTRES:
            raise ValueError(f"view_centre must be one of {Observer.CENTRES}, got {self.view_centre!r}")
        if not isinstance(self.steering, SteeringActionParams):
            raise ValueError(f"steering must be SteeringActionParams, got {type(self.steering).__name__}")

    @property
    def n_actions(self) -> int:
        """Size of the discrete action set."""
        return self.steering.n_actions if self.action_space == "steering" else N_ACTIONS


class HerdVecEnv:
    """B auto-resetting herding environments stepped in one batched simulator.

    ``geo (B,)`` and ``subgoal (B, 2)`` are the current flock centres' geodesic distances and
    sub-goals; they and the frames come from ``observer`` (:class:`herd_policy.observation.Observer`),
    the same pipeline as the deployed :class:`herd_policy.controller.DQNController`.
    """

    def __init__(self, n_envs: int, sim: SimConfig, env: EnvConfig | None = None, seed: int = 0):
        if not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.n = n_envs
        self.sim_cfg = sim
        self.cfg = env or EnvConfig()
        self.reward_params = self.cfg.reward  # the violation thresholds: sim.episode
        self.observer = Observer(self.cfg.planner, self.cfg.sheep_mode, self.cfg.view_centre)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 11]))
        self._episode_seeds = np.random.SeedSequence([seed, 13])
        self.episode_counter = 0
        specs = [self._next_episode() for _ in range(n_envs)]
        self.sim = HerdSim(specs, sim)
        self.executor = None
        if self.cfg.action_space == "steering":
            from herd_policy.steering_executor import SteeringExecutor

            self.executor = SteeringExecutor(n_envs, self.cfg.steering)
            for i in range(n_envs):
                self._start_tracker(i)
        self.stack = FrameStack(n_envs, self.cfg.frame_stack)
        self.returns = np.zeros(n_envs)
        self._refresh_geodesic(np.arange(n_envs))
        self.stack.reset(self._render(np.arange(n_envs)))

    # -- episodes ------------------------------------------------------------------------
    def _next_episode(self):
        kind = self.cfg.scenarios[self.episode_counter % len(self.cfg.scenarios)]
        seed = int(np.random.default_rng(self._episode_seeds.spawn(1)[0]).integers(2**31))
        self.episode_counter += 1
        return make_episode(kind, seed, self.sim_cfg)

    def _start_tracker(self, i: int) -> None:
        spec = self.sim.episodes[i]
        self.executor.reset(i, spec.scene.world, self.sim_cfg, spec.seed)

    @property
    def n_actions(self) -> int:
        return self.cfg.n_actions

    def forces(self, actions: np.ndarray) -> np.ndarray:
        """The forces ``(B, 2)`` that ``actions (B,)`` apply this decision."""
        if self.executor is None:
            return action_to_force(actions, self.rng, self.cfg.actions)
        return self.executor.forces([observe(self.sim, i) for i in range(self.n)], actions)

    def _worlds(self, idx):
        return [self.sim.episodes[i].scene.world for i in idx]

    def _refresh_geodesic(self, idx: np.ndarray) -> None:
        if not hasattr(self, "geo"):
            self.geo = np.zeros(self.n)
            self.subgoal = np.zeros((self.n, 2))
        self.geo[idx], self.subgoal[idx] = self.observer.geodesic(self._worlds(idx),
                                                                  flock_centre(self.sim.state.sheep_pos[idx]))

    def _render(self, idx: np.ndarray) -> np.ndarray:
        s = self.sim.state
        return self.observer.frames(self._worlds(idx), s.shepherd_pos[idx], s.sheep_pos[idx], self.subgoal[idx])

    def observation(self) -> np.ndarray:
        """``(B, 4, 84, 84)`` uint8 stacks (oldest frame first)."""
        return self.stack.observation()

    # -- stepping ------------------------------------------------------------------------
    def step(self, actions: np.ndarray):
        """Apply ``actions (B,)``; returns obs, reward, terminated, truncated, infos (list of dict)."""
        actions = np.asarray(actions)
        n_actions = self.n_actions
        if actions.shape != (self.n,) or np.any((actions < 0) | (actions >= n_actions)):
            raise ValueError(f"actions must be {self.n} integers in 0..{n_actions - 1}, got {actions!r}")
        old_centre = flock_centre(self.sim.state.sheep_pos)
        old_geo, old_sub = self.geo.copy(), self.subgoal.copy()
        self.sim.step(self.forces(actions))
        all_idx = np.arange(self.n)
        self._refresh_geodesic(all_idx)
        s = self.sim.state
        new_centre = flock_centre(s.sheep_pos)
        # Unknown geodesic distances (a centre inside an obstacle) drop the path term only.
        known = np.isfinite(old_geo) & np.isfinite(self.geo)
        move = moving_reward(old_centre, new_centre, np.where(known, old_geo, 0.0), np.where(known, self.geo, 0.0),
                             old_sub, self.sim.goal_radius, self.reward_params)
        if not known.all():
            move = move._replace(r_move=np.where(known, move.r_move, move.r_move - move.r_path))
        dr = decision_reward(move, s.sheep_pos, s.shepherd_pos, self.sim.goal, self.sim.goal_radius, self.reward_params,
                             self.sim_cfg.episode)
        reward = np.asarray(dr.reward, dtype=np.float64)
        status = self.sim.status
        if self.sim_cfg.episode.violation_patience:
            # Past a limit but within the patience the episode goes on: the per-threshold
            # penalties, not the termination penalty (which, repeated every decision, swamped
            # the TD targets in the regimes without termination: docs/results/dqn_filter_dqfd.md).
            v = dr.violation
            pending = v.terminate & (status != "violation")
            penalties = threshold_penalties(v.radius_over, v.distance_over, self.reward_params)
            reward = np.where(pending, reward - v.reward + penalties, reward)
        terminated = np.isin(status, ("success", "violation"))
        truncated = status == "timeout"
        self.returns += reward
        frames = self._render(all_idx)
        self.stack.push(frames)
        obs = self.stack.observation()
        infos = [{} for _ in range(self.n)]
        finished = np.flatnonzero(terminated | truncated)
        for i in finished:
            r = self.sim.result(int(i))
            infos[i] = {"final_observation": obs[i].copy(), "episode": {
                "return": float(self.returns[i]), "status": r.status, "steps": r.steps, "scenario": r.scenario,
                "seed": r.seed, "shepherd_path_m": r.shepherd_path_m}}
            self.sim.replace(int(i), self._next_episode())
            if self.executor is not None:
                self._start_tracker(int(i))
            self.returns[i] = 0.0
        if finished.size:
            self._refresh_geodesic(finished)
            self.stack.reset(self._render(finished), envs=finished)
            obs = self.stack.observation()
        return obs, reward, terminated, truncated, infos


class HerdEnv(gym.Env):
    """The single-environment gymnasium view of :class:`HerdVecEnv` (B = 1)."""

    metadata = {"render_modes": []}

    def __init__(self, sim: SimConfig | None = None, env: EnvConfig | None = None):
        self.sim_cfg = sim or SimConfig().replace(episode={"violations": True})
        self.env_cfg = env or EnvConfig()
        self.observation_space = gym.spaces.Box(0, 255, (self.env_cfg.frame_stack, FRAME, FRAME), np.uint8)
        self.action_space = gym.spaces.Discrete(self.env_cfg.n_actions)
        self._vec: HerdVecEnv | None = None

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        self._vec = HerdVecEnv(1, self.sim_cfg, self.env_cfg, seed=0 if seed is None else int(seed))
        return self._vec.observation()[0], {}

    def step(self, action):
        if self._vec is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, infos = self._vec.step(np.array([int(action)]))
        info = infos[0]
        if terminated[0] or truncated[0]:
            obs = info.pop("final_observation")[None]
            self._vec = None
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info
