"""The one controller interface of the project, and the in-process episode runner.

A controller maps an :class:`Observation` of one environment to a shepherd force ``(2,)`` in
force units (magnitude up to ``ShepherdParams.max_force``; larger is scaled down by the
simulator, non-finite is rejected and counted). The same object runs in-process (here, batched
over environments) and inside a ROS node (which builds the Observation from messages).

Batched acting (optional, in-process): a controller whose class has ``act_batch`` and whose
``batch_group`` is not None may decide for several environments at once. :func:`run_batch`
groups the running environments whose controllers have the same class and an equal
``batch_group`` and, for a group of two or more, calls ``type(c).act_batch(controllers,
observations)`` once per decision (forces ``(B, 2)``, row k for ``controllers[k]``) instead of
each one's ``act``; the others (and groups of one) act one by one. ``act_batch`` must leave every
controller exactly as its own ``act`` would (same forces, same state, bit for bit), so that a
result never depends on which episodes ran beside it: e.g. one rendering call and one network
forward pass for the DQN controllers sharing a network.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from herd_sim.episode import EpisodeResult, EpisodeSpec, HerdSim
from herd_sim.params import SimConfig
from herd_sim.world import World


@dataclass(frozen=True, eq=False)
class Observation:
    """What a controller sees at a decision (px, px/s, steps)."""

    sheep_pos: np.ndarray  # (N, 2)
    sheep_vel: np.ndarray  # (N, 2)
    shepherd_pos: np.ndarray  # (2,)
    shepherd_vel: np.ndarray  # (2,)
    goal: np.ndarray  # (2,)
    goal_radius: float
    step: int


@runtime_checkable
class Controller(Protocol):
    """A shepherd controller. ``reset`` is called once per episode before the first ``act``."""

    name: str

    def reset(self, world: World, cfg: SimConfig, seed: int) -> None:
        """Prepare for an episode in ``world`` (build roadmaps, clear memory); ``seed`` for any RNG."""

    def act(self, obs: Observation) -> np.ndarray:
        """Force ``(2,)`` to apply for the next decision."""

    @property
    def subgoal(self) -> np.ndarray | None:
        """The point the controller currently steers to (published for debugging), if any."""

    # Optional (not part of the runtime check), see the module docstring:
    #   batch_group: Hashable | None            -- controllers acting together (None: alone)
    #   @classmethod act_batch(cls, controllers, observations) -> np.ndarray (B, 2)
    #   warm_up() -> None                        -- one-off start-up work (compiling kernels, a first
    #                                               network pass) that a ROS node runs before it
    #                                               offers its force topic, so that it never falls
    #                                               into a decision's time budget


def batch_groups(controllers: Sequence, indices) -> tuple[list[list[int]], list[int]]:
    """Split environment ``indices`` into groups that act together (two or more controllers of
    one class with ``act_batch`` and an equal, not-None ``batch_group``; first-seen order) and
    the rest, which act one by one."""
    groups: dict = {}
    alone = []
    for i in indices:
        c = controllers[i]
        key = getattr(c, "batch_group", None) if callable(getattr(type(c), "act_batch", None)) else None
        if key is None:
            alone.append(i)
        else:
            groups.setdefault((type(c), key), []).append(i)
    together = []
    for rows in groups.values():
        if len(rows) > 1:
            together.append(rows)
        else:
            alone += rows
    return together, sorted(alone)


def observe(sim: HerdSim, i: int) -> Observation:
    """The Observation of environment ``i`` of a HerdSim."""
    s = sim.state
    return Observation(s.sheep_pos[i].copy(), s.sheep_vel[i].copy(), s.shepherd_pos[i].copy(),
                       s.shepherd_vel[i].copy(), sim.goal[i].copy(), float(sim.goal_radius[i]), int(sim.steps[i]))


def run_episodes(episodes: Sequence[EpisodeSpec], make_controller: Callable[[], Controller],
                 cfg: SimConfig | None = None, record: bool = False) -> tuple[list[EpisodeResult], list[dict]]:
    """Run the episodes to termination, batched, one controller instance per episode.

    Returns the results and, with ``record``, per episode the decision-time trajectory
    (``shepherd`` (T, 2), ``centre`` (T, 2), ``sheep`` final (N, 2)) for pictures.
    """
    return run_batch(episodes, [make_controller() for _ in episodes], cfg, record)


def run_batch(episodes: Sequence[EpisodeSpec], controllers: Sequence[Controller], cfg: SimConfig | None = None,
              record: bool = False, batch_act: bool = True) -> tuple[list[EpisodeResult], list[dict]]:
    """:func:`run_episodes` with the controller of each episode given (``controllers[i]`` runs
    ``episodes[i]``; an episode may appear several times, e.g. once per controller compared).

    One simulator steps them all: its cost per step is mostly fixed, so one batch of every
    controller's episodes costs about what one controller's did. Environments are independent
    (the simulator's batch equals its single environments bit for bit), so each result is the
    one its episode gets alone.

    ``batch_act``: controllers with ``act_batch`` act per group in one call (module docstring);
    False: every controller's ``act`` one by one (the same results, slower for the DQN).
    """
    cfg = cfg or SimConfig()
    if len(controllers) != len(episodes):
        raise ValueError(f"run_batch needs one controller per episode, got {len(controllers)} for {len(episodes)}")
    sim = HerdSim(list(episodes), cfg)
    for c, e in zip(controllers, episodes):
        c.reset(e.scene.world, cfg, e.seed)
    traces = [{"shepherd": [sim.state.shepherd_pos[i].copy()], "centre": [sim.state.sheep_pos[i].mean(0)]}
              for i in range(sim.batch)]
    force = np.zeros((sim.batch, 2))
    while not sim.done.all():
        running = np.flatnonzero(~sim.done)
        together, alone = batch_groups(controllers, running) if batch_act else ([], running)
        for rows in together:
            group = [controllers[i] for i in rows]
            force[rows] = type(group[0]).act_batch(group, [observe(sim, i) for i in rows])
        for i in alone:
            force[i] = controllers[i].act(observe(sim, i))
        sim.step(force)
        if record:  # the same decision-time samples the episode metrics use
            for i in running:
                traces[i]["shepherd"].append(sim.state.shepherd_pos[i].copy())
                traces[i]["centre"].append(sim.state.sheep_pos[i].mean(0))
    out = []
    for i, t in enumerate(traces):
        out.append({"shepherd": np.array(t["shepherd"]), "centre": np.array(t["centre"]),
                    "sheep": sim.state.sheep_pos[i].copy()} if record else {})
    return sim.results(), out
