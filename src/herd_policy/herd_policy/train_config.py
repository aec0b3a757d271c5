"""Every hyper-parameter of a training run, in one dataclass loaded from a regime YAML.

Regimes live in ``share/herd_policy/config/train_<regime>.yaml`` (``--config filter`` finds
``train_filter.yaml``; a path works too). A run's config hash is stored in its checkpoints, and
resuming with a different config is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path


from herd_planner.params import PlannerParams
from herd_policy.actions import ActionParams
from herd_policy.demos import DemoConfig
from herd_policy.dqn import EpsilonSchedule, LearnerConfig
from herd_policy.env import EnvConfig
from herd_policy.replay import ReplayConfig
from herd_policy.reward import RewardParams
from herd_sim.config_io import dataclass_from_mapping, load_yaml_config
from herd_sim.params import SimConfig, config_from_dict, config_to_dict


@dataclass(frozen=True)
class TrainConfig:
    """A training regime (units: decisions = one action choice of one environment)."""

    regime: str = "filter"
    """Name used in the run name and the model card."""
    seed: int = 0
    """Seeds the environments, the network initialisation, replay sampling and exploration."""
    total_decisions: int = 2_000_000
    """Stop after this many decisions (summed over environments)."""
    n_envs: int = 16
    """Environments stepped together (one batched simulator)."""
    decisions_per_update: int = 4
    """One learner update (batch) per this many decisions."""
    batch_size: int = 32
    learning_starts: int = 5_000
    """Decisions collected with the initial epsilon before the first update."""
    eval_every: int = 50_000
    """Greedy evaluation on held-out seeds every this many decisions (0 = never)."""
    eval_episodes: int = 8
    """Evaluation episodes per scenario."""
    eval_max_steps: int = 5_000
    eval_seed: int = 1_000_000
    """First held-out seed (training seeds are drawn below 2^31 from the run seed's stream)."""
    checkpoint_every_s: float = 600.0
    """Wall seconds between checkpoints (one is also written at the end and on SIGINT/SIGTERM)."""
    threads: int = 2
    """torch intra-op threads."""
    sim: SimConfig = field(default_factory=lambda: SimConfig().replace(episode={"violations": True, "max_steps": 6000}))
    env: EnvConfig = field(default_factory=EnvConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    epsilon: EpsilonSchedule = field(default_factory=EpsilonSchedule)
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Demonstrations (DQfD); the default (no expert) is the paper's plain double DQN."""
    init_model: str = ""
    """Fine-tuning: a model file (a path, or a shipped model's name such as ``filter-dqfd.pt``)
    whose weights initialise the online and target networks of a fresh run ("" = random
    initialisation). Its sha256, not its path, enters the config hash."""

    def __post_init__(self):
        for name in ("total_decisions", "n_envs", "decisions_per_update", "batch_size", "eval_episodes",
                     "eval_max_steps", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("learning_starts", "eval_every", "seed", "eval_seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if not isinstance(self.init_model, str):
            raise ValueError(f"init_model must be a model file name or path (a string), got {self.init_model!r}")
        if not self.checkpoint_every_s > 0:
            raise ValueError(f"checkpoint_every_s must be positive, got {self.checkpoint_every_s}")

    @property
    def run_name(self) -> str:
        return f"{self.regime}__seed{self.seed}"

    def to_dict(self) -> dict:
        """Plain data (lists, not tuples) that YAML and JSON can hold and config_from_mapping reads."""
        d = dataclasses.asdict(self)
        d["sim"] = config_to_dict(self.sim)
        return json.loads(json.dumps(d))

    def hash(self) -> str:
        """Stable hash of everything that shapes the learning (not the stopping point)."""
        d = self.to_dict()
        for key in ("total_decisions", "checkpoint_every_s", "threads"):
            d.pop(key)
        # Options added after runs exist enter the hash only when used, so that a regime that
        # leaves them at their defaults keeps its hash (and its runs stay resumable).
        if self.init_model:
            from herd_policy.model import file_sha256, resolve_model_path

            d["init_model"] = file_sha256(resolve_model_path(self.init_model))
        else:
            d.pop("init_model")
        if self.learner.td_weight == 1.0:
            d["learner"].pop("td_weight")
        if self.replay.n_step == 1:
            d["replay"].pop("n_step")
        if not self.demos.expert_params:
            d["demos"].pop("expert_params")
        if not self.demos.intervene and not self.demos.intervene_params:
            d["demos"].pop("intervene")
            d["demos"].pop("intervene_params")
        if self.demos.intervention_penalty is None:
            d["demos"].pop("intervention_penalty")
        if self.demos.intervene_beta == 1.0:
            d["demos"].pop("intervene_beta")
        if self.sim.episode.violation_patience == 0:
            d["sim"]["episode"].pop("violation_patience")
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _section(cls, data, where):
    if cls is ReplayConfig and isinstance(data, dict) and "frame_shape" in data:
        data = dict(data, frame_shape=tuple(data["frame_shape"]))  # YAML has no tuples
    return dataclass_from_mapping(cls, data, where)


def env_from_mapping(env: dict | None) -> EnvConfig:
    """The ``env`` section of a regime YAML (YAML lists become the tuples EnvConfig holds)."""
    env = dict(env or {})
    env_kwargs = {}
    if "scenarios" in env:
        env_kwargs["scenarios"] = tuple(env.pop("scenarios"))
    for key, cls in (("reward", RewardParams), ("actions", ActionParams), ("planner", PlannerParams)):
        if key in env:
            env_kwargs[key] = _section(cls, env.pop(key), f"env.{key}")
    env_kwargs.update(env)
    return EnvConfig(**env_kwargs)


def config_from_mapping(data: dict) -> TrainConfig:
    data = dict(data or {})
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = set(data) - top
    if unknown:
        raise ValueError(f"unknown key(s) in training config: {sorted(unknown)}; allowed: {sorted(top)}")
    env = env_from_mapping(data.pop("env", None))
    kwargs = {k: v for k, v in data.items() if k not in ("sim", "learner", "replay", "epsilon", "demos")}
    return TrainConfig(
        sim=config_from_dict(data["sim"]) if "sim" in data else TrainConfig().sim,
        env=env,
        learner=_section(LearnerConfig, data.get("learner"), "learner"),
        replay=_section(ReplayConfig, data.get("replay"), "replay"),
        epsilon=_section(EpsilonSchedule, data.get("epsilon"), "epsilon"),
        demos=_section(DemoConfig, data.get("demos"), "demos"),
        **kwargs)


def resolve_regime(name_or_path: str) -> Path:
    """``filter`` -> the installed ``train_filter.yaml``; a path is used as it is."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("herd_policy")) / "config" / f"train_{name_or_path}.yaml"


def load_train_config(name_or_path: str, **overrides) -> TrainConfig:
    """The regime's TrainConfig with ``overrides`` (None values ignored); errors name the file."""

    def build(data):
        data = dict(data or {})
        data.update({k: v for k, v in overrides.items() if v is not None})
        return config_from_mapping(data)

    return load_yaml_config(resolve_regime(name_or_path), "training config", build)
