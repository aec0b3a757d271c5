"""Realizability from the compact state: can a small MLP copy the steering-point teacher? (issue 22)

``state_realizability --out out/state_realize --frame milestone --dagger-rounds 4``

The cheapest diagnostic of the learner issue, for an observation other than the local view:
the teacher (``herd_policy.expert.SnappedTargetRule``, the complex rule's steering target
snapped to the 64 steering-point actions, by default with its memoryless stop-turn) labels
every decision; the student is a two-layer MLP on ``herd_policy.state_view.state_vector`` in
the ``world`` or the ``milestone`` frame (the teacher's actions in the same frame). Steps, as
``herd_policy.realizability`` (whose agreement measures and seeds this module shares):

1. **teacher** (``--teacher-eval``): the teacher's own success on the closed-loop seeds.
2. **collect** ``--train-decisions`` teacher decisions (seeds ``--train-seed + j``, the
   scenarios in turn) and ``--heldout-decisions`` held-out ones (``--heldout-seed``).
3. **train**: softmax cross-entropy, Adam, ``--epochs`` passes.
4. **DAgger** (``--dagger-rounds R``): the student drives ``--dagger-decisions`` decisions on
   fresh seeds, the teacher labels them, the rows join, ``--dagger-epochs`` more passes.
5. **closed loop** after the first clone and after every round: the student acts greedily
   through the teacher's tracker on ``--eval-episodes`` seeds per scenario from
   ``--eval-seed`` (validation seeds, never the test seeds), with the teacher labelling its
   states; success, time of successes and agreement on its own states.

Outputs in ``--out``: ``summary.json`` (config and every number), ``summary.md``,
``clone_round<r>.pt`` (the MLP's ``state_dict`` with its input size, hidden width and frame).
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from herd_policy.realizability import RealizabilityConfig, agreement, check_integers, episode_stream, outcome
from herd_policy.state_view import FRAMES, StateViewParams, state_dim, state_vector

_VIEW_RUN = RealizabilityConfig()  # the local view's measurement: the same scenes, seeds and sizes


@dataclass(frozen=True)
class StateRealizabilityConfig:
    """Every setting of one measurement (decisions, episodes, seeds)."""

    frame: str = "milestone"
    scenarios: tuple = _VIEW_RUN.scenarios
    train_decisions: int = _VIEW_RUN.train_decisions
    heldout_decisions: int = _VIEW_RUN.heldout_decisions
    train_seed: int = _VIEW_RUN.train_seed
    heldout_seed: int = _VIEW_RUN.heldout_seed
    eval_seed: int = _VIEW_RUN.eval_seed
    eval_episodes: int = _VIEW_RUN.eval_episodes
    dagger_rounds: int = 4
    dagger_decisions: int = _VIEW_RUN.dagger_decisions
    dagger_seed: int = _VIEW_RUN.dagger_seed
    epochs: int = 30
    dagger_epochs: int = 10
    hidden: int = 256
    batch: int = 256
    lr: float = 1e-3
    seed: int = 0
    envs: int = 16
    stop_turn_memory: bool = False
    """The teacher's stop-turn: False = memoryless (decided from the state each decision)."""
    teacher_eval: bool = True
    max_steps: int | None = None
    """Step limit per episode (None: the sim config's, 5,000)."""

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        check_integers(self, ("train_decisions", "heldout_decisions", "dagger_decisions", "epochs", "dagger_epochs",
                              "hidden", "batch", "envs", "eval_episodes"), 1)
        check_integers(self, ("dagger_rounds",), 0)
        if not (self.lr > 0 and np.isfinite(self.lr)):
            raise ValueError(f"lr must be > 0, got {self.lr}")

    def actions(self):
        from herd_policy.steering_actions import SteeringActionParams

        return SteeringActionParams()

    def teacher(self):
        from herd_policy.expert import SnappedTargetRule

        return SnappedTargetRule("complex-steering", actions=self.actions(), frame=self.frame,
                                 stop_turn_memory=self.stop_turn_memory)

    def sim_config(self):
        from herd_sim.evaluate import build_config
        from herd_sim.params import SimConfig

        base = SimConfig()
        return build_config(max_steps=self.max_steps or base.episode.max_steps, fear=base.sheep.fear)


def student(dim: int, n_actions: int, hidden: int):
    """The MLP: ``dim -> hidden -> hidden -> n_actions``, ReLU."""
    import torch.nn as nn

    return nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, n_actions))


def run(episodes, cfg, sc: StateRealizabilityConfig, net=None, decisions: int | None = None, label: bool = True):
    """Episodes from ``episodes`` (``sc.envs`` at a time): the teacher acts (``net`` None) or the
    student acts greedily with the teacher labelling (``label`` False: no labels, the labels
    returned are -1; the student's episodes are the same). Returns (states (T, D), labels (T,),
    finished episodes)."""
    import torch

    from herd_sim.control import observe
    from herd_sim.episode import HerdSim

    view = StateViewParams(frame=sc.frame)
    actions = sc.actions()
    source = iter(episodes)
    first = [spec for _, spec in zip(range(sc.envs), source)]
    sim = HerdSim(first, cfg)
    teachers = [sc.teacher() for _ in first]
    for t, spec in zip(teachers, first):
        t.reset(spec.scene.world, cfg, spec.seed)
    states, labels, results = [], [], []
    total = 0
    force = np.zeros((len(first), 2))
    while True:
        running = np.flatnonzero(~sim.done)
        if running.size == 0 or (decisions is not None and total >= decisions):
            break
        obs = [observe(sim, int(i)) for i in running]
        x = np.stack([state_vector(o, teachers[i].frame_for(o), teachers[i].rule.space, actions, view)
                      for i, o in zip(running, obs)])
        if label or net is None:
            y = np.array([teachers[i].rule_action(o) for i, o in zip(running, obs)], dtype=np.int64)
        else:
            y = np.full(len(running), -1, dtype=np.int64)
        if net is None:
            chosen = y
        else:
            with torch.inference_mode():
                chosen = net(torch.from_numpy(x)).argmax(dim=1).numpy()
        for k, i in enumerate(running):
            force[i] = teachers[i].track(obs[k], int(chosen[k]))
        states.append(x)
        labels.append(y)
        total += running.size
        sim.step(force)
        for i in running:
            if not sim.done[i]:
                continue
            r = sim.result(int(i))
            results.append(dict(scenario=r.scenario, seed=r.seed, status=r.status, steps=r.steps))
            if decisions is None or total < decisions:
                spec = next(source, None)
                if spec is not None:
                    sim.replace(int(i), spec)
                    teachers[i].reset(spec.scene.world, cfg, spec.seed)
                    force[i] = 0.0
    dim = state_dim(cfg.n_sheep, actions)
    return (np.concatenate(states) if states else np.zeros((0, dim), np.float32),
            np.concatenate(labels) if labels else np.zeros(0, np.int64), results)


def train(net, x: np.ndarray, y: np.ndarray, sc: StateRealizabilityConfig, epochs: int, seed: int) -> float:
    """Cross-entropy passes over ``(x, y)``; the last epoch's mean loss."""
    import torch
    from torch.nn import functional as F

    g = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr=sc.lr)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    loss_sum = 0.0
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=g)
        loss_sum, batches = 0.0, 0
        for k in range(0, len(xt), sc.batch):
            rows = perm[k:k + sc.batch]
            loss = F.cross_entropy(net(xt[rows]), yt[rows])
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum, batches = loss_sum + float(loss.detach()), batches + 1
        loss_sum /= max(batches, 1)
    return loss_sum


def predict(net, x: np.ndarray) -> np.ndarray:
    import torch

    with torch.inference_mode():
        return net(torch.from_numpy(x)).argmax(dim=1).numpy() if len(x) else np.zeros(0, np.int64)


def closed_loop(cfg, sc: StateRealizabilityConfig, net=None, label: bool = True) -> dict:
    """Success and times on the evaluation seeds (the teacher when ``net`` is None), with the
    teacher's agreement on the student's own states (``label`` False: without it)."""
    from herd_sim.episode import make_episode

    eps = [make_episode(kind, sc.eval_seed + j, cfg) for kind in sc.scenarios for j in range(sc.eval_episodes)]
    x, y, results = run(eps, cfg, sc, net=net, label=label)
    out = outcome(results, sc.scenarios)
    if net is not None and label:
        out["own_states"] = agreement(predict(net, x), y, sc)
    return out


def save_student(path, net, dim: int, hidden: int, frame: str) -> None:
    """A clone file: the MLP's ``state_dict``, its input size, hidden width and frame."""
    import torch

    torch.save({"state_dict": net.state_dict(), "dim": int(dim), "hidden": int(hidden), "frame": str(frame)}, path)


def load_student(path):
    """(MLP, frame) of a ``clone_round<r>.pt`` file; ValueError naming the file when it is not one."""
    import torch

    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
        net = student(int(data["dim"]), StateRealizabilityConfig().actions().n_actions, int(data["hidden"]))
        net.load_state_dict(data["state_dict"])
        frame = str(data["frame"])
    except (OSError, RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as err:
        raise ValueError(f"{path}: not a state clone file ({str(err).splitlines()[0]})") from err
    net.eval()
    return net, frame


def measure(sc: StateRealizabilityConfig, out: Path | None = None, log=print) -> dict:
    import torch

    torch.manual_seed(sc.seed)
    cfg = sc.sim_config()
    t0 = time.perf_counter()
    summary: dict = {"config": asdict(sc), "rounds": []}
    if sc.teacher_eval:
        summary["teacher"] = closed_loop(cfg, sc)
        log(f"teacher: {summary['teacher']}")
    x, y, _ = run(episode_stream(sc.scenarios, sc.train_seed, cfg), cfg, sc, decisions=sc.train_decisions)
    xh, yh, _ = run(episode_stream(sc.scenarios, sc.heldout_seed, cfg), cfg, sc, decisions=sc.heldout_decisions)
    net = student(x.shape[1], sc.actions().n_actions, sc.hidden)
    for r in range(sc.dagger_rounds + 1):
        row: dict = {"round": r}
        if r == 0:
            row["loss"] = train(net, x, y, sc, sc.epochs, sc.seed)
        else:
            xd, yd, _ = run(episode_stream(sc.scenarios, sc.dagger_seed + 100_000 * (r - 1), cfg), cfg, sc, net=net,
                            decisions=sc.dagger_decisions)
            row["own_states_before"] = agreement(predict(net, xd), yd, sc)
            x, y = np.concatenate([x, xd]), np.concatenate([y, yd])
            row["loss"] = train(net, x, y, sc, sc.dagger_epochs, sc.seed + r)
        row.update(rows=int(len(y)), heldout=agreement(predict(net, xh), yh, sc), closed_loop=closed_loop(cfg, sc, net),
                   wall_s=time.perf_counter() - t0)
        summary["rounds"].append(row)
        log(f"round {r}: {row}")
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            save_student(out / f"clone_round{r}.pt", net, x.shape[1], sc.hidden, sc.frame)
            (out / "summary.json").write_text(json.dumps(summary, indent=1))
    summary["wall_s"] = time.perf_counter() - t0
    if out is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        (out / "summary.md").write_text(format_summary(summary))
    return summary


def format_summary(s: dict) -> str:
    sc = s["config"]
    scen = sc["scenarios"]
    lines = [f"# State realizability: frame {sc['frame']}, teacher stop_turn_memory {sc['stop_turn_memory']}", ""]
    if "teacher" in s:
        lines.append("teacher: " + ", ".join(f"{k} {s['teacher'][k]['success']:.2f}" for k in scen))
        lines.append("")
    lines.append("| round | rows | held-out exact / neighbour | " + " | ".join(f"{k} success (steps)" for k in scen)
                 + " | own states exact / neighbour |")
    lines.append("|---" * (4 + len(scen)) + "|")
    for r in s["rounds"]:
        c = r["closed_loop"]
        cells = [f"{c[k]['success']:.2f} ({c[k]['time_success'] or 0:.0f})" for k in scen]
        own = c.get("own_states", {})
        lines.append(f"| {r['round']} | {r['rows']} | {r['heldout'].get('exact', 0):.3f} / "
                     f"{r['heldout'].get('neighbour', 0):.3f} | " + " | ".join(cells)
                     + f" | {own.get('exact', 0):.3f} / {own.get('neighbour', 0):.3f} |")
    lines.append("")
    lines.append(f"wall {s.get('wall_s', 0):.0f} s")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    d = StateRealizabilityConfig()
    p = argparse.ArgumentParser(prog="state_realizability", description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None)
    p.add_argument("--frame", default=d.frame, choices=FRAMES)
    p.add_argument("--scenario", default=",".join(d.scenarios))
    for name in ("train_decisions", "heldout_decisions", "eval_episodes", "dagger_rounds", "dagger_decisions",
                 "epochs", "dagger_epochs", "hidden", "envs", "seed", "eval_seed", "max_steps"):
        p.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--stop-turn-memory", action="store_true", help="the teacher keeps its stop-turn memory")
    p.add_argument("--no-teacher-eval", action="store_true")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--evaluate", default=None, metavar="CLONE",
                   help="only the closed loop of this clone file (its frame) on --eval-episodes seeds per "
                        "scenario from --eval-seed; prints the outcome as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    import torch

    try:
        sc = StateRealizabilityConfig(
            frame=a.frame, scenarios=tuple(s for s in a.scenario.split(",") if s), lr=a.lr,
            stop_turn_memory=a.stop_turn_memory, teacher_eval=not a.no_teacher_eval,
            **{k: getattr(a, k) for k in ("train_decisions", "heldout_decisions", "eval_episodes", "dagger_rounds",
                                          "dagger_decisions", "epochs", "dagger_epochs", "hidden", "envs", "seed",
                                          "eval_seed", "max_steps")})
    except ValueError as err:
        print(f"state_realizability: error: {err}", file=sys.stderr)
        return 2
    torch.set_num_threads(max(1, a.threads))
    if a.evaluate:
        try:
            net, frame = load_student(a.evaluate)
        except ValueError as err:
            print(f"state_realizability: error: {err}", file=sys.stderr)
            return 2
        sc = replace(sc, frame=frame)
        result = {"clone": a.evaluate, "frame": frame, "eval_seed": sc.eval_seed,
                  "closed_loop": closed_loop(sc.sim_config(), sc, net)}
        if not a.no_teacher_eval:
            result["teacher"] = closed_loop(sc.sim_config(), sc)
        print(json.dumps(result))
        return 0
    out = Path(a.out) if a.out else None
    s = measure(sc, out, log=lambda m: print(m, flush=True))
    print(format_summary(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
