"""Realizability: can the local-view network copy a steering-point teacher? (issue 22, arm 1)

``realizability --out out/realize --view view --train-decisions 30000 --epochs 4``

Before any RL, measure how well the Q-network (``herd_policy.network.QNetwork``, the Nature CNN,
one output per steering-point action) can copy the teacher from what it sees:

1. **collect**: the teacher (``herd_policy.expert.SnappedTargetRule``: the complex rule's steering
   target snapped to the 64 steering-point actions of ``herd_policy.steering_actions``, executed
   by the rule's tracker ``complex-steering``) drives its own episodes in evaluation conditions
   (fear fixed, no violations, the step limit) on the seeds ``--train-seed + j`` (training rows)
   and ``--heldout-seed + j`` (held-out rows), scenarios in turn, ``--envs`` at a time; every
   decision stores the trainer's view (``herd_policy.observation.Observer``: static layer, flock
   circle, sub-goal, goal, shepherd; 4-frame stack as in training) and the teacher's label. The
   label change rate per decision (consecutive decisions of an episode) is counted here.
2. **train** the network as a classifier: softmax cross-entropy on the labels, Adam, uniform
   batches, ``--epochs`` passes, one thread; after each epoch, agreement on the held-out rows:
   exact, within one neighbouring action (ring and angle each at most one step apart) and same
   angle (any ring).
3. **closed loop**: the clone acts greedily through the same tracker on ``--eval-episodes``
   seeds per scenario from ``--eval-seed`` (the evaluator's seeds: ``evaluate --seed`` gives the
   teacher's and the rule's numbers on the same episodes); success, time of successes, and the
   teacher's agreement with the clone on the clone's own states (the teacher runs alongside,
   labelling without acting, as a DAgger labeller would).

4. **DAgger** (``--dagger-rounds R``, before the closed loop): R times, the clone drives
   ``--dagger-decisions`` decisions on fresh seeds (``--dagger-seed``) while the teacher labels
   every one; the rows join the training set and the clone trains ``--dagger-epochs`` more passes
   over all of it. Reported per round: the teacher's agreement on the states the clone reached
   (before training on them) and the held-out agreement after.

Views (``--view``):

- ``view``: the trainer's default view, unchanged (4 channels).
- ``view+plan``: a fifth channel with what the teacher's target is computed from but the view
  does not show: the group the rule pushes (its sheep's circle, drawn like the view's flock
  circle: in collect mode a sub-group, not the whole flock) and the rule's milestone M1 (drawn
  1 px like the goal, at the border when outside), on a blank map (walls' outside kept). The
  rule computes both from the observation (the rule's grouping and the roadmap's
  milestones), so a deployed clone could draw them too; the default view is not changed.
- ``flock-view``: the same drawing centred on the flock centre instead of the shepherd
  (``Observer(centre="flock")``): the frame moves with the flock, as the actions' rings do, and
  the shepherd is drawn where it stands (4 channels).

``--anchor group`` rings the group the rule pushes instead of the whole flock (the teacher
``snapped-target-complex-group``); ``--angles`` / ``--radius-offsets`` change the action set
(the network has one output per action).

Also reported: how much of the label a fixed geometric reading of the view explains (the angle
opposite the view's sub-goal as seen from the flock centre), as a floor for the clone.

Outputs in ``--out``: ``summary.json`` (config, every number), ``summary.md``, ``curve.csv``
(per epoch), ``clone.pt`` (the network's ``config`` and ``state_dict``, the action set and view).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Iterator

import numpy as np

VIEWS = ("view", "view+plan", "flock-view")


def check_integers(config, names, low: int) -> None:
    """ValueError naming the first of the fields ``names`` of ``config`` that is not an integer
    (a bool is not) of at least ``low``."""
    for name in names:
        v = getattr(config, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")


@dataclass(frozen=True)
class RealizabilityConfig:
    """Every setting of one realizability measurement (decisions, episodes, seeds, px)."""

    view: str = "view"
    scenarios: tuple = ("filter-0", "filter-1")
    train_decisions: int = 30_000
    heldout_decisions: int = 5_000
    train_seed: int = 2_100_000
    heldout_seed: int = 2_200_000
    eval_seed: int = 2_000_000
    eval_episodes: int = 50
    """Closed-loop episodes per scenario (0: skip the closed loop)."""
    envs: int = 16
    """Episodes run side by side while collecting."""
    epochs: int = 4
    batch: int = 64
    lr: float = 2.5e-4
    seed: int = 0
    """torch initialisation and batch order."""
    max_steps: int | None = None
    """Step limit per episode (None: the sim config's ``episode.max_steps``)."""
    fear: float | None = None
    """Fear coefficient, fixed for every episode (None: the sim config's ``sheep.fear``)."""
    frame_skip: int | None = None
    """Decision period in simulation steps (None: the sim config's, 5)."""
    angles: int = 16
    radius_offsets: tuple = (2.5, 6.0, 12.0, 20.0)
    anchor: str = "flock"
    """The teacher's rings about ``flock`` (all sheep, the circle the view draws) or ``group``
    (the group the rule pushes; ``herd_policy.expert.SnappedTargetRule``)."""
    teacher_params: tuple = ()
    """``(name, value)`` pairs for the teacher's rule (``complex-steering``'s ComplexRuleParams),
    e.g. ``(("stop_turn", False),)``: a teacher without the memory the view does not show."""
    dagger_rounds: int = 0
    """DAgger rounds after the first clone: the clone drives, the teacher labels, the rows join
    the training set and the clone trains on."""
    dagger_decisions: int = 10_000
    """Decisions the clone drives per round."""
    dagger_seed: int = 2_300_000
    """Round r drives episodes ``dagger_seed + 100_000 (r - 1) + j``."""
    dagger_epochs: int = 2
    """Passes over the aggregated rows per round (the clone trains on, not from scratch)."""
    dagger_first_round: int = 1
    """Number of the first DAgger round (its seeds: ``dagger_seed + 100_000 (r - 1)``): a run that
    goes on from an earlier run's clone starts after that run's rounds, on seeds it never drove."""
    init_clone: str | None = None
    """A clone file (``clone.pt``, ``clone_roundN.pt``) to start from instead of training a new
    clone on the teacher's rows (they are still collected: the DAgger rounds train on them and on
    their own rows). Its view and action set must be this run's."""
    network: str = "nature"
    """The clone's trunk (``herd_policy.network.QNetwork``): ``nature`` (the paper's, 84 px) or
    ``small`` (2 x 2 averaged to 42 px, a shallow CNN: issue 22's arm 3)."""
    hidden: int | None = None
    """Width of its fully connected layer (None: 512 for ``nature``, 256 for ``small``)."""
    prior_decisions: int = 0
    """Decisions behind ``init_clone`` (its own run's, set from its file): the model card's count."""

    def __post_init__(self) -> None:
        if self.anchor not in ("flock", "group"):
            raise ValueError(f"anchor must be flock or group, got {self.anchor!r}")
        if self.view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {self.view!r}")
        if self.network not in ("nature", "small"):
            raise ValueError(f"network must be nature or small, got {self.network!r}")
        if self.hidden is not None and (not isinstance(self.hidden, int) or isinstance(self.hidden, bool)
                                        or self.hidden < 1):
            raise ValueError(f"hidden must be an integer >= 1 or None, got {self.hidden!r}")
        check_integers(self, ("train_decisions", "envs", "epochs", "batch", "dagger_decisions", "dagger_epochs",
                              "dagger_first_round"), 1)
        check_integers(self, ("heldout_decisions", "eval_episodes", "dagger_rounds"), 0)
        if not (self.lr > 0 and np.isfinite(self.lr)):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.frame_skip is not None and (not isinstance(self.frame_skip, int) or self.frame_skip < 1):
            raise ValueError(f"frame_skip must be an integer >= 1 or None, got {self.frame_skip!r}")
        self.actions()  # validates angles and offsets

    def actions(self):
        from herd_policy.steering_actions import SteeringActionParams

        return SteeringActionParams(angles=self.angles, radius_offsets=tuple(self.radius_offsets))

    @property
    def in_channels(self) -> int:
        return 5 if self.view == "view+plan" else 4

    def sim_config(self):
        from herd_sim.evaluate import build_config
        from herd_sim.params import SimConfig

        base = SimConfig()  # the one home of the defaults; fear is fixed here, never drawn
        cfg = build_config(max_steps=base.episode.max_steps if self.max_steps is None else self.max_steps,
                           fear=base.sheep.fear if self.fear is None else self.fear)
        return cfg if self.frame_skip is None else cfg.replace(episode={"frame_skip": self.frame_skip})


# -- the views --------------------------------------------------------------------------------
class Views:
    """The trainer's view of B environments, plus the ``view+plan`` channel when asked."""

    def __init__(self, view: str):
        from herd_policy.env import EnvConfig
        from herd_policy.observation import Observer

        env = EnvConfig()
        self.view = view
        self.observer = Observer(env.planner, env.sheep_mode, centre="flock" if view == "flock-view" else "shepherd")
        self.depth = env.frame_stack
        self._blank: dict[tuple, object] = {}

    def frames(self, worlds, shepherd, sheep) -> tuple[np.ndarray, np.ndarray]:
        """``(frames (B, 84, 84) uint8, sub-goals (B, 2))`` exactly as the trainer renders them."""
        seen = self.observer.observe(worlds, shepherd, sheep)
        return seen.frames, seen.subgoal

    def plan_frame(self, world, shepherd, group_sheep, milestone) -> np.ndarray:
        """The ``view+plan`` channel: the pushed group's circle and the milestone on a blank map."""
        from herd_policy.render import StaticLayer, render

        layer = self.observer.layer(world)
        key = (layer.height_cells, layer.width_cells)
        blank = self._blank.get(key)
        if blank is None:
            blank = self._blank[key] = StaticLayer.from_occupancy(np.zeros(key, dtype=np.uint8))
        return render(blank, shepherd, group_sheep, milestone)


# -- rollouts ---------------------------------------------------------------------------------
@dataclass
class Rollout:
    """What a run of episodes produced (one row per decision where recorded)."""

    frames: np.ndarray  # (T, 84, 84) uint8, the view of each decision
    extra: np.ndarray | None  # (T, 84, 84) uint8, the view+plan channel
    stack: np.ndarray  # (T, depth) int64: rows of ``frames`` forming each decision's stack, oldest first
    label: np.ndarray  # (T,) teacher label
    action: np.ndarray  # (T,) action taken (= label for the teacher)
    episode: np.ndarray  # (T,) episode number in this rollout
    view_angle: np.ndarray  # (T,) angle index opposite the view's sub-goal, seen from the flock centre
    results: list = field(default_factory=list)  # finished episodes: dicts
    decisions: int = 0

    def joined(self, other: "Rollout") -> "Rollout":
        """This rollout's rows followed by ``other``'s (its stacks re-indexed, its episodes
        numbered after this one's)."""
        base = len(self.frames)
        first = int(self.episode.max()) + 1 if len(self.episode) else 0
        extra = None if self.extra is None else np.concatenate([self.extra, other.extra])
        return Rollout(frames=np.concatenate([self.frames, other.frames]), extra=extra,
                       stack=np.concatenate([self.stack, other.stack + base]),
                       label=np.concatenate([self.label, other.label]),
                       action=np.concatenate([self.action, other.action]),
                       episode=np.concatenate([self.episode, other.episode + first]),
                       view_angle=np.concatenate([self.view_angle, other.view_angle]),
                       results=self.results + other.results, decisions=self.decisions + other.decisions)

    def inputs(self, rows: np.ndarray) -> np.ndarray:
        """Network inputs ``(len(rows), C, 84, 84)`` uint8 of decisions ``rows``."""
        x = self.frames[self.stack[rows]]
        if self.extra is not None:
            x = np.concatenate([x, self.extra[rows][:, None]], axis=1)
        return x


def episode_stream(scenarios, seed: int, cfg) -> Iterator:
    """Episodes ``seed + j`` of each scenario in turn (j = 0, 1, ...)."""
    from herd_sim.episode import make_episode

    j = 0
    while True:
        for kind in scenarios:
            yield make_episode(kind, seed + j, cfg)
        j += 1


def run(episodes, cfg, rc: RealizabilityConfig, n_envs: int, net=None, decisions: int | None = None,
        record: bool = True, log=print) -> Rollout:
    """Run episodes from the iterable ``episodes`` (``n_envs`` at a time, refilled as they end)
    with the teacher acting (``net`` None) or the clone acting greedily (the teacher labelling);
    stop after ``decisions`` decisions (None: when the episodes run out)."""
    import torch

    from herd_policy.expert import SnappedTargetRule
    from herd_policy.steering_actions import nearest_action
    from herd_sim.control import observe
    from herd_sim.episode import HerdSim, flock_centre

    actions = rc.actions()
    views = Views(rc.view)
    source = iter(episodes)
    first = [spec for _, spec in zip(range(n_envs), source)]
    sim = HerdSim(first, cfg)
    b = len(first)
    teachers = [SnappedTargetRule(actions=actions, anchor=rc.anchor, **dict(rc.teacher_params)) for _ in range(b)]
    for t, spec in zip(teachers, first):
        t.reset(spec.scene.world, cfg, spec.seed)
    uid = list(range(b))
    next_uid = b
    fresh = np.ones(b, dtype=bool)
    depth = views.depth
    history = np.zeros((b, depth), dtype=np.int64)  # recorded rows of each slot's stack
    live_stack = np.zeros((b, rc.in_channels, 84, 84), dtype=np.uint8)  # the clone's input
    rec = {k: [] for k in ("frames", "extra", "stack", "label", "action", "episode", "view_angle")}
    results: list[dict] = []
    total = 0
    t0, next_log = time.perf_counter(), 5_000
    exhausted = False
    force = np.zeros((b, 2))
    while True:
        running = np.flatnonzero(~sim.done)
        if running.size == 0 or (decisions is not None and total >= decisions):
            break
        worlds = [sim.episodes[i].scene.world for i in running]
        s = sim.state
        obs = [observe(sim, int(i)) for i in running]
        frames, subgoal = views.frames(worlds, s.shepherd_pos[running], s.sheep_pos[running])
        labels = np.array([teachers[i].rule_action(o) for i, o in zip(running, obs)], dtype=np.int64)
        extra = None
        if rc.view == "view+plan":
            extra = np.stack([views.plan_frame(w, s.shepherd_pos[i], s.sheep_pos[i][teachers[i].rule.group.members],
                                               teachers[i].rule.milestone) for w, i in zip(worlds, running)])
        # the stacks: a fresh episode repeats its first frame (FrameStack.reset)
        for k, i in enumerate(running):
            if fresh[i]:
                live_stack[i, :depth] = frames[k]
            else:
                live_stack[i, :depth - 1] = live_stack[i, 1:depth].copy()
                live_stack[i, depth - 1] = frames[k]
            if extra is not None:
                live_stack[i, depth] = extra[k]
        if net is None:
            chosen = labels
        else:
            with torch.inference_mode():
                chosen = net(torch.from_numpy(live_stack[running])).argmax(dim=1).numpy().astype(np.int64)
        for k, i in enumerate(running):
            force[i] = teachers[i].track(obs[k], int(chosen[k]))
        if record:
            centre = flock_centre(s.sheep_pos[running])
            behind = centre - (subgoal - centre)  # the point opposite the sub-goal
            view_angle = nearest_action(behind, s.sheep_pos[running], actions) % actions.angles
            base = total
            for k, i in enumerate(running):
                row = base + k
                history[i] = row if fresh[i] else np.append(history[i, 1:], row)
                rec["stack"].append(history[i].copy())
            rec["frames"].append(frames)
            if extra is not None:
                rec["extra"].append(extra)
            rec["label"].append(labels)
            rec["action"].append(chosen)
            rec["episode"].append(np.array([uid[i] for i in running]))
            rec["view_angle"].append(view_angle)
        fresh[running] = False
        total += running.size
        sim.step(force)
        for i in running:
            if not sim.done[i]:
                continue
            r = sim.result(int(i))
            t = teachers[i]
            results.append(dict(episode=uid[i], scenario=r.scenario, seed=r.seed, status=r.status, steps=r.steps,
                                decisions=t.decisions, label_changes=t.label_changes))
            if not exhausted and (decisions is None or total < decisions):
                spec = next(source, None)
                if spec is None:
                    exhausted = True
                    continue
                sim.replace(int(i), spec)
                t.reset(spec.scene.world, cfg, spec.seed)
                uid[i], next_uid = next_uid, next_uid + 1
                fresh[i] = True
                force[i] = 0.0
        if total >= next_log:
            log(f"  {total:,} decisions, {len(results)} episodes done, {time.perf_counter() - t0:.0f} s")
            next_log += 5_000
    cat = lambda k, dtype: np.concatenate(rec[k]).astype(dtype) if rec[k] else np.zeros((0,), dtype)  # noqa: E731
    return Rollout(
        frames=np.concatenate(rec["frames"]) if rec["frames"] else np.zeros((0, 84, 84), np.uint8),
        extra=np.concatenate(rec["extra"]) if rec["extra"] else None,
        stack=np.stack(rec["stack"]) if rec["stack"] else np.zeros((0, depth), np.int64),
        label=cat("label", np.int64), action=cat("action", np.int64), episode=cat("episode", np.int64),
        view_angle=cat("view_angle", np.int64), results=results, decisions=total)


# -- measures ---------------------------------------------------------------------------------
def label_changes(r: Rollout, rc: RealizabilityConfig) -> dict:
    """Share of consecutive decisions (same episode) whose label changes: at all, beyond one
    neighbouring action, in angle by more than one step, and to the opposite half (>= 90 deg)."""
    from herd_policy.steering_actions import grid_distance

    order = np.lexsort((np.arange(len(r.label)), r.episode))
    lab, ep = r.label[order], r.episode[order]
    same = ep[1:] == ep[:-1]
    a, b = lab[1:][same], lab[:-1][same]
    if a.size == 0:
        return dict(pairs=0)
    dr, dk = grid_distance(a, b, rc.actions())
    quarter = rc.angles / 4.0
    return dict(pairs=int(a.size), changed=float(np.mean(a != b)), beyond_neighbour=float(np.mean((dr > 1) | (dk > 1))),
                angle_changed=float(np.mean(dk > 0)), angle_beyond_one=float(np.mean(dk > 1)),
                ring_changed=float(np.mean(dr > 0)), opposite_half=float(np.mean(dk >= quarter)))


def agreement(pred: np.ndarray, label: np.ndarray, rc: RealizabilityConfig) -> dict:
    """Exact, within-one-neighbour and same-angle agreement of ``pred`` with ``label`` (both (T,))."""
    from herd_policy.steering_actions import grid_distance

    if len(label) == 0:
        return dict(rows=0)
    dr, dk = grid_distance(pred, label, rc.actions())
    return dict(rows=int(len(label)), exact=float(np.mean(pred == label)),
                neighbour=float(np.mean((dr <= 1) & (dk <= 1))), same_angle=float(np.mean(dk == 0)),
                angle_within_one=float(np.mean(dk <= 1)))


def outcome(results: list[dict], scenarios) -> dict:
    out = {}
    for sc in scenarios:
        sel = [r for r in results if r["scenario"] == sc]
        succ = [r["steps"] for r in sel if r["status"] == "success"]
        out[sc] = dict(episodes=len(sel), success=len(succ) / max(len(sel), 1),
                       time_success=float(np.mean(succ)) if succ else None)
    return out


def predict(net, data: Rollout, rows: np.ndarray, batch: int = 256) -> np.ndarray:
    import torch

    out = []
    with torch.inference_mode():
        for k in range(0, len(rows), batch):
            out.append(net(torch.from_numpy(data.inputs(rows[k:k + batch]))).argmax(dim=1).numpy())
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def train_clone(train: Rollout, heldout: Rollout, rc: RealizabilityConfig, log=print, net=None,
                epochs: int | None = None, round_: int = 0):
    """The network trained on ``train``'s labels (``net`` given: trained on from its weights,
    for ``epochs`` passes); returns (net, curve rows)."""
    import torch
    from torch.nn import functional as F

    from herd_policy.network import QNetwork

    torch.manual_seed(rc.seed + round_)
    rng = np.random.default_rng(rc.seed + round_)
    if net is None:
        net = QNetwork(n_actions=rc.actions().n_actions, in_channels=rc.in_channels, trunk=rc.network,
                       hidden=rc.hidden or (512 if rc.network == "nature" else 256))
    opt = torch.optim.Adam(net.parameters(), lr=rc.lr)
    epochs = rc.epochs if epochs is None else epochs
    n = len(train.label)
    probe = rng.choice(n, size=min(n, 5_000), replace=False)
    held = np.arange(len(heldout.label))
    curve = []
    t0 = time.perf_counter()
    for epoch in range(1, epochs + 1):
        net.train()
        perm = rng.permutation(n)
        losses = []
        for k in range(0, n, rc.batch):
            rows = perm[k:k + rc.batch]
            logits = net(torch.from_numpy(train.inputs(rows)))
            loss = F.cross_entropy(logits, torch.from_numpy(train.label[rows]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        net.eval()
        row = dict(round=round_, rows=n, epoch=epoch, updates=epoch * int(np.ceil(n / rc.batch)),
                   loss=float(np.mean(losses)),
                   wall_s=time.perf_counter() - t0,
                   **{f"train_{k}": v for k, v in agreement(predict(net, train, probe), train.label[probe], rc).items()
                      if k != "rows"},
                   **{f"heldout_{k}": v for k, v in agreement(predict(net, heldout, held), heldout.label, rc).items()
                      if k != "rows"})
        curve.append(row)
        log(f"  round {round_} epoch {epoch}: loss {row['loss']:.3f}, train exact {row.get('train_exact', 0):.3f}, held-out exact "
            f"{row.get('heldout_exact', float('nan')):.3f} / neighbour {row.get('heldout_neighbour', float('nan')):.3f}, "
            f"{row['wall_s']:.0f} s")
    return net, curve


def load_clone(path, rc: RealizabilityConfig):
    """(network, its run's settings) of a clone file, checked against ``rc``'s view and action set."""
    import torch

    from herd_policy.network import QNetwork

    try:
        blob = torch.load(Path(path), map_location="cpu", weights_only=False)
        net = QNetwork.from_config(blob["network"])
        net.load_state_dict(blob["state_dict"])
        theirs = blob["realizability"]
    except Exception as err:  # a missing, truncated or foreign file
        raise ValueError(f"{path} is not a readable clone file: {err}") from err
    mine = asdict(rc)
    for key in ("view", "angles", "radius_offsets", "anchor"):
        if tuple(np.atleast_1d(theirs.get(key))) != tuple(np.atleast_1d(mine[key])):
            raise ValueError(f"{path}: its {key} is {theirs.get(key)!r}, this run's {mine[key]!r}")
    if net.trunk != rc.network:
        raise ValueError(f"{path}: its network trunk is {net.trunk!r}, this run's {rc.network!r}")
    if net.config.get("in_channels") != rc.in_channels or net.config.get("n_actions") != rc.actions().n_actions:
        raise ValueError(f"{path}: its network takes {net.config.get('in_channels')} channels and has "
                         f"{net.config.get('n_actions')} actions; this run's: {rc.in_channels} and {rc.actions().n_actions}")
    net.eval()
    return net, theirs


def clone_decisions(rc: dict) -> int:
    """Decisions behind a clone of run ``rc`` (a clone file's ``realizability``): its teacher rows,
    its DAgger rounds' and those of the clone it started from."""
    return (0 if rc.get("init_clone") else int(rc["train_decisions"])) + \
        int(rc.get("dagger_rounds", 0)) * int(rc.get("dagger_decisions", 0)) + int(rc.get("prior_decisions", 0))


def save_clone(net, rc: RealizabilityConfig, path: Path) -> None:
    """The clone's network, view and action set (``torch.load``-able; written atomically)."""
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"network": net.config, "state_dict": net.state_dict(), "view": rc.view,
                "actions": asdict(rc.actions()), "realizability": asdict(rc)}, tmp)
    tmp.replace(path)


def export_model(clone_path, model_path) -> Path:
    """A herd model file (``herd_policy.model``) of a clone: its network, with the steering-point
    actions and the view it was trained on, so that the DQN controller, ``evaluate`` and the
    policy node run it and ``train --init-model`` fine-tunes it. Only clones of the product's
    views (``view``, ``flock-view``) with rings about the whole flock can be exported."""
    import hashlib

    import torch

    from herd_policy.env import EnvConfig
    from herd_policy.model import save_model
    from herd_policy.network import QNetwork
    from herd_policy.steering_actions import SteeringActionParams

    clone_path = Path(clone_path)
    try:
        blob = torch.load(clone_path, map_location="cpu", weights_only=False)
        rc = dict(blob["realizability"])
        net = QNetwork.from_config(blob["network"])
        net.load_state_dict(blob["state_dict"])
    except Exception as err:  # a missing, truncated or foreign file
        raise ValueError(f"{clone_path} is not a readable clone file: {err}") from err
    from herd_policy.steering_executor import check_plan_only

    check_plan_only(dict(rc.get("teacher_params") or ()), f"{clone_path}: teacher parameters")
    if rc["view"] not in ("view", "flock-view") or rc.get("anchor", "flock") != "flock":
        raise ValueError(f"{clone_path}: a clone of view {rc['view']!r} with anchor {rc.get('anchor')!r} has no "
                         "model form (the product has the views 'view' and 'flock-view', rings about the flock)")
    env = EnvConfig(scenarios=tuple(rc["scenarios"]), action_space="steering",
                    steering=SteeringActionParams(angles=int(rc["angles"]),
                                                  radius_offsets=tuple(float(o) for o in rc["radius_offsets"])),
                    view_centre="flock" if rc["view"] == "flock-view" else "shepherd")
    digest = hashlib.sha256(clone_path.read_bytes()).hexdigest()[:16]
    decisions = clone_decisions(rc)
    return save_model(model_path, net, env, {"realizability": rc, "clone_file": clone_path.name,
                                             "clone_sha256_16": digest}, digest, decisions)


def measure(rc: RealizabilityConfig, out: Path | None = None, log=print) -> dict:
    """Collect, train, evaluate (module docstring); writes the outputs when ``out`` is given."""
    import torch

    cfg = rc.sim_config()
    t0 = time.perf_counter()
    log(f"collect: {rc.train_decisions:,} training decisions of the teacher (seeds {rc.train_seed}..)")
    train = run(episode_stream(rc.scenarios, rc.train_seed, cfg), cfg, rc, rc.envs, decisions=rc.train_decisions,
                log=log)
    log(f"collect: {rc.heldout_decisions:,} held-out decisions (seeds {rc.heldout_seed}..)")
    heldout = run(episode_stream(rc.scenarios, rc.heldout_seed, cfg), cfg, rc, rc.envs,
                  decisions=rc.heldout_decisions, log=log) if rc.heldout_decisions else \
        replace(train, frames=train.frames[:0], stack=train.stack[:0], label=train.label[:0], results=[])
    t_collect = time.perf_counter() - t0
    both = Rollout(frames=np.zeros((0, 84, 84), np.uint8), extra=None, stack=np.zeros((0, 4), np.int64),
                   label=np.concatenate([train.label, heldout.label]),
                   action=np.concatenate([train.action, heldout.action]),
                   episode=np.concatenate([train.episode, heldout.episode + 10**9]),
                   view_angle=np.concatenate([train.view_angle, heldout.view_angle]))
    counts = np.bincount(train.label, minlength=rc.actions().n_actions).astype(np.float64)
    share = counts / max(counts.sum(), 1.0)
    rings = np.bincount(train.label // rc.angles, minlength=len(rc.radius_offsets)) / max(len(train.label), 1)
    summary: dict = dict(
        config=asdict(rc), frame_skip=cfg.episode.frame_skip,
        teacher=dict(label_changes=label_changes(both, rc),
                     train_episodes=outcome(train.results, rc.scenarios),
                     heldout_episodes=outcome(heldout.results, rc.scenarios),
                     label_entropy_bits=float(-np.sum(share[share > 0] * np.log2(share[share > 0]))),
                     majority_label=float(share.max()),
                     ring_share=[round(float(r), 4) for r in rings],
                     view_geometry_angle=agreement(heldout.view_angle, heldout.label % rc.angles, rc)),
        collect_s=t_collect)
    log(f"teacher label changes: {summary['teacher']['label_changes']}")
    if rc.init_clone:
        (net, _), curve = load_clone(rc.init_clone, rc), []
        log(f"start: the clone {rc.init_clone} (no training on the {len(train.label):,} teacher rows before "
            f"the DAgger rounds)")
    else:
        log(f"train: {len(train.label):,} rows, {rc.epochs} epochs of batch {rc.batch}, lr {rc.lr}")
        net, curve = train_clone(train, heldout, rc, log)
    rounds = []
    for r in range(rc.dagger_first_round, rc.dagger_first_round + rc.dagger_rounds):
        seed = rc.dagger_seed + 100_000 * (r - 1)
        log(f"dagger round {r}: the clone drives {rc.dagger_decisions:,} decisions (seeds {seed}..), the teacher labels")
        t1 = time.perf_counter()
        new = run(episode_stream(rc.scenarios, seed, cfg), cfg, rc, rc.envs, net=net, decisions=rc.dagger_decisions,
                  log=log)
        rounds.append(dict(round=r, seed=seed, decisions=new.decisions, collect_s=time.perf_counter() - t1,
                           on_policy_agreement=agreement(new.action, new.label, rc),
                           finished_episodes=outcome(new.results, rc.scenarios)))
        log(f"  on the clone's states: {rounds[-1]['on_policy_agreement']}")
        train = train.joined(new)
        del new
        net, more = train_clone(train, heldout, rc, log, net=net, epochs=rc.dagger_epochs, round_=r)
        curve += more
        rounds[-1]["heldout"] = more[-1] if more else {}
        if out is not None:  # each round's clone, so a long run that is cut off keeps its rounds
            save_clone(net, rc, out / f"clone_round{r}.pt")
    summary["dagger"] = rounds
    summary["curve"] = curve
    summary["heldout"] = curve[-1] if curve else {}
    summary["train_s"] = float(sum(row["wall_s"] for row in curve if row["epoch"] == max(
        c["epoch"] for c in curve if c["round"] == row["round"])))
    del train  # the frames: hundreds of MB at the default size
    if rc.eval_episodes:
        from herd_sim.episode import make_episode

        specs = [make_episode(sc, rc.eval_seed + i, cfg) for sc in rc.scenarios for i in range(rc.eval_episodes)]
        log(f"closed loop: the clone on {rc.eval_episodes} seeds per scenario from {rc.eval_seed}")
        t1 = time.perf_counter()
        loop = run(specs, cfg, rc, len(specs), net=net, record=True, log=log)
        summary["closed_loop"] = dict(outcome(loop.results, rc.scenarios),
                                      on_policy_agreement=agreement(loop.action, loop.label, rc),
                                      clone_label_changes=label_changes(replace(loop, label=loop.action), rc),
                                      episodes=[{k: r[k] for k in ("scenario", "seed", "status", "steps")}
                                                for r in sorted(loop.results, key=lambda r: (r["scenario"], r["seed"]))],
                                      wall_s=time.perf_counter() - t1)
        log(f"closed loop: {summary['closed_loop'][rc.scenarios[0]]} ... "
            f"on-policy agreement {summary['closed_loop']['on_policy_agreement']}")
    if out is not None:
        save_clone(net, rc, out / "clone.pt")
        from herd_policy.steering_executor import PLAN_ONLY_PREFIX

        if rc.view in ("view", "flock-view") and rc.anchor == "flock" and all(
                str(k).startswith(PLAN_ONLY_PREFIX) for k, _ in rc.teacher_params):
            export_model(out / "clone.pt", out / "model.pt")  # the clone as the product would run it
        (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        if curve:
            with open(out / "curve.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(curve[0]))
                w.writeheader()
                w.writerows(curve)
        (out / "summary.md").write_text(format_summary(summary))
    return summary


def format_summary(s: dict) -> str:
    rc = s["config"]
    lines = [f"# realizability: view `{rc['view']}`, {rc['train_decisions']:,} training decisions, {rc['epochs']} epochs",
             "", "| measure | value |", "|---|---|"]
    lc = s["teacher"]["label_changes"]
    for k in ("changed", "beyond_neighbour", "angle_beyond_one", "opposite_half"):
        if k in lc:
            lines.append(f"| teacher label change rate: {k} | {lc[k]:.3f} |")
    for sc, o in s["teacher"]["train_episodes"].items():
        lines.append(f"| teacher success while collecting, {sc} | {o['success']:.3f} ({o['episodes']} episodes) |")
    h = s.get("heldout", {})
    for k in ("exact", "neighbour", "same_angle"):
        if f"heldout_{k}" in h:
            lines.append(f"| held-out agreement: {k} | {h[f'heldout_{k}']:.3f} |")
    g = s["teacher"].get("view_geometry_angle") or {}
    if "same_angle" in g:
        lines.append(f"| angle opposite the view's sub-goal = teacher's angle | {g['same_angle']:.3f} |")
    for d in s.get("dagger", []):
        a, h = d["on_policy_agreement"], d.get("heldout", {})
        lines.append(f"| dagger round {d['round']}: teacher agreement on the clone's states before it, exact / neighbour; "
                     f"then held-out exact | {a.get('exact', float('nan')):.3f} / {a.get('neighbour', float('nan')):.3f}; "
                     f"{h.get('heldout_exact', float('nan')):.3f} |")
    cl = s.get("closed_loop")
    if cl:
        for sc in rc["scenarios"]:
            o = cl[sc]
            t = "-" if o["time_success"] is None else f"{o['time_success']:.0f}"
            lines.append(f"| clone closed-loop success, {sc} | {o['success']:.3f} of {o['episodes']} (time {t}) |")
        a = cl["on_policy_agreement"]
        if "exact" in a:
            lines.append(f"| teacher agreement on the clone's states: exact / neighbour | {a['exact']:.3f} / {a['neighbour']:.3f} |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    d = RealizabilityConfig()
    p = argparse.ArgumentParser(prog="realizability", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=None, help="folder for summary.json/md, curve.csv, clone.pt")
    p.add_argument("--view", default=d.view, choices=VIEWS)
    p.add_argument("--scenario", default=",".join(d.scenarios), help="scenario kinds, comma separated")
    for name in ("train_decisions", "heldout_decisions", "train_seed", "heldout_seed", "eval_seed", "eval_episodes",
                 "envs", "epochs", "batch", "seed", "angles", "dagger_rounds", "dagger_decisions",
                 "dagger_seed", "dagger_epochs", "dagger_first_round"):
        p.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--network", default=d.network, choices=("nature", "small"), help="the clone's trunk")
    p.add_argument("--hidden", type=int, default=None, help="FC width (default: 512 nature, 256 small)")
    p.add_argument("--max-steps", type=int, default=None, help="step limit (default: the sim config's)")
    p.add_argument("--fear", type=float, default=None, help="fear, fixed (default: the sim config's sheep.fear)")
    p.add_argument("--frame-skip", type=int, default=None, help="decision period in steps (default: the sim config's)")
    p.add_argument("--radius-offsets", default=",".join(str(o) for o in d.radius_offsets),
                   help="px beyond the flock radius, comma separated")
    p.add_argument("--anchor", default=d.anchor, choices=("flock", "group"),
                   help="the teacher's rings about the whole flock or the group the rule pushes")
    p.add_argument("--teacher-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the teacher's rule (YAML value), e.g. stop_turn=false; repeatable")
    p.add_argument("--init-clone", default=None, metavar="CLONE",
                   help="start from this clone file (an earlier run's clone.pt / clone_roundN.pt) instead of "
                        "training one on the teacher's rows; with --dagger-first-round after that run's rounds")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--export", nargs=2, metavar=("CLONE", "MODEL"), default=None,
                   help="write the herd model file MODEL of clone file CLONE (clone.pt, clone_roundN.pt) and stop")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    torch.set_num_threads(max(1, args.threads))
    if args.export:
        try:
            print(f"wrote {export_model(*args.export)}")
        except ValueError as err:
            print(f"realizability: error: {err}", file=sys.stderr)
            return 2
        return 0
    try:
        import yaml

        teacher_params = []
        for item in args.teacher_param:
            name, sep, value = item.partition("=")
            if not sep or not name.strip():
                raise ValueError(f"--teacher-param takes NAME=VALUE, got {item!r}")
            teacher_params.append((name.strip(), yaml.safe_load(value)))
        rc = RealizabilityConfig(
            view=args.view, scenarios=tuple(s.strip() for s in args.scenario.split(",") if s.strip()),
            train_decisions=args.train_decisions, heldout_decisions=args.heldout_decisions,
            train_seed=args.train_seed, heldout_seed=args.heldout_seed, eval_seed=args.eval_seed,
            eval_episodes=args.eval_episodes, envs=args.envs, epochs=args.epochs, batch=args.batch, lr=args.lr,
            seed=args.seed, max_steps=args.max_steps, fear=args.fear, frame_skip=args.frame_skip, angles=args.angles,
            radius_offsets=tuple(float(o) for o in args.radius_offsets.split(",") if o.strip()), anchor=args.anchor,
            dagger_rounds=args.dagger_rounds, dagger_decisions=args.dagger_decisions, dagger_seed=args.dagger_seed,
            dagger_epochs=args.dagger_epochs, teacher_params=tuple(teacher_params),
            dagger_first_round=args.dagger_first_round, network=args.network, hidden=args.hidden)
        if args.init_clone:
            _, prior = load_clone(args.init_clone, rc)  # refuses a clone of another view or action set
            rc = replace(rc, init_clone=str(args.init_clone), prior_decisions=clone_decisions(prior))
        from herd_sim.controllers import make_controller

        make_controller("complex-steering", **dict(rc.teacher_params))  # refuses an unknown or bad parameter
        from herd_sim.scenarios import SCENARIOS

        for sc in rc.scenarios:
            if sc not in SCENARIOS:
                raise ValueError(f"unknown scenario {sc!r}; choose from {', '.join(SCENARIOS)}")
    except ValueError as err:
        print(f"realizability: error: {err}", file=sys.stderr)
        return 2
    summary = measure(rc, Path(args.out) if args.out else None, log=lambda m: print(m, flush=True))
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
