"""Shipped model files: the Q-network's weights plus everything needed to run it.

A model file (``torch.save`` of a dict, loaded with ``weights_only=True``) carries:
``format`` (MODEL_FORMAT), ``network`` (QNetwork constructor config), ``weights``,
``env`` (the observation/action settings the policy was trained with: sheep_mode, frame stack,
view centre, action space with its force or steering-point parameters, planner params; files
written before the steering-point actions have no ``action_space`` and are read as the force
actions and the shepherd-centred view), ``train`` (the full training config), ``config_hash``, ``decisions``.
The policy node and the evaluator rebuild the network from the file alone.

An *ensemble* model file (:func:`save_ensemble`) has ``members`` (a list of weight dicts of the
same network) in place of ``weights`` and ``member_files`` (name, sha256, decisions and config
hash of each source file); :func:`load_model` returns it as a :class:`QEnsemble`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from herd_planner.params import PlannerParams
from herd_policy.actions import ActionParams
from herd_policy.network import QEnsemble, QNetwork
from herd_policy.steering_actions import SteeringActionParams

MODEL_FORMAT = "herd-dqn-v1"


class ModelError(ValueError):
    """A model file is missing, unreadable, corrupt or of another format (names the file)."""


def _write(path: Path, blob: dict) -> Path:
    """Atomic: a reader never sees half a model file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path


OBSERVATION_KEYS = ("sheep_mode", "frame_stack", "view_centre", "action_space", "steering")
"""The ``env`` entries a network's inputs and outputs mean something under: a model fine-tuned
from another must agree on all of them."""


def env_meta(env_cfg) -> dict:
    """The ``env`` entry of a model file for an ``herd_policy.env.EnvConfig`` (plain data)."""
    steering = env_cfg.action_space == "steering"
    return {"sheep_mode": env_cfg.sheep_mode, "frame_stack": env_cfg.frame_stack,
            "scenarios": list(env_cfg.scenarios), "view_centre": env_cfg.view_centre,
            "action_space": env_cfg.action_space,
            "steering": ({**dataclasses.asdict(env_cfg.steering),
                          "radius_offsets": list(env_cfg.steering.radius_offsets)} if steering else None),
            "actions": dataclasses.asdict(env_cfg.actions), "planner": dataclasses.asdict(env_cfg.planner)}


def meta_objects(env: dict) -> dict:
    """The parameter objects of a model's ``env`` entry: ``actions`` (ActionParams), ``planner``
    (PlannerParams), ``steering`` (SteeringActionParams, None for force actions); ``env`` itself
    with the defaults of older files filled in."""
    env = dict(env)
    env.setdefault("view_centre", "shepherd")
    env.setdefault("action_space", "force")
    env.setdefault("steering", None)
    steering = env["steering"]
    if env["action_space"] == "steering":
        steering = SteeringActionParams(**{**steering, "radius_offsets": tuple(steering["radius_offsets"])})
    return {"env": env, "actions": ActionParams(**env["actions"]), "planner": PlannerParams(**env["planner"]),
            "steering": steering if env["action_space"] == "steering" else None}


def save_model(path, network: QNetwork, env_cfg, train: dict, config_hash: str, decisions: int) -> Path:
    path = Path(path)
    blob = {
        "format": MODEL_FORMAT,
        "network": dict(network.config),
        "weights": {k: v.detach().cpu().contiguous() for k, v in network.state_dict().items()},
        "env": env_meta(env_cfg),
        "train": train,
        "config_hash": config_hash,
        "decisions": int(decisions),
    }
    return _write(path, blob)


DEFAULT_MODEL = "filter-dqfd-patience-ensemble.pt"
"""The shipped model a DQN controller loads when given none (the policy node, ``evaluate
--controller dqn``, ``make demo``): share/herd_policy/models/, with its card beside it."""


def shipped_model_path(name: str = DEFAULT_MODEL) -> Path:
    """Where the installed package keeps shipped model ``name`` (``share/herd_policy/models``)."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("herd_policy")) / "models" / name


def resolve_model_path(name_or_path) -> Path:
    """An existing path as it is; otherwise a bare file name among the shipped models
    (``filter-dqfd-patience-ensemble.pt``); ModelError when neither exists."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    from ament_index_python.packages import PackageNotFoundError

    try:
        shipped = shipped_model_path(p.name) if p.name == str(p) else None
    except PackageNotFoundError:
        shipped = None
    if shipped is not None and shipped.is_file():
        return shipped
    raise ModelError(f"model file not found: {p} (neither a file nor a shipped model name)")


def file_sha256(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_blob(path: Path) -> dict:
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for truncated/corrupt files
        raise ModelError(f"model file {path} is corrupt or not a torch file: {err}") from err
    if not isinstance(blob, dict) or blob.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path} is not a herd model file (format {MODEL_FORMAT!r})")
    return blob


def _network(config: dict, weights: dict) -> QNetwork:
    net = QNetwork.from_config(config)
    net.load_state_dict(weights)
    return net


def load_model(path) -> tuple[QNetwork | QEnsemble, dict]:
    """(network in eval mode, metadata) from a model file; ModelError naming the file otherwise."""
    path = Path(path)
    blob = _read_blob(path)
    try:
        if "members" in blob:
            net = QEnsemble([_network(blob["network"], w) for w in blob["members"]])
        else:
            net = _network(blob["network"], blob["weights"])
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
        raise ModelError(f"model file {path} does not match its network config: {err}") from err
    net.eval()
    meta = {k: v for k, v in blob.items() if k not in ("weights", "members")}
    try:
        meta.update(meta_objects(blob["env"]))
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"model file {path} has unusable env settings: {err}") from err
    n_actions = meta["steering"].n_actions if meta["steering"] is not None else 8
    if int(getattr(net, "config", {}).get("n_actions", n_actions)) != n_actions:
        raise ModelError(f"model file {path}: the network has {net.config['n_actions']} outputs, its "
                         f"{meta['env']['action_space']} action space {n_actions}")
    return net, meta


def save_ensemble(path, member_paths: list) -> Path:
    """One model file averaging the Q-values of ``member_paths`` (single-network model files).

    The members must share network, observation (sheep_mode, frame_stack), actions and planner;
    ``env`` and ``train`` are taken from the first member, ``decisions`` is the members' largest.
    """
    member_paths = [Path(p) for p in member_paths]
    if not member_paths:
        raise ModelError("an ensemble needs at least one member model file")
    blobs = [_read_blob(p) for p in member_paths]
    for p, b in zip(member_paths, blobs):
        if "weights" not in b:
            raise ModelError(f"{p} is itself an ensemble; list its member files instead")
        for key in ("network", "env"):
            if b.get(key) != blobs[0].get(key):
                raise ModelError(f"{p} has another {key} than {member_paths[0]}: {b.get(key)} vs {blobs[0].get(key)}")
        try:
            _network(b["network"], b["weights"])
        except (KeyError, RuntimeError, ValueError, TypeError) as err:
            raise ModelError(f"model file {p} does not match its network config: {err}") from err
    hashes = {b.get("config_hash") for b in blobs}
    blob = {
        "format": MODEL_FORMAT,
        "network": blobs[0]["network"],
        "members": [b["weights"] for b in blobs],
        "member_files": [{"name": p.name, "sha256": file_sha256(p), "decisions": int(b.get("decisions", 0)),
                          "config_hash": b.get("config_hash")} for p, b in zip(member_paths, blobs)],
        "env": blobs[0]["env"],
        "train": blobs[0].get("train"),
        "config_hash": hashes.pop() if len(hashes) == 1 else "mixed",
        "decisions": max(int(b.get("decisions", 0)) for b in blobs),
    }
    path = Path(path)
    return _write(path, blob)
