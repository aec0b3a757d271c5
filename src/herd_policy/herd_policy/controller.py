"""The trained DQN as a :class:`herd_sim.control.Controller` (in-process and in the policy node).

Each decision it observes through :class:`herd_policy.observation.Observer`, the pipeline the
training environment uses: sub-goal and local view from the world's 1 px occupancy raster (a
``World`` in-process, the ``MapWorld`` of the ``map`` OccupancyGrid behind ROS: the same raster),
so in-process, ROS and training observations are identical. The frame stack is its own.

In the node stack (``planner:=node``) the node shell hands it the planner node's geodesic field
of the episode (:class:`herd_sim.planning.PlannerFieldUser`): it takes the field when the field's
planner parameters are those the model was trained with (``meta["planner"]``; ``field_cache``
aside), and otherwise refuses it naming both (the shell logs it and counts a fallback) and plans
in-process with the model's own.
"""

from __future__ import annotations

import numpy as np
import torch

from herd_policy.actions import action_to_force
from herd_policy.model import DEFAULT_MODEL, load_model, resolve_model_path
from herd_policy.network import QNetwork
from herd_policy.observation import Observer
from herd_policy.render import FrameStack
from herd_sim.control import Observation


class DQNController:
    """Local view -> Q-network -> greedy action -> force (with the trained action noise).

    ``model``: a model file or a shipped model's name (default, with no ``network``: the shipped
    :data:`herd_policy.model.DEFAULT_MODEL`). ``epsilon`` > 0 takes a random action with that
    probability (default greedy).
    """

    name = "dqn"

    def __init__(self, model: str | None = None, network: QNetwork | None = None, meta: dict | None = None,
                 epsilon: float = 0.0):
        if model is None and network is None:
            model = DEFAULT_MODEL
        if model is not None:
            network, meta = load_model(resolve_model_path(model))
        if network is None or meta is None:
            raise ValueError("DQNController needs a model file or a network with its metadata")
        self.net = network.eval()
        self.meta = meta
        self.epsilon = float(epsilon)
        self.sheep_mode = meta["env"]["sheep_mode"]
        # The scenes the model was trained on: the experiment suites run it only there.
        train_env = (meta.get("train") or {}).get("env") or {}
        self.trained_scenarios = tuple(meta["env"].get("scenarios") or train_env.get("scenarios") or ()) or None
        self.actions = meta["actions"]
        self.observer = Observer(meta["planner"], self.sheep_mode)
        self._subgoal = None
        self.last_geodesic = float("inf")
        self.last_frame = None
        self.last_q = None

    @property
    def subgoal(self):
        return self._subgoal

    # -- herd_sim.planning.PlannerFieldUser -----------------------------------------------------
    needs_planner_field = True

    def use_planner_field(self, field, world) -> str:
        """Observe ``world`` through the planner node's ``field`` (a herd_sim.planning.PlannerField),
        or through its own planner (None); '' when taken, else why not."""
        self.observer.supply(world, None)
        if field is None:
            return ""
        from herd_planner.field_io import field_from_published, params_differences, params_from_info

        try:
            diff = params_differences(params_from_info(field.info), self.meta["planner"])
            if diff:
                return ("the planner node's field has other planner parameters than the model was trained with: "
                        + ", ".join(f"{k} = {a!r} (planner node) vs {b!r} (model meta['planner'])"
                                    for k, (a, b) in diff.items()))
            self.observer.supply(world, field_from_published(field, self.observer.free_space(world)))
        except ValueError as err:
            return f"unusable planner field: {err}"
        return ""

    def reset(self, world, cfg, seed: int) -> None:
        self.world = world
        self.stack = FrameStack(1, int(self.meta["env"].get("frame_stack", 4)))
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 17]))
        self.fresh = True

    def observe(self, obs: Observation) -> np.ndarray:
        """Render this decision's frame, push it on the frame stack and return the stack: the
        network's input in :meth:`act` (also sets ``subgoal``, ``last_geodesic``, ``last_frame``)."""
        seen = self.observer.observe([self.world], np.asarray(obs.shepherd_pos, dtype=np.float64).reshape(1, 2),
                                     np.asarray(obs.sheep_pos, dtype=np.float64)[None])
        self._subgoal = seen.subgoal[0]
        self.last_geodesic = float(seen.geodesic[0])  # px from the flock centre to the goal (inf: unknown)
        frame = seen.frames[0]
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
