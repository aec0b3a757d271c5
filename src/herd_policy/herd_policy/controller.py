"""The trained DQN as a :class:`herd_sim.control.Controller` (in-process and in the policy node).

Each decision it observes through :class:`herd_policy.observation.Observer`, the pipeline the
training environment uses: sub-goal and local view from the world's 1 px occupancy raster (a
``World`` in-process, the ``MapWorld`` of the ``map`` OccupancyGrid behind ROS: the same raster),
so in-process, ROS and training observations are identical. The frame stack is its own. A model
of steering-point actions (``meta["env"]["action_space"] == "steering"``) has its chosen point
executed by the complex rule's tracker (``herd_policy.steering_executor``), as in training; the
controller still returns a force.

In the node stack (``planner:=node``) the node shell hands it the planner node's geodesic field
of the episode (:class:`herd_sim.planning.PlannerFieldUser`): it takes the field when the field's
planner parameters are those the model was trained with (``meta["planner"]``; ``field_cache``
aside), and otherwise refuses it naming both (the shell logs it and counts a fallback) and plans
in-process with the model's own.

In-process, controllers made from one model file share one loaded network (:func:`shared_model`,
cached per file for the process), and those sharing a network act on a batch of environments
together (:meth:`DQNController.act_batch`, the ``herd_sim.control`` batch protocol that
``run_batch`` uses): one observation call renders every view, one forward pass gives every
Q-value, and each controller keeps its own frame stack and action-noise RNG. The actions are
those of :meth:`DQNController.act`, bit for bit: a batched forward pass can round the Q-values
differently from a batch of one in the last bits (different matmul blocking), so a row whose
two best Q-values lie within :data:`EXACT_MARGIN` of each other is recomputed alone, as ``act``
does, before its argmax is taken.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from herd_policy.actions import action_to_force
from herd_policy.model import DEFAULT_MODEL, load_model, resolve_model_path
from herd_policy.network import QNetwork
from herd_policy.observation import Observer
from herd_policy.render import FrameStack
from herd_sim.control import Observation


EXACT_MARGIN = 1e-2
"""Q-value gap (top two, of a batched forward pass) at or below which :meth:`DQNController.act_batch`
recomputes the row as a batch of one. The batched and batch-of-one Q-values of the shipped
ensemble differ by at most ~1e-4 (bench/bench_eval_dqn.py measures it): the argmax is the
same wherever the gap is larger than twice the difference."""

MODEL_CACHE = 4
"""Loaded model files kept per process (least recently used dropped first); 0: no sharing."""

_MODELS: "OrderedDict[tuple, tuple]" = OrderedDict()
_MODELS_LOCK = threading.Lock()


def shared_model(path) -> tuple:
    """``load_model(path)``, shared within the process: the same (network, meta) for every call
    while the file is unchanged (keyed by resolved path, size, mtime and inode). Loading the
    shipped ensemble costs about half a second; an evaluation makes a controller per episode.
    The network is in eval mode and must not be trained or changed in place by its users."""
    path = Path(path).resolve()
    if MODEL_CACHE <= 0:
        return load_model(path)
    st = os.stat(path)
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    with _MODELS_LOCK:
        hit = _MODELS.get(key)
        if hit is not None:
            _MODELS.move_to_end(key)
            return hit
    loaded = load_model(path)
    with _MODELS_LOCK:
        hit = _MODELS.setdefault(key, loaded)
        _MODELS.move_to_end(key)
        while len(_MODELS) > MODEL_CACHE:
            _MODELS.popitem(last=False)
    return hit


def clear_model_cache() -> None:
    with _MODELS_LOCK:
        _MODELS.clear()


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
            network, meta = shared_model(resolve_model_path(model))
        if network is None or meta is None:
            raise ValueError("DQNController needs a model file or a network with its metadata")
        self.net = network.eval()
        self.meta = dict(meta)
        self.epsilon = float(epsilon)
        self.sheep_mode = meta["env"]["sheep_mode"]
        # The scenes the model was trained on: the experiment suites run it only there.
        train_env = (meta.get("train") or {}).get("env") or {}
        self.trained_scenarios = tuple(meta["env"].get("scenarios") or train_env.get("scenarios") or ()) or None
        self.actions = meta["actions"]
        env = meta["env"]
        self.observer = Observer(meta["planner"], self.sheep_mode, env.get("view_centre", "shepherd"))
        self.executor = None
        if meta.get("steering") is not None:
            from herd_policy.steering_executor import SteeringExecutor

            self.executor = SteeringExecutor(1, meta["steering"])
        self.last_action: int | None = None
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
        if self.executor is not None:  # the tracker routes on the same roadmap
            why = self.executor.use_planner_field(0, field, world)
            if why:
                return f"steering tracker: {why}"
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

    def warm_up(self) -> None:
        """One forward pass on a blank stack (herd_sim.control's optional start-up hook): torch's
        first pass sets up its kernels, which a node does before it offers its force topic. Keeps
        no state: the episode's decisions are the same with or without it."""
        c = self.net.config
        with torch.inference_mode():
            self.net(torch.zeros((1, int(c["in_channels"]), int(c["frame_size"]), int(c["frame_size"]))))

    def reset(self, world, cfg, seed: int) -> None:
        self.world = world
        self.stack = FrameStack(1, int(self.meta["env"].get("frame_stack", 4)))
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 17]))
        self.fresh = True
        self.last_action = None
        if self.executor is not None:
            self.executor.reset(0, world, cfg, seed)

    def observe(self, obs: Observation) -> np.ndarray:
        """Render this decision's frame, push it on the frame stack and return the stack: the
        network's input in :meth:`act` (also sets ``subgoal``, ``last_geodesic``, ``last_frame``)."""
        seen = self.observer.observe([self.world], np.asarray(obs.shepherd_pos, dtype=np.float64).reshape(1, 2),
                                     np.asarray(obs.sheep_pos, dtype=np.float64)[None])
        self._subgoal = seen.subgoal[0]
        return self._push(seen, 0)

    def _push(self, seen, k: int) -> np.ndarray:
        """Take row ``k`` of an :class:`Observed` as this decision's: stack ``(1, depth, 84, 84)``."""
        self._subgoal = seen.subgoal[k]
        self.last_geodesic = float(seen.geodesic[k])  # px from the flock centre to the goal (inf: unknown)
        frame = seen.frames[k]
        self.last_frame = frame
        if self.fresh:
            stacked = self.stack.reset(frame[None])
            self.fresh = False
        else:
            stacked = self.stack.push(frame[None])
        return stacked

    def _decide(self, q: np.ndarray, obs: Observation) -> np.ndarray:
        """The force of Q-values ``q (n_actions,)`` for ``obs``: greedy, epsilon and action noise
        (force actions) from this controller's RNG, or the tracker's force to the chosen point."""
        self.last_q = q
        action = int(np.argmax(q))
        if self.epsilon > 0 and self.rng.random() < self.epsilon:
            action = int(self.rng.integers(len(q)))
        self.last_action = action
        if self.executor is not None:
            return self.executor.force(0, obs, action)
        return action_to_force(np.array([action]), self.rng, self.actions)[0]

    def act(self, obs: Observation) -> np.ndarray:
        stacked = self.observe(obs)
        with torch.inference_mode():
            q = self.net(torch.from_numpy(stacked)).numpy()[0]
        return self._decide(q, obs)

    # -- herd_sim.control batch protocol ---------------------------------------------------------
    @property
    def batch_group(self):
        """Controllers acting together: one network object, one observation pipeline; None (act
        alone) while a planner field is supplied (the node stack)."""
        if self.observer._given:
            return None
        return (id(self.net), self.observer.params, self.sheep_mode, self.observer.centre, self.stack.depth)

    @classmethod
    def act_batch(cls, controllers, observations) -> np.ndarray:
        """The forces ``(B, 2)`` that each controller's :meth:`act` gives for its observation, in
        one observation call and one forward pass (see the module docstring)."""
        stacked = cls.observe_batch(controllers, observations)
        qs = cls.q_batch(controllers[0].net, stacked)
        return np.stack([c._decide(q, o) for c, q, o in zip(controllers, qs, observations)])

    @staticmethod
    def observe_batch(controllers, observations) -> np.ndarray:
        """:meth:`observe` of each controller (its own observation), rendered in one call: the
        stacks ``(B, depth, 84, 84)``."""
        sheep = [np.asarray(o.sheep_pos, dtype=np.float64) for o in observations]
        if len({s.shape for s in sheep}) > 1:  # flocks of different sizes: one by one
            return np.concatenate([c.observe(o) for c, o in zip(controllers, observations)])
        shepherd = np.stack([np.asarray(o.shepherd_pos, dtype=np.float64).reshape(2) for o in observations])
        seen = controllers[0].observer.observe([c.world for c in controllers], shepherd, np.stack(sheep))
        return np.concatenate([c._push(seen, k) for k, c in enumerate(controllers)])

    @staticmethod
    def q_batch(net, stacked: np.ndarray, margin: float = None) -> np.ndarray:
        """Q-values ``(B, n_actions)`` of frame stacks, one forward pass; a row whose top two lie
        within ``margin`` (default :data:`EXACT_MARGIN`) recomputed alone, so that every row's
        argmax is the batch of one's."""
        margin = EXACT_MARGIN if margin is None else margin
        x = torch.from_numpy(stacked)
        with torch.inference_mode():
            q = np.array(net(x).numpy())
            if q.shape[0] > 1:
                top = np.sort(q, axis=1)
                close = np.flatnonzero(~(top[:, -1] - top[:, -2] > margin))  # NaN: recompute too
                for k in close:  # a fresh array, as act's input is
                    q[k] = net(torch.from_numpy(stacked[k:k + 1].copy())).numpy()[0]
        return q
