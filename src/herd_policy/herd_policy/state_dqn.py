"""RL beyond the teacher: double DQN on the compact state with the clone as a fixed prior (issue 22, arm 4).

``state_dqn --out runs/state_dqn`` (the defaults are the shipped model's regime; see
``src/herd_policy/models/state-dqn-filter.md`` for the exact chain that made it)

Fine-tuning a clone with value-based RL usually first unlearns it: a fresh Q head's argmax is
noise, and the policy falls before the values are learnt (measured here with the CNN in
``docs/results/steering_dqn.md``: 0.875 -> 0.69 within 50,000 decisions). This learner never
replaces the clone; it learns a correction on top of it. The decision is

    a = argmax_a  Q(s, a) + tau * log pi0(a | s)

where ``pi0`` is a frozen clone (``state_realizability``'s MLP, by default the shipped
``state-mlp`` clone) and Q a dueling MLP on the same 91-number state whose value and advantage
layers start at zero: at decision 0 the policy *is* the clone, greedy action for greedy action.
The whole sum is the action value that the double-DQN targets bootstrap (n-step returns), so Q
only has to learn where the clone's preference is worth overriding, and ``tau`` (nats per unit
of return) says how much evidence that takes. Exploration draws a ``explore`` share of the
decisions from the clone's softmax (plausible alternatives), not uniformly.

Reward per decision (evaluation conditions: violations off, 5,000 steps): ``-time_cost`` plus
the drop of the sheep's mean geodesic distance to the goal over the decision, in units of
``progress_scale`` px (a potential, so it ranks policies as success-and-time does), plus
``goal_bonus`` on success. A timeout is a truncation (bootstrapped), success the only terminal.

Training episodes are fresh validation seeds from ``--train-seed``; every ``--eval-every``
decisions the greedy policy runs ``--eval-episodes`` seeds per scenario from ``--eval-seed``
(``state_realizability``'s closed loop, same tracker). Outputs in ``--out``: ``curve.csv`` (one
row per evaluation), ``summary.json``, ``checkpoint.pt`` (nets, optimiser, replay, counters:
``--resume`` continues from it) and ``policy.pt`` (Q, the prior and tau in one file: what the
``state-dqn`` controller, ``herd_policy.state_policy.StateDQNController``, loads).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from herd_policy.realizability import check_integers, episode_stream, outcome
from herd_policy.state_view import StateViewParams, state_dim, state_vector


@dataclass(frozen=True)
class StateDQNConfig:
    """Every setting of one training run (decisions, seeds, learner, reward). The defaults are the
    regime of the shipped ``state-dqn-filter.pt`` (session 22: tau 0.3, 10-step targets, a target
    copy every 250 updates, 800,000 decisions; docs/results/state_dqn.md)."""

    prior: str = "state-mlp-milestone-r12.pt"
    """The clone file (a bare name: a shipped model; ``herd_policy.model.resolve_model_path``)."""
    scenarios: tuple = ("filter-0", "filter-1")
    decisions: int = 800_000
    envs: int = 16
    train_seed: int = 5_000_000
    eval_seed: int = 2_000_000
    eval_episodes: int = 50
    eval_every: int = 50_000
    gamma: float = 0.99
    n_step: int = 10
    tau: float = 0.3
    """Weight of the prior's log-probabilities in the decision (nats per unit of return)."""
    lr: float = 1e-4
    batch: int = 128
    replay: int = 200_000
    learn_start: int = 5_000
    update_every: int = 2
    """Decisions per gradient update."""
    target_every: int = 250
    """Updates between target-network copies."""
    warmup: int = 50_000
    """Decisions during which the clone alone acts and the targets follow its greedy action:
    Q learns the clone's values before its argmax may override the clone."""
    explore: float = 0.05
    """Share of training decisions drawn from the prior's softmax instead of the greedy sum."""
    time_cost: float = 0.1
    progress_scale: float = 10.0
    goal_bonus: float = 10.0
    hidden: int = 256
    seed: int = 0
    max_steps: int | None = None

    def __post_init__(self) -> None:
        check_integers(self, ("decisions", "envs", "eval_episodes", "eval_every", "n_step", "batch", "replay",
                              "update_every", "target_every", "hidden"), 1)
        check_integers(self, ("learn_start", "warmup"), 0)
        for name in ("tau", "time_cost", "goal_bonus"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        for name in ("lr", "progress_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (0.0 < self.gamma <= 1.0):
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        if not (0.0 <= self.explore <= 1.0):
            raise ValueError(f"explore must be in [0, 1], got {self.explore!r}")
        if self.batch > self.replay:
            raise ValueError(f"batch ({self.batch}) must not exceed replay ({self.replay})")

    def realizability(self, frame: str = "milestone"):
        """The measurement config whose episodes, tracker and closed loop this run shares: the
        scenes, environments, step limit and evaluation seeds (the prior's ``frame``)."""
        from herd_policy.state_realizability import StateRealizabilityConfig

        return StateRealizabilityConfig(frame=frame, scenarios=tuple(self.scenarios), envs=self.envs,
                                        max_steps=self.max_steps, eval_seed=self.eval_seed,
                                        eval_episodes=self.eval_episodes)


def q_network(dim: int, n_actions: int, hidden: int):
    """The dueling MLP ``dim -> hidden -> hidden -> (V, A)``; V and A start at exactly zero."""
    import torch
    import torch.nn as nn

    class DuelingQ(nn.Module):
        def __init__(self):
            super().__init__()
            self.trunk = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
            self.value = nn.Linear(hidden, 1)
            self.advantage = nn.Linear(hidden, n_actions)
            for layer in (self.value, self.advantage):
                nn.init.zeros_(layer.weight)
                nn.init.zeros_(layer.bias)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            z = self.trunk(x)
            a = self.advantage(z)
            return self.value(z) + a - a.mean(dim=1, keepdim=True)

    return DuelingQ()


class PriorGreedy:
    """The decision rule ``argmax Q + tau log pi0`` as a callable on state batches (a torch
    module's interface: ``policy(x)`` returns the scores whose argmax is the action)."""

    def __init__(self, q, prior, tau: float):
        self.q, self.prior, self.tau = q, prior, float(tau)

    def log_prior(self, x):
        from torch.nn import functional as F

        return F.log_softmax(self.prior(x), dim=1)

    def __call__(self, x):
        return self.q(x) + self.tau * self.log_prior(x)


def config_sha256(sc: StateDQNConfig) -> str:
    """sha256 of the config as sorted-key JSON (the model card's config hash)."""
    return hashlib.sha256(json.dumps(asdict(sc), sort_keys=True).encode()).hexdigest()


def file_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class Replay:
    """Uniform n-step replay of compact states: (x, log pi0(x), a, R, x', log pi0(x'), discount)
    rows in a ring buffer (the prior's log-probabilities are kept so an update runs no prior)."""

    FIELDS = ("x", "lp", "a", "ret", "xn", "lpn", "disc")

    def __init__(self, capacity: int, dim: int, n_actions: int):
        self.capacity, self.size, self.next = int(capacity), 0, 0
        self.x = np.zeros((capacity, dim), np.float32)
        self.xn = np.zeros((capacity, dim), np.float32)
        self.lp = np.zeros((capacity, n_actions), np.float32)
        self.lpn = np.zeros((capacity, n_actions), np.float32)
        self.a = np.zeros(capacity, np.int64)
        self.ret = np.zeros(capacity, np.float32)
        self.disc = np.zeros(capacity, np.float32)

    def add(self, x, lp, a: int, ret: float, xn, lpn, disc: float) -> None:
        k = self.next
        self.x[k], self.lp[k], self.a[k], self.ret[k], self.disc[k] = x, lp, a, ret, disc
        self.xn[k] = 0.0 if xn is None else xn
        self.lpn[k] = 0.0 if lpn is None else lpn
        self.next = (k + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, n: int):
        rows = rng.integers(0, self.size, n)
        return tuple(getattr(self, name)[rows] for name in self.FIELDS)

    def state(self) -> dict:
        s = self.size
        return dict(size=s, next=self.next, **{name: getattr(self, name)[:s].copy() for name in self.FIELDS})

    def load(self, d: dict) -> None:
        s = int(d["size"])
        if s > self.capacity:
            raise ValueError(f"checkpoint replay holds {s} rows, capacity is {self.capacity}")
        for name in self.FIELDS:
            getattr(self, name)[:s] = np.asarray(d[name])
        self.size, self.next = s, int(d["next"]) % self.capacity


class NStep:
    """Per-environment n-step return assembly. ``push`` one decision's (x, log pi0(x), a, r);
    ``ready(x', lp')`` gives the rows whose n-th next state is ``x'``; ``flush(x', lp', terminal)``
    the rest at an episode's end (``x'`` None when terminal). Rows are Replay.add's arguments."""

    def __init__(self, n: int, gamma: float):
        self.n, self.gamma = int(n), float(gamma)
        self.pending: list[tuple] = []

    def push(self, x, lp, a: int, r: float) -> None:
        self.pending.append((x, lp, int(a), float(r)))

    def _return(self, k: int) -> float:
        return sum(self.gamma ** j * self.pending[j][3] for j in range(k))

    def ready(self, xn, lpn):
        rows = []
        while len(self.pending) >= self.n:
            ret = self._return(self.n)
            x, lp, a, _ = self.pending.pop(0)
            rows.append((x, lp, a, ret, xn, lpn, self.gamma ** self.n))
        return rows

    def flush(self, xn, lpn, terminal: bool):
        rows = []
        while self.pending:
            k = len(self.pending)
            ret = self._return(k)
            x, lp, a, _ = self.pending.pop(0)
            rows.append((x, lp, a, ret, None if terminal else xn, None if terminal else lpn,
                         0.0 if terminal else self.gamma ** k))
        return rows


def potential(observer, worlds, sheep_pos: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Mean geodesic distance to the goal over each environment's sheep ``(B, N, 2)``, px; an
    unknown distance (a sheep in an obstacle's margin) takes ``fallback`` (the last value)."""
    b, n = sheep_pos.shape[:2]
    dist, _ = observer.geodesic([w for w in worlds for _ in range(n)], sheep_pos.reshape(-1, 2))
    dist = dist.reshape(b, n)
    mean = np.where(np.isfinite(dist).all(axis=1), dist.mean(axis=1), np.inf)
    return np.where(np.isfinite(mean), mean, fallback)


class Learner:
    """The Q net, its target, the frozen prior and Adam; ``update`` is one double-DQN step."""

    def __init__(self, sc: StateDQNConfig, dim: int, n_actions: int):
        import copy

        import torch

        from herd_policy.model import resolve_model_path
        from herd_policy.state_realizability import load_student

        self.prior_path = resolve_model_path(sc.prior)
        self.prior, self.frame = load_student(self.prior_path)
        self.prior_sha256 = file_sha256(self.prior_path)
        for p in self.prior.parameters():
            p.requires_grad_(False)
        self.q = q_network(dim, n_actions, sc.hidden)
        prior_linear = [m for m in self.prior if isinstance(m, torch.nn.Linear)]
        trunk_linear = [m for m in self.q.trunk if isinstance(m, torch.nn.Linear)]
        if prior_linear[0].in_features == dim and prior_linear[0].out_features == sc.hidden:
            with torch.no_grad():  # the clone's features are a good start for the values too
                for src, dst in zip(prior_linear[:2], trunk_linear):
                    dst.weight.copy_(src.weight)
                    dst.bias.copy_(src.bias)
        self.target = copy.deepcopy(self.q)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=sc.lr)
        self.policy = PriorGreedy(self.q, self.prior, sc.tau)
        self.target_policy = PriorGreedy(self.target, self.prior, sc.tau)
        self.updates = 0
        self.sc = sc
        self.follow_prior = False
        """True: evaluate the clone's greedy policy (the warm-up), not the improved one."""

    def update(self, batch) -> tuple[float, float]:
        import torch
        from torch.nn import functional as F

        x, lp, a, ret, xn, lpn, disc = (torch.from_numpy(v) for v in batch)
        tau = self.sc.tau
        q_both = self.q(torch.cat([x, xn]))
        q = (q_both[: len(x)] + tau * lp).gather(1, a[:, None]).squeeze(1)
        with torch.no_grad():
            best = (lpn if self.follow_prior else q_both[len(x):] + tau * lpn).argmax(dim=1, keepdim=True)
            y = ret + disc * (self.target(xn) + tau * lpn).gather(1, best).squeeze(1)
        loss = F.smooth_l1_loss(q, y)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.q.parameters(), 10.0)
        self.opt.step()
        self.updates += 1
        if self.updates % self.sc.target_every == 0:
            self.target.load_state_dict(self.q.state_dict())
        return float(loss.detach()), float(q.detach().mean())


def evaluate(learner: Learner, rc, cfg) -> dict:
    """The greedy policy on ``rc.eval_episodes`` seeds per scenario from ``rc.eval_seed`` (the
    measurement's closed loop: same tracker, same frame; no teacher labels)."""
    from herd_policy.state_realizability import closed_loop

    return closed_loop(cfg, rc, learner.policy, label=False)


def save_policy(path, learner: Learner, dim: int) -> None:
    """The learned shepherd in one file: Q's and the prior's ``state_dict``, their sizes, tau,
    the frame and the prior file's sha256 (provenance); :func:`load_policy` reads it."""
    import torch

    prior_hidden = int(learner.prior[0].out_features)
    torch.save({"kind": "state-dqn", "q": learner.q.state_dict(), "prior": learner.prior.state_dict(),
                "dim": int(dim), "hidden": int(learner.sc.hidden), "prior_hidden": prior_hidden,
                "tau": float(learner.sc.tau), "frame": learner.frame, "prior_file": Path(learner.prior_path).name,
                "prior_sha256": learner.prior_sha256}, path)


def load_policy(path):
    """(PriorGreedy, frame) of a ``policy.pt`` written by :func:`save_policy`; ValueError naming
    the file when it is not one."""
    import pickle

    import torch

    from herd_policy.state_realizability import student
    from herd_policy.steering_actions import SteeringActionParams

    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
        if data.get("kind") != "state-dqn":
            raise KeyError("kind")
        n_actions = SteeringActionParams().n_actions
        q = q_network(int(data["dim"]), n_actions, int(data["hidden"]))
        q.load_state_dict(data["q"])
        prior = student(int(data["dim"]), n_actions, int(data["prior_hidden"]))
        prior.load_state_dict(data["prior"])
        tau, frame = float(data["tau"]), str(data["frame"])
    except (OSError, RuntimeError, KeyError, TypeError, ValueError, AttributeError, pickle.UnpicklingError) as err:
        raise ValueError(f"{path}: not a state-dqn policy file ({str(err).splitlines()[0]})") from err
    q.eval()
    prior.eval()
    return PriorGreedy(q, prior, tau), frame


def _but_length(config: dict) -> dict:
    return {k: v for k, v in config.items() if k != "decisions"}


def train(sc: StateDQNConfig, out: Path, resume: bool = False, log=print) -> dict:
    """Train (or, ``resume``, continue the run in ``out``: a longer ``decisions`` extends it)."""
    import torch

    from herd_policy.observation import Observer
    from herd_planner.params import PlannerParams
    from herd_sim.control import observe
    from herd_sim.episode import HerdSim

    torch.manual_seed(sc.seed)
    rng = np.random.default_rng(sc.seed)
    rc = sc.realizability()
    cfg = rc.sim_config()
    actions = rc.actions()
    dim = state_dim(cfg.n_sheep, actions)
    learner = Learner(sc, dim, actions.n_actions)
    rc = sc.realizability(learner.frame)
    view = StateViewParams(frame=learner.frame)
    replay = Replay(sc.replay, dim, actions.n_actions)
    observer = Observer(PlannerParams())
    out.mkdir(parents=True, exist_ok=True)
    counters = dict(decisions=0, episodes_started=0, episodes=0, successes=0, wall_s=0.0, next_eval=0,
                    split_s=dict.fromkeys(SPLIT, 0.0))
    curve: list[dict] = []
    if resume and (out / "checkpoint.pt").exists():
        ck = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=False)
        if _but_length(ck["config"]) != _but_length(asdict(sc)):
            raise ValueError(f"{out / 'checkpoint.pt'} was written with another config (only --decisions may "
                             "change on --resume, to extend a run); start a new --out")
        learner.q.load_state_dict(ck["q"])
        learner.target.load_state_dict(ck["target"])
        learner.opt.load_state_dict(ck["opt"])
        learner.updates = int(ck["updates"])
        replay.load(ck["replay"])
        counters.update(ck["counters"])
        curve = ck["curve"]
        rng = np.random.default_rng([sc.seed, counters["decisions"]])
        log(f"resumed at {counters['decisions']} decisions")
    t0 = time.perf_counter() - counters["wall_s"]
    clock = time.perf_counter
    split = counters.setdefault("split_s", dict.fromkeys(SPLIT, 0.0))

    def tick(phase: str, since: float) -> float:
        now = clock()
        split[phase] += now - since
        return now

    # Episodes j = episodes_started, ... so a resumed run draws fresh ones, not the same again.
    def stream():
        j = counters["episodes_started"]
        source = episode_stream(sc.scenarios, sc.train_seed, cfg)
        for _ in range(j):
            next(source)
        for spec in source:
            counters["episodes_started"] += 1
            yield spec

    source = stream()
    first = [next(source) for _ in range(sc.envs)]
    sim = HerdSim(first, cfg)
    tracks = [rc.teacher() for _ in first]
    for t, spec in zip(tracks, first):
        t.reset(spec.scene.world, cfg, spec.seed)
    worlds = [spec.scene.world for spec in first]
    nstep = [NStep(sc.n_step, sc.gamma) for _ in first]
    phi = potential(observer, worlds, sim.state.sheep_pos, np.zeros(sc.envs))
    force = np.zeros((sc.envs, 2))
    losses: list[float] = []
    qs: list[float] = []

    def checkpoint() -> None:
        counters["wall_s"] = time.perf_counter() - t0
        torch.save({"config": asdict(sc), "q": learner.q.state_dict(), "target": learner.target.state_dict(),
                    "opt": learner.opt.state_dict(), "updates": learner.updates, "replay": replay.state(),
                    "counters": dict(counters), "curve": curve}, out / "checkpoint.pt.tmp")
        (out / "checkpoint.pt.tmp").replace(out / "checkpoint.pt")
        save_policy(out / "policy.pt", learner, dim)

    def write_curve() -> None:
        if not curve:
            return
        with open(out / "curve.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(curve[0]))
            w.writeheader()
            w.writerows(curve)

    def eval_row() -> None:
        res = evaluate(learner, rc, cfg)
        row = dict(decisions=counters["decisions"], updates=learner.updates, episodes=counters["episodes"],
                   train_success=counters["successes"] / max(counters["episodes"], 1),
                   loss=float(np.mean(losses)) if losses else None, mean_q=float(np.mean(qs)) if qs else None, wall_s=round(time.perf_counter() - t0, 1))
        for k in sc.scenarios:
            row[f"{k}_success"] = res[k]["success"]
            row[f"{k}_time"] = res[k]["time_success"]
        curve.append(row)
        losses.clear()
        qs.clear()
        log(json.dumps(row))
        write_curve()

    while counters["decisions"] < sc.decisions:
        if counters["decisions"] >= counters["next_eval"]:
            t = clock()
            if not curve or curve[-1]["decisions"] != counters["decisions"]:  # (a resumed run's last row)
                eval_row()
            counters["next_eval"] += sc.eval_every
            checkpoint()
            split["eval"] += clock() - t
        t = clock()
        obs = [observe(sim, i) for i in range(sc.envs)]
        x = np.stack([state_vector(o, tracks[i].frame_for(o), tracks[i].rule.space, actions, view)
                      for i, o in enumerate(obs)])
        t = tick("state", t)
        with torch.inference_mode():
            xt = torch.from_numpy(x)
            lp_t = learner.policy.log_prior(xt)
            learner.follow_prior = counters["decisions"] < sc.warmup
            chosen = (lp_t if learner.follow_prior else learner.q(xt) + sc.tau * lp_t).argmax(dim=1).numpy()
            lp = lp_t.numpy()
        for i in range(sc.envs):
            for row in nstep[i].ready(x[i], lp[i]):
                replay.add(*row)
        explore = np.flatnonzero(rng.random(sc.envs) < sc.explore)
        for i in explore:
            p = np.exp(lp[i].astype(np.float64))
            chosen[i] = rng.choice(len(p), p=p / p.sum())
        t = tick("act", t)
        for i in range(sc.envs):
            force[i] = tracks[i].track(obs[i], int(chosen[i]))
        t = tick("track", t)
        sim.step(force)
        t = tick("sim", t)
        new_phi = potential(observer, worlds, sim.state.sheep_pos, phi)
        reward = -sc.time_cost + (phi - new_phi) / sc.progress_scale
        for i in range(sc.envs):
            success = sim.status[i] == "success"
            nstep[i].push(x[i], lp[i], int(chosen[i]), float(reward[i]) + (sc.goal_bonus if success else 0.0))
        counters["decisions"] += sc.envs
        phi = new_phi
        for i in np.flatnonzero(sim.done):
            success = sim.status[i] == "success"
            xf = lpf = None
            if not success:  # a timeout (or a violation, off in evaluation conditions): bootstrap
                o = observe(sim, int(i))
                xf = state_vector(o, tracks[i].frame_for(o), tracks[i].rule.space, actions, view)
                with torch.inference_mode():
                    lpf = learner.policy.log_prior(torch.from_numpy(xf[None]))[0].numpy()
            for row in nstep[i].flush(xf, lpf, terminal=success):
                replay.add(*row)
            counters["episodes"] += 1
            counters["successes"] += int(success)
            spec = next(source)
            sim.replace(int(i), spec)
            tracks[i].reset(spec.scene.world, cfg, spec.seed)
            worlds[i] = spec.scene.world
            force[i] = 0.0
            phi[i] = potential(observer, [worlds[i]], sim.state.sheep_pos[i:i + 1], np.zeros(1))[0]
        t = tick("reward", t)
        if replay.size >= max(sc.learn_start, sc.batch):
            for _ in range(max(1, sc.envs // sc.update_every)):
                loss, q = learner.update(replay.sample(rng, sc.batch))
                losses.append(loss)
                qs.append(q)
        tick("update", t)
    if not curve or curve[-1]["decisions"] != counters["decisions"]:
        eval_row()
    checkpoint()
    summary = {"config": asdict(sc), "config_sha256": config_sha256(sc),
               "prior_sha256": learner.prior_sha256,
               "curve": curve,
               "counters": counters, "wall_s": time.perf_counter() - t0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


SPLIT = ("state", "act", "track", "sim", "reward", "update", "eval")
"""Phases of the wall time in ``summary.json``'s ``counters.split_s``: the frame and the compact
state, the nets' decision (and exploration, replay rows), the tracker, the simulator, the reward
and episode ends, the gradient updates, the evaluations and checkpoints."""


def build_parser() -> argparse.ArgumentParser:
    d = StateDQNConfig()
    p = argparse.ArgumentParser(prog="state_dqn", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scenario", default=",".join(d.scenarios))
    for f in fields(StateDQNConfig):
        if f.name in ("scenarios",):
            continue
        kind = {int: int, float: float, str: str}.get(type(getattr(d, f.name)), int)
        p.add_argument("--" + f.name.replace("_", "-"), type=kind, default=getattr(d, f.name))
    p.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.pt")
    p.add_argument("--threads", type=int, default=1)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    import torch

    try:
        sc = StateDQNConfig(scenarios=tuple(s for s in a.scenario.split(",") if s),
                            **{f.name: getattr(a, f.name) for f in fields(StateDQNConfig) if f.name != "scenarios"})
        torch.set_num_threads(max(1, a.threads))
        summary = train(sc, Path(a.out), resume=a.resume, log=lambda m: print(m, flush=True))
    except ValueError as err:
        print(f"state_dqn: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(summary["curve"][-1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
