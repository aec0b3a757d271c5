"""Every hyper-parameter of a training run, in one dataclass loaded from layered regime YAMLs.

Regimes live in ``share/herd_policy/config/train_<regime>.yaml`` (``--config filter`` finds
``train_filter.yaml``; a path works too). The :class:`TrainConfig` defaults are the one home of
every default, and ``train_base.yaml`` states them (a test keeps the two equal). A regime file
names the regime it ``extends`` (absent: ``base``) and states only what it changes; resolution is
a deep merge from ``base`` down (mappings merge key by key, any other value replaces). A run's
config hash (:meth:`TrainConfig.hash`) is stored in its checkpoints, and resuming with a different
config is refused.

A recipe (``recipe_<name>.yaml``, :func:`load_recipe`) chains regimes into stages, each started
from a snapshot of an earlier one, and ends in an ensemble: ``train --recipe default``.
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
from herd_policy.steering_actions import SteeringActionParams
from herd_sim.config_io import dataclass_from_mapping, read_yaml
from herd_sim.params import SimConfig, config_from_dict, config_to_dict


CONFIG_VERSION = 2
"""Enters every config hash; bump it when the hash's definition or the meaning of a field changes,
so that older runs refuse to resume instead of resuming under a new reading (1: hashes before
layered regimes, with fields left out while at their defaults; 2: the whole resolved config)."""

NOT_HASHED = ("total_decisions", "checkpoint_every_s", "threads")
"""The fields that do not shape what is learned, left out of the config hash: where a run stops
(a longer run continues the same learning), how often it saves, how many torch threads compute it.
Changing only these resumes a run; a change of any other field is another run."""


@dataclass(frozen=True)
class TrainConfig:
    """A training regime (units: decisions = one action choice of one environment)."""

    regime: str = "base"
    """Name used in the run name and the model card (each regime file states its own)."""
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
    """Fine-tuning: a single-network model file (a path, or a shipped model's file name) whose
    weights initialise the online and target networks of a fresh run ("" = random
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
        """sha256 (first 16 hex digits) of the fully resolved config as plain data, with
        :data:`CONFIG_VERSION`, less the :data:`NOT_HASHED` fields; ``init_model`` enters as the
        sha256 of the file it resolves to (an input of the run, not a path)."""
        d = self.to_dict()
        for key in NOT_HASHED:
            del d[key]
        if self.init_model:
            from herd_policy.model import file_sha256, resolve_model_path

            d["init_model"] = file_sha256(resolve_model_path(self.init_model))
        d["config_version"] = CONFIG_VERSION
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _section(cls, data, where):
    if cls is ReplayConfig and isinstance(data, dict) and "frame_shape" in data:
        data = dict(data, frame_shape=tuple(data["frame_shape"]))  # YAML has no tuples
    if cls is SteeringActionParams and isinstance(data, dict) and isinstance(data.get("radius_offsets"), list):
        data = dict(data, radius_offsets=tuple(data["radius_offsets"]))
    return dataclass_from_mapping(cls, data, where)


def env_from_mapping(env: dict | None) -> EnvConfig:
    """The ``env`` section of a regime YAML (YAML lists become the tuples EnvConfig holds)."""
    env = dict(env or {})
    env_kwargs = {}
    if "scenarios" in env:
        env_kwargs["scenarios"] = tuple(env.pop("scenarios"))
    for key, cls in (("reward", RewardParams), ("actions", ActionParams), ("planner", PlannerParams),
                     ("steering", SteeringActionParams)):
        if key in env:
            env_kwargs[key] = _section(cls, env.pop(key), f"env.{key}")
    env_kwargs.update(env)
    return EnvConfig(**env_kwargs)


def deep_merge(base: dict, over: dict) -> dict:
    """``base`` with ``over`` laid on it: mappings merge key by key, any other value (a scalar,
    a list, null) replaces. Neither argument is modified."""
    out = dict(base)
    for key, value in over.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def config_from_mapping(data: dict) -> TrainConfig:
    """The TrainConfig of a plain mapping laid on the defaults (a partial ``sim`` keeps
    TrainConfig's own episode settings, as every other section keeps its defaults)."""
    if data is not None and not isinstance(data, dict):
        raise ValueError(f"a training config must be a mapping, got {type(data).__name__}")
    data = dict(data or {})
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = set(data) - top
    if unknown:
        raise ValueError(f"unknown key(s) in training config: {sorted(unknown)}; allowed: {sorted(top)}")
    env = env_from_mapping(data.pop("env", None))
    kwargs = {k: v for k, v in data.items() if k not in ("sim", "learner", "replay", "epsilon", "demos")}
    default_sim = TrainConfig.__dataclass_fields__["sim"].default_factory()
    sim = data.get("sim")
    if sim is not None and not isinstance(sim, dict):
        raise ValueError(f"sim must be a mapping, got {type(sim).__name__}")
    return TrainConfig(
        sim=config_from_dict(deep_merge(config_to_dict(default_sim), sim)) if sim else default_sim,
        env=env,
        learner=_section(LearnerConfig, data.get("learner"), "learner"),
        replay=_section(ReplayConfig, data.get("replay"), "replay"),
        epsilon=_section(EpsilonSchedule, data.get("epsilon"), "epsilon"),
        demos=_section(DemoConfig, data.get("demos"), "demos"),
        **kwargs)


ROOT_REGIME = "base"
"""The regime every chain of ``extends`` ends in (``train_base.yaml``: the dataclass defaults)."""


def _installed_config(file_name: str) -> Path | None:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory("herd_policy")) / "config" / file_name
    except PackageNotFoundError:
        return None


def _resolve_named(name_or_path: str, prefix: str, near: Path | None) -> Path:
    """``<prefix><name>.yaml`` next to ``near`` (the referring file's folder) if it is there, else
    the installed one; a ``.yaml`` path as it is (a relative one from ``near``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return near / p if near is not None and not p.is_absolute() else p
    file_name = f"{prefix}{name_or_path}.yaml"
    if near is not None and (near / file_name).is_file():
        return near / file_name
    installed = _installed_config(file_name)
    return installed if installed is not None else Path(file_name)


def resolve_regime(name_or_path: str, near: Path | None = None) -> Path:
    """``filter`` -> ``train_filter.yaml`` (next to ``near`` if there, else the installed one);
    a path is used as it is."""
    return _resolve_named(name_or_path, "train_", near)


def regime_layers(name_or_path: str, near: Path | None = None) -> list[tuple[Path, dict]]:
    """(file, mapping without ``extends``) of the regime and every regime it extends, root
    (``base``) first; ValueError naming the file for an unknown parent or a cycle."""
    chain: list[tuple[Path, dict]] = []
    path, referrer = resolve_regime(name_or_path, near), None
    while True:
        if not path.is_file():
            where = f"training config {referrer[0]}: extends {referrer[1]!r}, but" if referrer else "training config"
            raise ValueError(f"{where} {path} does not exist (a regime name finds train_<name>.yaml next to "
                             f"the file that names it or among the installed ones; a .yaml path is a file)")
        if any(path.resolve() == seen.resolve() for seen, _ in chain):
            names = " -> ".join(str(p) for p, _ in chain) + f" -> {path}"
            raise ValueError(f"training config {chain[0][0]}: 'extends' makes a cycle: {names}")
        data = read_yaml(path, "training config")
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ValueError(f"training config {path} must be a mapping, got {type(data).__name__}")
        data = dict(data)
        is_root = path.name == f"train_{ROOT_REGIME}.yaml"
        parent = data.pop("extends", None if is_root else ROOT_REGIME)
        chain.append((path, data))
        if parent is None:
            break
        if is_root:
            raise ValueError(f"training config {path}: the base regime extends nothing (it is the defaults)")
        if not isinstance(parent, str) or not parent:
            raise ValueError(f"training config {path}: extends must be a regime name or a .yaml path, got {parent!r}")
        referrer = (path, parent)
        path = resolve_regime(parent, path.parent)
    return chain[::-1]


def resolve_regime_mapping(name_or_path: str, near: Path | None = None) -> tuple[dict, list[Path]]:
    """The regime's fully resolved mapping (every layer merged, checked layer by layer so that an
    error names the file that caused it) and its files, root first."""
    data: dict = {}
    layers = regime_layers(name_or_path, near)
    for path, layer in layers:
        data = deep_merge(data, layer)
        try:
            config_from_mapping(data)
        except (TypeError, ValueError) as err:
            raise ValueError(f"training config {path}: {err}") from err
    return data, [p for p, _ in layers]


def load_train_config(name_or_path: str, near: Path | None = None, **overrides) -> TrainConfig:
    """The regime's resolved TrainConfig with ``overrides`` (None values ignored); errors name the file."""
    data, files = resolve_regime_mapping(name_or_path, near)
    extra = {k: v for k, v in overrides.items() if v is not None}
    try:
        return config_from_mapping({**data, **extra})
    except (TypeError, ValueError) as err:
        raise ValueError(f"training config {files[-1]} with {extra}: {err}") from err


# -- recipes: stages of regimes, each from an earlier stage's snapshot, then an ensemble -------------

@dataclass(frozen=True)
class RecipeStage:
    name: str
    regime: str
    """As the recipe names it (a regime name or a .yaml path)."""
    config: TrainConfig
    """The regime resolved, with the stage's ``total_decisions`` (``init_model`` is set when the
    recipe runs: the earlier stage's snapshot under ``--runs``)."""
    init_stage: str | None = None
    init_snapshot: int | None = None
    """Decisions of the earlier stage's snapshot (``snapshots/model_<decisions>.pt``)."""


@dataclass(frozen=True)
class RecipeEnsemble:
    stage: str
    top: int
    out: str
    """The ensemble model file; a relative path is under ``--runs``."""
    ranking: str = "training"
    from_decisions: int = 0


@dataclass(frozen=True)
class Recipe:
    path: Path
    stages: tuple[RecipeStage, ...]
    ensemble: RecipeEnsemble | None = None

    def stage(self, name: str) -> RecipeStage:
        return next(s for s in self.stages if s.name == name)


def resolve_recipe(name_or_path: str) -> Path:
    """``default`` -> the installed ``recipe_default.yaml``; a path is used as it is."""
    return _resolve_named(name_or_path, "recipe_", None)


def _keys(where: str, data, required: set, optional: set = frozenset()) -> dict:
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping, got {data!r}")
    missing, unknown = required - set(data), set(data) - required - optional
    if missing or unknown:
        raise ValueError(f"{where}: " + "; ".join(
            ([f"missing key(s) {sorted(missing)}"] if missing else [])
            + ([f"unknown key(s) {sorted(unknown)}"] if unknown else []))
            + f" (keys: {sorted(required)} and optionally {sorted(optional)})")
    return data


def _count(where: str, value, low: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{where} must be an integer >= {low}, got {value!r}")
    return value


def load_recipe(name_or_path: str) -> Recipe:
    """A recipe YAML: ``stages`` in order, each ``name``, ``regime`` (resolved next to the recipe
    first), ``total_decisions`` and, but for the first, ``init: {stage, snapshot}``; then an
    optional ``ensemble: {stage, top, out, ranking: training, from_decisions}``. Its structure and
    regimes are checked here (ValueError naming the file); whether the snapshots will exist is
    checked against the trainer's schedule by ``herd_policy.train.check_recipe``."""
    path = resolve_recipe(name_or_path)
    data = read_yaml(path, "recipe")
    try:
        _keys("the recipe", data, {"stages"}, {"ensemble"})
        if not isinstance(data["stages"], list) or not data["stages"]:
            raise ValueError("stages must be a non-empty list")
        stages: list[RecipeStage] = []
        for i, raw in enumerate(data["stages"]):
            where = f"stage {i + 1}"
            _keys(where, raw, {"name", "regime", "total_decisions"}, {"init"})
            name = raw["name"]
            if not isinstance(name, str) or not name:
                raise ValueError(f"{where}: name must be a non-empty string, got {name!r}")
            where = f"stage {name!r}"
            if name in {s.name for s in stages}:
                raise ValueError(f"{where}: another stage has the same name")
            total = _count(f"{where}: total_decisions", raw["total_decisions"], 1)
            init_stage = init_snapshot = None
            if "init" in raw:
                init = _keys(f"{where}: init", raw["init"], {"stage", "snapshot"})
                init_stage, init_snapshot = init["stage"], _count(f"{where}: init.snapshot", init["snapshot"], 0)
                if init_stage not in {s.name for s in stages}:
                    raise ValueError(f"{where}: init.stage {init_stage!r} is not an earlier stage (earlier: "
                                     f"{[s.name for s in stages]})")
            if not isinstance(raw["regime"], str) or not raw["regime"]:
                raise ValueError(f"{where}: regime must be a regime name or a .yaml path, got {raw['regime']!r}")
            cfg = load_train_config(raw["regime"], near=path.parent, total_decisions=total)
            if cfg.init_model:
                raise ValueError(f"{where}: regime {raw['regime']!r} names its own init_model {cfg.init_model!r}; "
                                 f"in a recipe a stage starts from an earlier stage's snapshot (init)")
            same = [s.name for s in stages if s.config.run_name == cfg.run_name]
            if same:
                raise ValueError(f"{where}: its run {cfg.run_name} is also stage {same[0]!r}'s (one run folder each)")
            stages.append(RecipeStage(name, raw["regime"], cfg, init_stage, init_snapshot))
        ensemble = None
        if data.get("ensemble") is not None:
            e = _keys("ensemble", data["ensemble"], {"stage", "top", "out"}, {"ranking", "from_decisions"})
            if e["stage"] not in {s.name for s in stages}:
                raise ValueError(f"ensemble: stage {e['stage']!r} is not a stage of the recipe")
            if e.get("ranking", "training") != "training":
                raise ValueError(f"ensemble: ranking {e['ranking']!r}: a recipe ranks by the trainer's own "
                                 f"evaluations ('training'); rescore with `snapshots score` by hand")
            if not isinstance(e["out"], str) or not e["out"]:
                raise ValueError(f"ensemble: out must be a file name or path, got {e['out']!r}")
            ensemble = RecipeEnsemble(e["stage"], _count("ensemble: top", e["top"], 1), e["out"], "training",
                                      _count("ensemble: from_decisions", e.get("from_decisions", 0), 0))
    except (TypeError, ValueError) as err:
        raise ValueError(f"recipe {path}: {err}") from err
    return Recipe(path, tuple(stages), ensemble)
