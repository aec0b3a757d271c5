"""Seeded herding episodes: initial flock, behaviour draws, termination and metrics.

``make_episode(kind, seed, cfg)`` fixes everything random about one episode (scene, sheep
placement, behaviour coefficients) from its seed. :class:`HerdSim` steps B episodes at once
(numpy over B x N; B = 1 is the single-environment simulator and uses the same code) and
freezes each environment when it terminates:

- ``success``: every sheep inside the goal circle (checked after every step);
- ``timeout``: ``episode.max_steps`` steps elapsed;
- ``violation``: only with ``episode.violations``: flock radius (max sheep distance to the sheep
  centre) above ``flock_radius_limit`` or shepherd farther than ``shepherd_distance_limit`` from
  the sheep centre, for more than ``violation_patience`` consecutive steps (0: the first one);
- ``controller_lost``: set from outside (``abort``) when the controller stopped answering.

Metrics: completion time in steps; shepherd and flock-centre path lengths in metres, measured
on the states at decision times (every ``frame_skip`` steps) plus the final state, which is what
the ROS simulator publishes, so a bag of a run yields the same numbers.
Non-finite shepherd forces are rejected (replaced by zero force) and counted per environment.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from herd_sim.dynamics import Behavior, DistanceFields, FlockState, step
from herd_sim.params import Range, SimConfig
from herd_sim.scenarios import Scene, make_scene

STATUSES = ("running", "success", "timeout", "violation", "controller_lost")


@dataclass(frozen=True, eq=False)
class EpisodeSpec:
    """Everything one seeded episode starts from."""

    scene: Scene
    initial: FlockState  # B = 1
    behavior: Behavior  # B = 1

    @property
    def seed(self) -> int:
        return self.scene.seed


def draw_behavior(cfg: SimConfig, rng: np.random.Generator) -> Behavior:
    """Behaviour coefficients for one episode: the randomized ranges, else SheepParams values."""
    values = {}
    for name in ("separation", "alignment", "cohesion", "fear"):
        rng_range: Range | None = getattr(cfg.randomization, name)
        value = getattr(cfg.sheep, name)  # drawn below or not, the stream advances identically
        draw = rng.normal()
        if rng_range is not None:
            sd = rng_range.sd if rng_range.sd is not None else (rng_range.high - rng_range.low) / 4.0
            value = float(np.clip((rng_range.low + rng_range.high) / 2.0 + sd * draw,
                                  rng_range.low, rng_range.high))
        values[name] = np.array([value])
    return Behavior(**values)


def place_flock(scene: Scene, n_sheep: int, rng: np.random.Generator, clearance: float = 2.0) -> np.ndarray:
    """``(n, 2)`` sheep positions in a small disc around the scene's flock start, all free."""
    radius = 4.0 + 2.5 * np.sqrt(n_sheep)
    out = np.empty((n_sheep, 2))
    k = 0
    for _ in range(200 * n_sheep):
        r = radius * np.sqrt(rng.random())
        a = rng.uniform(0.0, 2.0 * np.pi)
        p = scene.flock_start + r * np.array([np.cos(a), np.sin(a)])
        if scene.world.is_free(p, clearance)[0]:
            out[k] = p
            k += 1
            if k == n_sheep:
                return out
    raise ValueError(f"cannot place {n_sheep} sheep around {scene.flock_start.tolist()} in {scene.kind}")


def make_episode(kind: str, seed: int, cfg: SimConfig | None = None, **options) -> EpisodeSpec:
    """The seeded episode ``kind``/``seed``: scene, initial state and behaviour."""
    cfg = cfg or SimConfig()
    scene = make_scene(kind, seed, **options)
    flock_rng, behavior_rng = (np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), 7]).spawn(2))
    pos = place_flock(scene, cfg.n_sheep, flock_rng)
    initial = FlockState(pos[None], np.zeros((1, cfg.n_sheep, 2)), scene.shepherd_start[None].copy(), np.zeros((1, 2)))
    return EpisodeSpec(scene, initial, draw_behavior(cfg, behavior_rng))


def flock_centre(sheep_pos: np.ndarray) -> np.ndarray:
    """Mean sheep position ``(..., 2)`` of ``(..., N, 2)``."""
    return sheep_pos.mean(axis=-2)


def flock_radius(sheep_pos: np.ndarray) -> np.ndarray:
    """Largest distance of a sheep to the sheep centre, ``(...)`` px."""
    c = flock_centre(sheep_pos)
    return np.sqrt(np.max(np.sum((sheep_pos - c[..., None, :]) ** 2, axis=-1), axis=-1))


def all_in_goal(sheep_pos: np.ndarray, goal: np.ndarray, goal_radius: np.ndarray) -> np.ndarray:
    """Boolean ``(B,)``: every sheep strictly within its environment's goal circle."""
    d2 = np.sum((sheep_pos - goal[:, None, :]) ** 2, axis=-1)
    return np.all(d2 < (goal_radius ** 2)[:, None], axis=-1)


@dataclass
class EpisodeResult:
    """Summary of one finished (or still running) episode."""

    scenario: str
    seed: int
    status: str
    steps: int
    shepherd_path_m: float
    flock_path_m: float
    rejected_forces: int = 0
    behavior: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == "success"


class HerdSim:
    """B seeded episodes stepped together; environments freeze when they terminate."""

    def __init__(self, episodes: list[EpisodeSpec], cfg: SimConfig | None = None):
        if not episodes:
            raise ValueError("HerdSim needs at least one episode")
        self.cfg = cfg or SimConfig()
        self.episodes = list(episodes)
        n = {e.initial.sheep_pos.shape[1] for e in self.episodes}
        if len(n) != 1:
            raise ValueError(f"all batched episodes need the same sheep count, got {sorted(n)}")
        worlds = [e.scene.world for e in self.episodes]
        self.fields = DistanceFields.for_worlds(worlds)
        self.goal = np.stack([w.goal for w in worlds])
        self.goal_radius = np.array([w.goal_radius for w in worlds])
        self.behavior = Behavior.stack([e.behavior for e in self.episodes])
        self.state = FlockState(
            np.concatenate([e.initial.sheep_pos for e in self.episodes]),
            np.concatenate([e.initial.sheep_vel for e in self.episodes]),
            np.concatenate([e.initial.shepherd_pos for e in self.episodes]),
            np.concatenate([e.initial.shepherd_vel for e in self.episodes]),
        )
        b = len(self.episodes)
        self.steps = np.zeros(b, dtype=np.int64)
        self.status = np.array(["running"] * b, dtype=object)
        self.rejected = np.zeros(b, dtype=np.int64)
        self.violating_steps = np.zeros(b, dtype=np.int64)  # consecutive steps past a limit
        self.shepherd_path = np.zeros(b)
        self.flock_path = np.zeros(b)
        self._last_shepherd = self.state.shepherd_pos.copy()
        self._last_centre = flock_centre(self.state.sheep_pos)
        self._running_key: bytes | None = None  # the running set _running_models belong to
        self._running_models: tuple[Behavior, DistanceFields] | None = None
        self._update_status()

    @property
    def batch(self) -> int:
        return len(self.episodes)

    @property
    def done(self) -> np.ndarray:
        return self.status != "running"

    def _update_status(self) -> None:
        self._update_status_for(np.ones(self.batch, dtype=bool))

    def _update_status_for(self, mask: np.ndarray) -> None:
        running = ~self.done & mask
        success = running & all_in_goal(self.state.sheep_pos, self.goal, self.goal_radius)
        self.status[success] = "success"
        running &= ~success
        if self.cfg.episode.violations:
            centre = flock_centre(self.state.sheep_pos)
            far = np.linalg.norm(self.state.shepherd_pos - centre, axis=-1) > self.cfg.episode.shepherd_distance_limit
            spread = flock_radius(self.state.sheep_pos) > self.cfg.episode.flock_radius_limit
            over = running & (far | spread)
            self.violating_steps = np.where(running, np.where(over, self.violating_steps + 1, 0), self.violating_steps)
            violated = over & (self.violating_steps > self.cfg.episode.violation_patience)
            self.status[violated] = "violation"
            running &= ~violated
        timeout = running & (self.steps >= self.cfg.episode.max_steps)
        self.status[timeout] = "timeout"

    def _sample_paths(self, mask: np.ndarray) -> None:
        """Add the displacement since the last decision-time sample for environments in mask."""
        centre = flock_centre(self.state.sheep_pos)
        ppm = self.cfg.world.px_per_m
        self.shepherd_path += np.where(mask, np.linalg.norm(self.state.shepherd_pos - self._last_shepherd, axis=-1), 0.0) / ppm
        self.flock_path += np.where(mask, np.linalg.norm(centre - self._last_centre, axis=-1), 0.0) / ppm
        self._last_shepherd = np.where(mask[:, None], self.state.shepherd_pos, self._last_shepherd)
        self._last_centre = np.where(mask[:, None], centre, self._last_centre)

    def sanitize(self, force) -> np.ndarray:
        """``(B, 2)`` float forces; rows with NaN/inf become zero and are counted as rejected."""
        force = np.array(force, dtype=np.float64).reshape(self.batch, 2)
        bad = ~np.all(np.isfinite(force), axis=1)
        self.rejected += bad & ~self.done
        force[bad] = 0.0
        return force

    def step(self, force) -> np.ndarray:
        """Apply ``force (B, 2)`` for one decision (``frame_skip`` steps); returns the done mask."""
        force = self.sanitize(force)
        for _ in range(self.cfg.episode.frame_skip):
            running = ~self.done
            if not running.any():
                break
            if running.all():
                new = step(self.state, force, self.behavior, self.fields, self.cfg)
                keep = running[:, None, None]
                self.state = FlockState(
                    np.where(keep, new.sheep_pos, self.state.sheep_pos),
                    np.where(keep, new.sheep_vel, self.state.sheep_vel),
                    np.where(running[:, None], new.shepherd_pos, self.state.shepherd_pos),
                    np.where(running[:, None], new.shepherd_vel, self.state.shepherd_vel),
                )
            else:
                self._step_running(np.flatnonzero(running), force)
            self.steps += running
            self._update_status()
            finished_now = running & self.done
            if finished_now.any():
                self._sample_paths(finished_now)
        self._sample_paths(~self.done)
        return self.done

    def _step_running(self, idx: np.ndarray, force: np.ndarray) -> None:
        """One step of the running environments ``idx`` only; the ended ones stay frozen.

        The simulator's cost grows with the batch, and a batch of episodes runs until its
        longest one ends. Its environments are independent (a batch equals its single
        environments bit for bit), so stepping the running ones alone changes no result."""
        key = idx.tobytes()
        if self._running_key != key:  # the running set changes only when an episode ends
            b = self.behavior
            self._running_models = (Behavior(b.separation[idx], b.alignment[idx], b.cohesion[idx], b.fear[idx]),
                                    self.fields.subset(idx))
            self._running_key = key
        behavior, fields = self._running_models
        s = self.state
        new = step(FlockState(s.sheep_pos[idx], s.sheep_vel[idx], s.shepherd_pos[idx], s.shepherd_vel[idx]),
                   force[idx], behavior, fields, self.cfg)
        arrays = []
        for old, part in ((s.sheep_pos, new.sheep_pos), (s.sheep_vel, new.sheep_vel),
                          (s.shepherd_pos, new.shepherd_pos), (s.shepherd_vel, new.shepherd_vel)):
            full = old.copy()
            full[idx] = part
            arrays.append(full)
        self.state = FlockState(*arrays)

    def replace(self, i: int, episode: EpisodeSpec) -> None:
        """Start a new episode in slot ``i`` (auto-reset for training); other slots continue."""
        if episode.initial.sheep_pos.shape[1] != self.state.sheep_pos.shape[1]:
            raise ValueError("a replacing episode must have the same sheep count")
        old_world = self.episodes[i].scene.world
        self.episodes[i] = episode
        world = episode.scene.world
        if world is not old_world:
            self.fields = DistanceFields.for_worlds([e.scene.world for e in self.episodes])
        self.goal[i] = world.goal
        self.goal_radius[i] = world.goal_radius
        self._running_key = None  # behaviour and fields of slot i change
        for name in ("separation", "alignment", "cohesion", "fear"):
            getattr(self.behavior, name)[i] = getattr(episode.behavior, name)[0]
        self.state.sheep_pos[i] = episode.initial.sheep_pos[0]
        self.state.sheep_vel[i] = episode.initial.sheep_vel[0]
        self.state.shepherd_pos[i] = episode.initial.shepherd_pos[0]
        self.state.shepherd_vel[i] = episode.initial.shepherd_vel[0]
        self.steps[i] = 0
        self.status[i] = "running"
        self.rejected[i] = 0
        self.violating_steps[i] = 0
        self.shepherd_path[i] = 0.0
        self.flock_path[i] = 0.0
        self._last_shepherd[i] = self.state.shepherd_pos[i]
        self._last_centre[i] = flock_centre(self.state.sheep_pos[i])
        mask = np.zeros(self.batch, dtype=bool)
        mask[i] = True
        self._update_status_for(mask)

    def abort(self, i: int, status: str) -> None:
        """End running environment ``i`` with ``status`` (one of STATUSES), e.g. controller_lost."""
        if status not in STATUSES[1:]:
            raise ValueError(f"status must be one of {STATUSES[1:]}, got {status!r}")
        if self.status[i] == "running":
            self.status[i] = status
            mask = np.zeros(self.batch, dtype=bool)
            mask[i] = True
            self._sample_paths(mask)

    def result(self, i: int) -> EpisodeResult:
        b = self.behavior
        return EpisodeResult(
            scenario=self.episodes[i].scene.kind, seed=self.episodes[i].seed, status=str(self.status[i]),
            steps=int(self.steps[i]), shepherd_path_m=float(self.shepherd_path[i]),
            flock_path_m=float(self.flock_path[i]), rejected_forces=int(self.rejected[i]),
            behavior={k: float(getattr(b, k)[i]) for k in ("separation", "alignment", "cohesion", "fear")})

    def results(self) -> list[EpisodeResult]:
        return [self.result(i) for i in range(self.batch)]
