"""Every coefficient of the simulator, in one place, with its unit.

Units, stated once for the whole project:
- length: world units = the paper's pixels; the world is 250 x 250 px and 1 m = 5 px
  (``WorldParams.px_per_m``);
- time: one simulation step = ``dt`` = 0.05 s; the shepherd decides every ``frame_skip`` = 5 steps;
- velocity: px/s; force: the group simulator's force units (mass x m/s^2), so the paper's
  coefficients (fear 15, separation 1, ...) are used as published; the dynamics convert the
  resulting acceleration to px/s^2 with ``px_per_m``.

Defaults are the values in ../shared/paper/FACTS.md. ``load_config`` reads the same dataclasses
from YAML (``share/herd_sim/config/sim.yaml``); unknown keys and out-of-range values raise
``ValueError`` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from herd_sim.config_io import dataclass_from_mapping, load_yaml_config


def _check(name: str, value: float, low: float | None = None, high: float | None = None,
           low_open: bool = False) -> None:
    """A finite number in the range; the error names the key, the value and the range."""
    bounds = ([f"{'>' if low_open else '>='} {low}"] if low is not None else []) + \
        ([f"<= {high}"] if high is not None else [])
    allowed = "a finite number" + (" " + " and ".join(bounds) if bounds else "")
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    if (low is not None and (value < low or (low_open and value == low))) or (high is not None and value > high):
        raise ValueError(f"{name} = {value!r} is out of range: must be {allowed}")


def _check_int(name: str, value: int, low: int, high: int | None = None) -> None:
    """An integer (not a bool) in ``low..high``; the error names the key, the value and the range."""
    allowed = f"an integer in {low}..{high}" if high is not None else f"an integer >= {low}"
    if (isinstance(value, bool) or not isinstance(value, int) or value < low
            or (high is not None and value > high)):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


@dataclass(frozen=True)
class WorldParams:
    """Scale of the world and of time."""

    size: float = 250.0
    """World side in px (square world)."""
    px_per_m: float = 5.0
    """Pixels per metre."""
    dt: float = 0.05
    """Simulation step in s."""
    clearance: float = 1.0
    """Contact clearance in px: agents keep at least this distance from obstacles and walls."""

    def __post_init__(self) -> None:
        _check("world.size", self.size, 10.0, 10000.0)
        _check("world.px_per_m", self.px_per_m, 0.0, low_open=True)
        _check("world.dt", self.dt, 0.0, 1.0, low_open=True)
        _check("world.clearance", self.clearance, 0.75, 5.0)


@dataclass(frozen=True)
class SheepParams:
    """Reynolds boids with fear of the shepherd (one sheep's physical and behavioural model)."""

    mass: float = 5.0
    damping: float = 1.0
    """Linear damping coefficient d of the force -d v (v in m/s); outside the force budget."""
    max_force: float = 30.0
    """Budget shared by fear, obstacle, separation, alignment, cohesion (claimed in that order)."""
    max_speed: float = 12.5
    """Speed cap in px/s (2.5 m/s)."""
    view_radius: float = 25.0
    """Neighbourhood and fear radius R in px (5 m), 360 degrees."""
    separation: float = 1.0
    alignment: float = 3.0
    cohesion: float = 5.0
    fear: float = 15.0
    obstacle: float = 10.0
    restitution: float = 0.1
    """Fraction of the normal velocity kept (reversed) on obstacle contact."""

    def __post_init__(self) -> None:
        _check("sheep.mass", self.mass, 0.0, low_open=True)
        _check("sheep.damping", self.damping, 0.0)
        _check("sheep.max_force", self.max_force, 0.0, low_open=True)
        _check("sheep.max_speed", self.max_speed, 0.0, low_open=True)
        _check("sheep.view_radius", self.view_radius, 0.0, low_open=True)
        for name in ("separation", "alignment", "cohesion", "fear", "obstacle"):
            _check(f"sheep.{name}", getattr(self, name), 0.0, 1000.0)
        _check("sheep.restitution", self.restitution, 0.0, 1.0)


@dataclass(frozen=True)
class ShepherdParams:
    """The shepherd robot: a point mass pushed by the controller's force."""

    mass: float = 0.2
    damping: float = 1.0
    """Damping d of -d v (v in m/s): terminal speed = max_force / damping m/s."""
    max_force: float = 15.0
    """Largest force magnitude a controller may apply (TA); larger commands are scaled down."""
    restitution: float = 0.1

    def __post_init__(self) -> None:
        _check("shepherd.mass", self.mass, 0.0, low_open=True)
        _check("shepherd.damping", self.damping, 0.0, low_open=True)
        _check("shepherd.max_force", self.max_force, 0.0, 100.0, low_open=True)
        _check("shepherd.restitution", self.restitution, 0.0, 1.0)


@dataclass(frozen=True)
class Range:
    """A clipped Gaussian: mean (mid-range by default), sd, and hard bounds."""

    low: float
    high: float
    sd: float | None = None
    """Standard deviation; None = a quarter of the range."""

    def __post_init__(self) -> None:
        _check("range.low", self.low)
        _check("range.high", self.high)
        if self.high < self.low:
            raise ValueError(f"range high {self.high} < low {self.low}")
        if self.sd is not None:
            _check("range.sd", self.sd, 0.0)


@dataclass(frozen=True)
class BehaviorRandomization:
    """Per-episode draws of the behaviour coefficients (the paper's domain randomization).

    A ``None`` field keeps the SheepParams value. Ranges from the paper: separation 0.5-1.5,
    cohesion 3-7, alignment 2-4, fear 13-17 (perturbed-fence training; fixed 15 for filter).
    """

    separation: Range | None = None
    alignment: Range | None = None
    cohesion: Range | None = None
    fear: Range | None = None

    @staticmethod
    def paper(fear_range: bool = True) -> "BehaviorRandomization":
        return BehaviorRandomization(
            separation=Range(0.5, 1.5), alignment=Range(2.0, 4.0), cohesion=Range(3.0, 7.0),
            fear=Range(13.0, 17.0) if fear_range else None)


@dataclass(frozen=True)
class EpisodeParams:
    """Episode termination rules and the shepherd's decision rate."""

    max_steps: int = 5000
    """Time limit in simulation steps."""
    frame_skip: int = 5
    """Simulation steps per shepherd decision (the action repeats for these frames)."""
    violations: bool = False
    """Apply the paper's violation termination (training); evaluation runs without it."""
    # The violation thresholds' one home: the simulator's termination, the learned shepherd's
    # reward, its hand-over watchdog's defaults and its diagnosis all read these.
    flock_radius_penalty: float = 25.0
    """px: flock radius (max distance to the sheep centre) above which training penalizes."""
    flock_radius_limit: float = 30.0
    """px: flock radius above which the episode ends as a violation (when violations is on)."""
    shepherd_distance_penalty: float = 50.0
    """px: shepherd distance to the sheep centre above which training penalizes."""
    shepherd_distance_limit: float = 60.0
    """px: shepherd distance above which the episode ends as a violation (when violations is on)."""
    violation_patience: int = 0
    """Steps a crossed limit may last before the episode ends as a violation (0: at once, the
    paper's rule); a step back within both limits restarts the count."""

    def __post_init__(self) -> None:
        _check_int("episode.violation_patience", self.violation_patience, 0)
        _check_int("episode.max_steps", self.max_steps, 1)
        _check_int("episode.frame_skip", self.frame_skip, 1, 100)
        if not isinstance(self.violations, bool):  # a quoted "false" must not switch them on
            raise ValueError(f"episode.violations must be true or false, got {self.violations!r}")
        for name in ("flock_radius_penalty", "flock_radius_limit", "shepherd_distance_penalty",
                     "shepherd_distance_limit"):
            _check(f"episode.{name}", getattr(self, name), 0.0, low_open=True)
        if self.flock_radius_limit < self.flock_radius_penalty:
            raise ValueError(f"episode.flock_radius_limit {self.flock_radius_limit} < "
                             f"episode.flock_radius_penalty {self.flock_radius_penalty}")
        if self.shepherd_distance_limit < self.shepherd_distance_penalty:
            raise ValueError(f"episode.shepherd_distance_limit {self.shepherd_distance_limit} < "
                             f"episode.shepherd_distance_penalty {self.shepherd_distance_penalty}")


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator configuration."""

    world: WorldParams = field(default_factory=WorldParams)
    sheep: SheepParams = field(default_factory=SheepParams)
    shepherd: ShepherdParams = field(default_factory=ShepherdParams)
    episode: EpisodeParams = field(default_factory=EpisodeParams)
    randomization: BehaviorRandomization = field(default_factory=BehaviorRandomization)
    n_sheep: int = 3

    def __post_init__(self) -> None:
        _check_int("n_sheep", self.n_sheep, 1, 500)

    def replace(self, **sections: Any) -> "SimConfig":
        """Copy with some fields of sections replaced, e.g. ``cfg.replace(sheep={'fear': 5})``."""
        changes = {}
        for name, value in sections.items():
            current = getattr(self, name)
            if isinstance(value, dict) and dataclasses.is_dataclass(current):
                changes[name] = dataclasses.replace(current, **value)
            else:
                changes[name] = value
        return dataclasses.replace(self, **changes)


def config_from_dict(data: dict | None) -> SimConfig:
    """Build a validated SimConfig from a plain mapping (as read from YAML)."""
    if data is not None and not isinstance(data, dict):
        raise ValueError(f"a sim config must be a mapping of sections, got {type(data).__name__}")
    data = dict(data or {})
    allowed = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f"unknown section(s) in sim config: {sorted(unknown)}; allowed: {sorted(allowed)}")
    rand = data.get("randomization") or {}
    if not isinstance(rand, dict):
        raise ValueError("randomization must be a mapping")
    ranges = {}
    for key, value in rand.items():
        if key not in {f.name for f in dataclasses.fields(BehaviorRandomization)}:
            raise ValueError(f"unknown key in randomization: {key!r}")
        try:
            ranges[key] = None if value is None else dataclass_from_mapping(Range, value, f"randomization.{key}")
        except (TypeError, ValueError) as err:  # Range's own messages say only "range"
            raise ValueError(f"randomization.{key}: {err}") from None
    return SimConfig(
        world=dataclass_from_mapping(WorldParams, data.get("world"), "world"),
        sheep=dataclass_from_mapping(SheepParams, data.get("sheep"), "sheep"),
        shepherd=dataclass_from_mapping(ShepherdParams, data.get("shepherd"), "shepherd"),
        episode=dataclass_from_mapping(EpisodeParams, data.get("episode"), "episode"),
        randomization=BehaviorRandomization(**ranges),
        n_sheep=data.get("n_sheep", 3),
    )


def config_to_dict(cfg: SimConfig) -> dict:
    """Inverse of config_from_dict (for logs, bags and model cards)."""
    return dataclasses.asdict(cfg)


def load_config(path: str | Path | None = None) -> SimConfig:
    """Load a SimConfig from YAML; ``None`` = the defaults. Errors name the file."""
    if path is None:
        return SimConfig()
    return load_yaml_config(path, "sim config", config_from_dict)
