"""``ros2 run herd_policy dagger --config <regime>``: the local-view network trained by DAgger.

DAgger (Ross, Gordon & Bagnell 2011) with the snapped complex rule as the expert
(:class:`~herd_policy.expert.SnappedRule`: 0.995 / 0.995 on the filter scenes in the DQN's own
action space). Why: DQfD's curve here (``train --config filter-dqfd``) climbs ~0.1 per 400 k
decisions on these CPUs, learner-bound at 1 batch of 32 per 4 decisions; imitation needs no
target network and no next-state pass, and a batch of 128 costs about what DQN's 32 does, so
the same CPU fits ~10x the supervised gradient per second. Imitating from the expert's states
alone fails (its errors compound, ``docs/results/dqn_filter_dqfd.md``); DAgger's remedy is to
label the states the *learner* visits.

Each round ``r``:

1. **collect**: ``n_envs`` environments in evaluation conditions (violations do not end an
   episode) run ``decisions(r)`` decisions; at every decision the expert says what it would do
   (its label) and the environment follows the expert with probability ``beta(r)`` (1 in round 0,
   ``beta_decay ** r`` after) and the network's greedy action otherwise;
2. **aggregate**: every visited observation joins the data set with the expert's label
   (:class:`~herd_policy.labelled_frames.LabelledFrames`, one shard per round);
3. **train**: ``updates(r)`` Adam steps of cross-entropy on uniform batches of all rounds so far;
4. greedy **evaluation** on held-out seeds, ``model.pt`` / ``best_model.pt``, and a checkpoint.

The network is the paper's Q-network (Nature-DQN trunk, 8 outputs); here its outputs are the
logits of the expert's action, so a model file from this trainer runs wherever a DQN model does
(the policy node, ``evaluate --controller dqn``), greedily.

A run lives in ``<runs>/dagger-<regime>__seed<seed>/``: ``config.yaml``, ``checkpoint.pt``
(network, optimizer, counters, config hash), ``data_<round>.npz`` (the shards), ``rounds.csv``
(one row per round), ``episodes.csv`` (every finished rollout episode), ``learning_curve.png``,
``model.pt`` and ``best_model.pt``. Checkpoints are written at round ends; a run stopped inside a
round (SIGINT / SIGTERM) redoes that round when the same command is run again.
"""

from __future__ import annotations

import argparse
import csv
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import yaml

from herd_policy.dagger_config import DaggerConfig, load_dagger_config
from herd_policy.demos import ExpertLabeller
from herd_policy.env import HerdVecEnv
from herd_policy.labelled_frames import LabelledFrames
from herd_policy.model import save_model
from herd_policy.network import QNetwork
from herd_policy.symmetry import augment
from herd_policy.train import _read_csv, evaluate_greedy, model_meta, read_checkpoint

CHECKPOINT_FORMAT = "herd-dagger-checkpoint-v1"
ROUND_FIELDS = ["round", "beta", "decisions", "samples", "episodes", "success", "timeout", "on_policy_agreement",
                "loss", "batch_accuracy", "updates", "wall_s"]


class ImitationLearner:
    """The Q-network trained as a classifier of the expert's action (cross-entropy, Adam)."""

    def __init__(self, cfg: DaggerConfig, network: dict | None = None):
        self.cfg = cfg
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.net = QNetwork.from_config(network or {})
        self._format = torch.channels_last if cfg.channels_last else torch.contiguous_format
        self.net.to(memory_format=self._format)
        try:
            self.optimizer = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, fused=True)
        except (RuntimeError, TypeError, ValueError):
            self.optimizer = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)

    def _obs(self, obs: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(obs)).contiguous(memory_format=self._format)

    def update(self, obs: np.ndarray, labels: np.ndarray) -> dict:
        """One Adam step on a batch; returns the loss and the batch's agreement with the labels."""
        y = torch.from_numpy(np.asarray(labels, dtype=np.int64))
        self.net.train()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.cfg.bf16):
            logits = self.net(self._obs(obs)).float()
        loss = F.cross_entropy(logits, y, label_smoothing=self.cfg.label_smoothing)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"DAgger loss is {loss.item()} (lr {self.cfg.lr} too large?)")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.grad_clip)
        self.optimizer.step()
        return {"loss": float(loss.item()), "accuracy": float((logits.argmax(1) == y).float().mean().item())}

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions ``(B,)`` (fp32, as the policy node runs the model)."""
        with torch.inference_mode():
            return self.net(self._obs(obs)).argmax(1).numpy()

    def state_dict(self) -> dict:
        return {"network": dict(self.net.config), "weights": self.net.state_dict(),
                "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["weights"])
        self.optimizer.load_state_dict(state["optimizer"])


def _write_row(path: Path, fields: list[str], row: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        if new:
            w.writeheader()
        w.writerow(row)


def plot_rounds(run: Path) -> None:
    """learning_curve.png: held-out greedy success and on-policy agreement per decision."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _read_csv(run / "rounds.csv")
    fig, ax = plt.subplots(1, 1, figsize=(6, 4))
    if rows:
        d = [float(r["decisions"]) for r in rows]
        for key in rows[0]:
            if key.endswith("_success") and key != "success":
                pts = [(x, float(r[key])) for x, r in zip(d, rows) if r[key] != ""]
                if pts:
                    ax.plot(*zip(*pts), "o-", label=f"greedy {key[:-8]} (held-out)")
        ax.plot(d, [float(r["success"]) if r["success"] != "" else math.nan for r in rows], "s--",
                label="rollout episodes (mixture)")
        ax.plot(d, [float(r["on_policy_agreement"]) if r["on_policy_agreement"] != "" else math.nan for r in rows],
                "x:", label="agreement with expert, learner's states")
        ax.legend(fontsize=8)
    ax.set_xlabel("decisions collected")
    ax.set_ylim(-0.02, 1.02)
    fig.tight_layout()
    fig.savefig(run / "learning_curve.png", dpi=90)
    plt.close(fig)


def dagger(cfg: DaggerConfig, runs: Path, resume: bool = True, log=print) -> Path:
    """Run rounds until ``cfg.rounds`` are done (or SIGINT / SIGTERM); returns the run directory."""
    torch.set_num_threads(cfg.threads)
    run = Path(runs) / cfg.run_name
    run.mkdir(parents=True, exist_ok=True)
    learner = ImitationLearner(cfg)
    counters = {"round": 0, "decisions": 0, "updates": 0, "episodes": 0, "wall_s": 0.0, "best_eval": -1.0}
    if resume and (run / "checkpoint.pt").exists():
        ckpt = read_checkpoint(run / "checkpoint.pt", CHECKPOINT_FORMAT, "DAgger", cfg.hash())
        learner.load_state_dict(ckpt["learner"])
        counters.update(ckpt["counters"])
        data = LabelledFrames.load(run, counters["round"]) if counters["round"] else LabelledFrames(cfg.env.frame_stack)
        log(f"resumed {run} after round {counters['round'] - 1}: {len(data):,} samples, {counters['updates']:,} updates")
    else:
        data = LabelledFrames(cfg.env.frame_stack)
        (run / "config.yaml").write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        for p in list(run.glob("data_*.npz")) + [run / n for n in ("rounds.csv", "episodes.csv", "best_model.pt",
                                                                      "checkpoint.pt")]:
            p.unlink(missing_ok=True)
    log(f"run {cfg.run_name}  config hash {cfg.hash()}  expert snapped-{cfg.expert}  sheep {cfg.env.sheep_mode}  "
        f"rounds {cfg.rounds} ({cfg.first_round_decisions:,} + {cfg.round_decisions:,} decisions, "
        f"{cfg.first_round_updates:,} + {cfg.round_updates:,} updates of {cfg.batch_size})")

    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    old_handlers = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    meta = model_meta(cfg, learner.net)
    t0, wall0 = time.monotonic(), counters["wall_s"]
    env = labeller = obs = None
    try:
        while counters["round"] < cfg.rounds and not stop["flag"]:
            r = counters["round"]
            if env is None:  # new episodes in a new process: a resumed run does not replay old seeds
                env = HerdVecEnv(cfg.n_envs, cfg.sim, cfg.env, seed=cfg.seed + 7919 * r)
                labeller = ExpertLabeller(env, cfg.expert, **cfg.expert_params)
                obs = env.observation()
                data.forget_streams()
            rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 31, r]))
            beta, n_before, tr = cfg.beta(r), len(data), time.monotonic()
            collected, agree, asked, statuses, last_print = 0, 0, 0, {}, tr
            while collected < cfg.decisions(r) and not stop["flag"]:
                labels = labeller.labels()
                take = min(cfg.n_envs, cfg.decisions(r) - collected)
                keep = np.arange(take)
                if cfg.min_waypoint_distance > 0:
                    keep = keep[labeller.waypoint_distance()[:take] >= cfg.min_waypoint_distance]
                if beta >= 1.0:
                    actions = labels
                else:
                    greedy = learner.act(obs)
                    agree += int(np.sum(greedy[keep] == labels[keep]))
                    asked += len(keep)
                    actions = np.where(rng.random(len(labels)) < beta, labels, greedy)
                data.add(obs[keep], labels[keep], streams=keep, round_=r)
                obs, _, _, _, infos = env.step(actions)
                collected += take
                for i, info in enumerate(infos):
                    if info:
                        ep = info["episode"]
                        statuses[ep["status"]] = statuses.get(ep["status"], 0) + 1
                        labeller.start(i)
                        _write_row(run / "episodes.csv", ["round", "beta", "scenario", "seed", "status", "steps"],
                                   {"round": r, "beta": beta, "scenario": ep["scenario"], "seed": ep["seed"],
                                    "status": ep["status"], "steps": ep["steps"]})
                if time.monotonic() - last_print > 30:
                    last_print = time.monotonic()
                    log(f"  round {r} collecting: {collected:,} / {cfg.decisions(r):,}  beta {beta:.3f}  "
                        f"{collected / (last_print - tr):.0f} decisions/s  episodes {statuses}")
            if stop["flag"]:
                break
            tc = time.monotonic()
            losses, accs = [], []
            for _ in range(cfg.updates(r) if len(data) else 0):  # nothing stored yet: nothing to fit
                if stop["flag"]:
                    break
                batch_obs, batch_labels = data.sample(cfg.batch_size, rng)
                if cfg.augment:
                    batch_obs, batch_labels = augment(batch_obs, batch_labels, rng)
                out = learner.update(batch_obs, batch_labels)
                losses.append(out["loss"])
                accs.append(out["accuracy"])
            if stop["flag"]:
                break
            tt = time.monotonic()
            counters["updates"] += len(losses)
            counters["decisions"] += collected
            counters["episodes"] += sum(statuses.values())
            row = {"round": r, "beta": f"{beta:.4f}", "decisions": counters["decisions"], "samples": len(data),
                   "episodes": sum(statuses.values()),
                   "success": f"{statuses.get('success', 0) / max(1, sum(statuses.values())):.4f}" if statuses else "",
                   "timeout": statuses.get("timeout", 0),
                   "on_policy_agreement": f"{agree / asked:.4f}" if asked else "",
                   "loss": f"{np.mean(losses[-200:]):.4f}" if losses else "",
                   "batch_accuracy": f"{np.mean(accs[-200:]):.4f}" if accs else "", "updates": counters["updates"]}
            fields = list(ROUND_FIELDS)
            evaluated = cfg.eval_every_rounds and (r + 1) % cfg.eval_every_rounds == 0
            res = evaluate_greedy(learner.net, cfg, meta, cfg.eval_episodes, cfg.eval_seed,
                                  cfg.eval_max_steps) if evaluated else {}
            for kind in cfg.env.scenarios:
                fields.append(f"{kind}_success")
                row[f"{kind}_success"] = f"{res[kind]['success']:.4f}" if kind in res else ""
            te = time.monotonic()
            # -- round end: shard, models, checkpoint (the checkpoint last: it names the shards)
            data.save_shard(run)
            counters["round"] = r + 1
            counters["wall_s"] = wall0 + time.monotonic() - t0
            row["wall_s"] = f"{counters['wall_s']:.0f}"
            save_model(run / "model.pt", learner.net, cfg.env, cfg.to_dict(), cfg.hash(), counters["decisions"])
            if res:
                score = float(np.mean([v["success"] for v in res.values()]))
                if score > counters["best_eval"]:
                    counters["best_eval"] = score
                    save_model(run / "best_model.pt", learner.net, cfg.env, cfg.to_dict(), cfg.hash(),
                               counters["decisions"])
            tmp = run / "checkpoint.pt.tmp"
            torch.save({"format": CHECKPOINT_FORMAT, "config_hash": cfg.hash(), "learner": learner.state_dict(),
                        "counters": dict(counters)}, tmp)
            tmp.replace(run / "checkpoint.pt")
            _write_row(run / "rounds.csv", fields, row)
            plot_rounds(run)
            log(f"round {r}: beta {beta:.3f}  {collected:,} decisions ({tc - tr:.0f} s)  episodes {statuses}  "
                + (f"agreement on the learner's states {agree / asked:.3f}  " if asked else "")
                + f"{len(losses):,} updates ({tt - tc:.0f} s) loss {row['loss']} batch accuracy {row['batch_accuracy']}"
                + (f"  eval ({te - tt:.0f} s): " + ", ".join(f"{k} {v['success']:.2f}" for k, v in res.items())
                   if res else "")
                + f"  data {len(data):,} samples ({data.nbytes / 2**30:.2f} GiB)")
        if stop["flag"]:
            log(f"stopped inside round {counters['round']}: it is redone on resume")
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
        log(f"{counters['round']} rounds done, {counters['decisions']:,} decisions, {counters['updates']:,} updates "
            f"({counters['wall_s'] / 3600:.2f} h); checkpoint and models in {run}")
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="dagger", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="filter-pixels",
                    help="regime name (share/herd_policy/config/dagger_<name>.yaml) or a YAML path")
    ap.add_argument("--runs", default="runs", help="directory of runs (default: ./runs)")
    ap.add_argument("--seed", type=int, default=None, help="override the config's seed")
    ap.add_argument("--rounds", type=int, default=None, help="override the stopping point")
    ap.add_argument("--threads", type=int, default=None, help="override torch threads")
    ap.add_argument("--fresh", action="store_true", help="start over even if a checkpoint exists")
    args = ap.parse_args(argv)
    try:
        cfg = load_dagger_config(args.config, seed=args.seed, rounds=args.rounds, threads=args.threads)
        dagger(cfg, Path(args.runs), resume=not args.fresh)
    except (ValueError, OSError, FloatingPointError) as err:
        print(f"dagger: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
