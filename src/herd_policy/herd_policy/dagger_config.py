"""Every setting of a DAgger run, in one dataclass loaded from a regime YAML.

Regimes live in ``share/herd_policy/config/dagger_<regime>.yaml`` (``--config filter-pixels``
finds ``dagger_filter-pixels.yaml``; a path works too). As with ``train``, the config hash is
stored in the checkpoint and resuming with a different config is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from herd_policy.env import EnvConfig
from herd_policy.train_config import env_from_mapping
from herd_sim.config_io import load_yaml_config
from herd_sim.params import SimConfig, config_from_dict, config_to_dict


@dataclass(frozen=True)
class DaggerConfig:
    """A DAgger regime (Ross et al. 2011). Units: decisions (one action choice of one
    environment, ``frame_skip`` simulation steps), rounds (collect -> aggregate -> train), updates
    (one Adam step on one batch)."""

    regime: str = "filter-pixels"
    """Name used in the run name and the model card."""
    seed: int = 0
    """Seeds the environments, the network initialisation, the mixing draws and the batches."""
    rounds: int = 30
    """Stop after this many rounds (round 0 = the expert alone)."""
    n_envs: int = 16
    expert: str = "complex"
    """Rule controller whose snapped action labels every visited state."""
    expert_params: dict = field(default_factory=dict)
    """Parameters of that rule (``herd_baselines.params``), e.g. ``{steering: direct}``: head
    straight for the rule's waypoint instead of the velocity-braking ``arrive`` law, whose snapped
    full-force actions flip to the opposite direction at 43 % of the decisions."""
    min_waypoint_distance: float = 0.0
    """States where the expert's waypoint is closer than this (px) to the shepherd are not
    stored. Why: the rule hovers about its steering point (3/4 of its decisions within 10 px of
    its waypoint, moving ~6 px per decision), and its snapped label there flips to the opposite
    direction half the time, a pattern of sub-pixel position and speed; farther away the label
    is the way to the waypoint. 0 = store every state."""
    first_round_decisions: int = 48_000
    """Decisions of round 0, driven by the expert alone."""
    round_decisions: int = 16_000
    """Decisions of every later round."""
    beta_decay: float = 0.5
    """Round r >= 1 follows the expert's action at each decision with probability
    ``beta_decay ** r`` and the learner's greedy action otherwise (round 0: beta = 1)."""
    first_round_updates: int = 4_000
    round_updates: int = 2_000
    """Updates after each round, on uniform batches from everything collected so far."""
    batch_size: int = 128
    lr: float = 2.5e-4
    grad_clip: float = 10.0
    label_smoothing: float = 0.0
    augment: bool = False
    """Turn or mirror every training row by a random symmetry of the square, its label with it
    (``herd_policy.symmetry``): eight views of each labelled state."""
    bf16: bool = True
    """bf16 autocast of the forward and backward passes (fp32 weights and Adam state)."""
    channels_last: bool = True
    eval_every_rounds: int = 1
    """Greedy evaluation on held-out seeds after every this many rounds (0 = never)."""
    eval_episodes: int = 16
    eval_max_steps: int = 5_000
    eval_seed: int = 1_000_000
    threads: int = 2
    sim: SimConfig = field(default_factory=lambda: SimConfig().replace(episode={"violations": False,
                                                                                "max_steps": 5000}))
    """Rollout episodes: as evaluation runs them (violations do not end them), so that the
    learner's states there reach the data set."""
    env: EnvConfig = field(default_factory=lambda: EnvConfig(sheep_mode="pixels"))

    def __post_init__(self):
        for name in ("rounds", "n_envs", "first_round_decisions", "round_decisions", "batch_size",
                     "eval_episodes", "eval_max_steps", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("seed", "first_round_updates", "round_updates", "eval_every_rounds", "eval_seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if not isinstance(self.expert, str) or not self.expert:
            raise ValueError(f"expert must name a rule controller, got {self.expert!r}")
        if not isinstance(self.expert_params, dict):
            raise ValueError(f"expert_params must be a mapping of rule parameters, got {self.expert_params!r}")
        from herd_baselines.registry import make_controller

        try:
            make_controller(self.expert, **self.expert_params)
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"expert {self.expert!r} with {self.expert_params}: {err}") from err
        if not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError(f"beta_decay must be in [0, 1], got {self.beta_decay}")
        if not self.lr > 0 or not self.grad_clip > 0:
            raise ValueError(f"lr and grad_clip must be positive, got {self.lr}, {self.grad_clip}")
        if not isinstance(self.augment, bool):
            raise ValueError(f"augment must be true or false, got {self.augment!r}")
        if not (isinstance(self.min_waypoint_distance, (int, float)) and 0.0 <= self.min_waypoint_distance < 1e6):
            raise ValueError(f"min_waypoint_distance must be a distance >= 0 in px, got {self.min_waypoint_distance!r}")
        if not 0.0 <= self.label_smoothing < 1.0:
            raise ValueError(f"label_smoothing must be in [0, 1), got {self.label_smoothing}")

    def beta(self, round_: int) -> float:
        """Probability of following the expert's action in round ``round_``."""
        return 1.0 if round_ == 0 else float(self.beta_decay ** round_)

    def decisions(self, round_: int) -> int:
        return self.first_round_decisions if round_ == 0 else self.round_decisions

    def updates(self, round_: int) -> int:
        return self.first_round_updates if round_ == 0 else self.round_updates

    @property
    def run_name(self) -> str:
        return f"dagger-{self.regime}__seed{self.seed}"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["sim"] = config_to_dict(self.sim)
        return json.loads(json.dumps(d))

    def hash(self) -> str:
        """Stable hash of everything that shapes the learning: not the stopping point, threads,
        or the held-out evaluation (which only reads the network), so those may change on resume."""
        d = self.to_dict()
        for key in ("rounds", "threads", "eval_every_rounds", "eval_episodes", "eval_max_steps", "eval_seed"):
            d.pop(key)
        for key, unused in (("augment", False), ("expert_params", {}), ("min_waypoint_distance", 0.0)):  # added after the first run:
            if d[key] == unused:  # absent from the hash when unused, so that run stays resumable
                d.pop(key)
        if self.sim.episode.violation_patience == 0:  # added later too
            d["sim"]["episode"].pop("violation_patience")
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def config_from_mapping(data: dict | None) -> DaggerConfig:
    data = dict(data or {})
    top = {f.name for f in dataclasses.fields(DaggerConfig)}
    unknown = set(data) - top
    if unknown:
        raise ValueError(f"unknown key(s) in DAgger config: {sorted(unknown)}; allowed: {sorted(top)}")
    kwargs = {k: v for k, v in data.items() if k not in ("sim", "env")}
    if "sim" in data:
        kwargs["sim"] = config_from_dict(data["sim"])
    if "env" in data:
        kwargs["env"] = env_from_mapping(data["env"])
    return DaggerConfig(**kwargs)


def resolve_regime(name_or_path: str) -> Path:
    """``filter-pixels`` -> the installed ``dagger_filter-pixels.yaml``; a path is used as it is."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("herd_policy")) / "config" / f"dagger_{name_or_path}.yaml"


def load_dagger_config(name_or_path: str, **overrides) -> DaggerConfig:
    """The regime's DaggerConfig with ``overrides`` (None values ignored); errors name the file."""

    def build(data):
        data = dict(data or {})
        data.update({k: v for k, v in overrides.items() if v is not None})
        return config_from_mapping(data)

    return load_yaml_config(resolve_regime(name_or_path), "DAgger config", build)
