"""The one controller interface of the project, and the in-process episode runner.

A controller maps an :class:`Observation` of one environment to a shepherd force ``(2,)`` in
force units (magnitude up to ``ShepherdParams.max_force``; larger is scaled down by the
simulator, non-finite is rejected and counted). The same object runs in-process (here, batched
over environments) and inside a ROS node (which builds the Observation from messages).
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
              record: bool = False) -> tuple[list[EpisodeResult], list[dict]]:
    """:func:`run_episodes` with the controller of each episode given (``controllers[i]`` runs
    ``episodes[i]``; an episode may appear several times, e.g. once per controller compared).

    One simulator steps them all: its cost per step is mostly fixed, so one batch of every
    controller's episodes costs about what one controller's did. Environments are independent
    (the simulator's batch equals its single environments bit for bit), so each result is the
    one its episode gets alone.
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
        for i in running:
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
