"""The trained DQN as a :class:`herd_sim.control.Controller` (in-process and in the policy node)."""

from __future__ import annotations

import numpy as np
import torch

from herd_policy.actions import action_to_force
from herd_policy.env import SubgoalOracle
from herd_policy.model import load_model
from herd_policy.network import QNetwork
from herd_policy.render import FrameStack, StaticLayer, render
from herd_sim.control import Observation

_ORACLES: dict = {}


def shared_oracle(planner_params) -> SubgoalOracle:
    """One planner cache per process and parameter set (fixed scenes build their roadmap once).

    It plans on the occupancy raster (``source="map"``): the same input behind ROS and in-process.
    """
    key = repr(planner_params)
    if key not in _ORACLES:
        _ORACLES[key] = SubgoalOracle(planner_params, source="map")
    return _ORACLES[key]


class DQNController:
    """Local view -> Q-network -> greedy action -> force (with the trained action noise).

    ``epsilon`` > 0 takes a random action with that probability (default greedy).
    """

    name = "dqn"

    def __init__(self, model: str | None = None, network: QNetwork | None = None, meta: dict | None = None,
                 epsilon: float = 0.0):
        if model is not None:
            network, meta = load_model(model)
        if network is None or meta is None:
            raise ValueError("DQNController needs a model file or a network with its metadata")
        self.net = network.eval()
        self.meta = meta
        self.epsilon = float(epsilon)
        self.sheep_mode = meta["env"]["sheep_mode"]
        self.actions = meta["actions"]
        self.oracle = shared_oracle(meta["planner"])
        self._subgoal = None
        self.last_geodesic = float("inf")
        self.last_frame = None
        self.last_q = None

    @property
    def subgoal(self):
        return self._subgoal

    def reset(self, world, cfg, seed: int) -> None:
        self.world = world
        self.layer = StaticLayer.from_world(world)
        self.stack = FrameStack(1, int(self.meta["env"].get("frame_stack", 4)))
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 17]))
        self.fresh = True

    def observe(self, obs: Observation) -> np.ndarray:
        """Render this decision's frame and push it on the frame stack (no network pass, no
        action); return the stack. A controller that acts only now and then (a recovery) calls
        this at the other decisions so that its stack is current when it acts."""
        centre = obs.sheep_pos.mean(axis=0)
        dist, sub = self.oracle.query(self.world, centre[None])
        self._subgoal = sub[0]
        self.last_geodesic = float(dist[0])  # px from the flock centre to the goal (inf: unknown)
        frame = render(self.layer, obs.shepherd_pos, obs.sheep_pos, obs.goal, self._subgoal, sheep_mode=self.sheep_mode)
        self.last_frame = frame
        if self.fresh:
            stacked = self.stack.reset(frame[None])
            self.fresh = False
        else:
            stacked = self.stack.push(frame[None])
        return stacked

    def act(self, obs: Observation) -> np.ndarray:
        stacked = self.observe(obs)
        with torch.inference_mode():
            q = self.net(torch.from_numpy(stacked)).numpy()[0]
        self.last_q = q
        action = int(np.argmax(q))
        if self.epsilon > 0 and self.rng.random() < self.epsilon:
            action = int(self.rng.integers(len(q)))
        return action_to_force(np.array([action]), self.rng, self.actions)[0]
