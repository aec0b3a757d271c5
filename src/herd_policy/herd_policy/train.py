"""``ros2 run herd_policy train --config <regime>``: double DQN with prioritized replay.

One readable loop (CleanRL style) over a batched environment: act epsilon-greedily, store the
transitions, one learner update per ``decisions_per_update`` decisions, greedy evaluation on
held-out seeds every ``eval_every`` decisions, a checkpoint every ``checkpoint_every_s`` seconds.
With ``demos.expert`` set (DQfD, ``herd_policy.demos``) the run first collects that expert's
demonstrations and pre-trains on them, and every later batch mixes in ``demos.batch_fraction``
of them.

A run lives in ``<runs>/<regime>__seed<seed>/``: ``config.yaml``, ``checkpoint.pt`` (networks,
optimizer, counters, RNG states, config hash) + ``replay.npz`` (buffer and priorities),
``demos.npz`` (demonstrations, with DQfD), ``train.csv`` (episodes), ``eval.csv``,
``learning_curve.png``, ``model.pt`` (the latest greedy policy as a shippable model file) and
``best_model.pt`` (the policy of the best greedy evaluation on the held-out seeds) and
``snapshots/model_<decisions>.pt`` (every evaluated policy). Re-running the same command resumes where the last
checkpoint stopped (episodes in flight restart); a different config is refused.

``train --recipe default`` (or ``--recipe FILE.yaml``) runs a chain of such runs, each started
from an earlier one's snapshot, and the ensemble that ends it (:func:`run_recipe`): the shipped
model's whole recipe from a fresh clone. Re-running it skips what is done and resumes the rest.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from herd_policy.controller import DQNController
from herd_policy.demos import ExpertLabeller, collect_demos, expert_agreement, mix
from herd_policy.dqn import Learner
from herd_policy.env import HerdVecEnv
from herd_policy.model import OBSERVATION_KEYS, ModelError, env_meta, load_model, meta_objects, resolve_model_path, save_model
from herd_policy.network import QNetwork
from herd_policy.replay import PrioritizedReplay
from herd_policy.train_config import Recipe, TrainConfig, load_recipe, load_train_config
from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.progress import progress as progress_bar

CHECKPOINT_FORMAT = "herd-train-checkpoint-v1"
SNAPSHOT_DIR = "snapshots"


class CheckpointError(ValueError):
    """A checkpoint is corrupt, or belongs to another config (names the file)."""


def _rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def save_checkpoint(run: Path, cfg: TrainConfig, learner: Learner, replay: PrioritizedReplay, counters: dict,
                    rngs: dict, demos: PrioritizedReplay | None = None) -> None:
    """Atomic: the replay (and demonstrations) and the checkpoint are written to temporaries and
    renamed together, the checkpoint last."""
    ckpt = {"format": CHECKPOINT_FORMAT, "config_hash": cfg.hash(), "learner": learner.state_dict(),
            "counters": dict(counters), "rngs": json.dumps({k: _rng_state(r) for k, r in rngs.items()}),
            "torch_rng": torch.get_rng_state()}
    buffers = [(replay, "replay.npz")] + ([(demos, "demos.npz")] if demos is not None else [])
    for buf, name in buffers:
        buf.save(run / f"{name}.tmp")
    tmp = run / "checkpoint.pt.tmp"
    torch.save(ckpt, tmp)
    for _, name in buffers:
        (run / f"{name}.tmp").replace(run / name)
    tmp.replace(run / "checkpoint.pt")


def read_checkpoint(path: Path, fmt: str, what: str, config_hash: str) -> dict:
    """The checkpoint dict at ``path`` of format ``fmt`` written with ``config_hash``;
    CheckpointError naming the file when it is unreadable, of another format or another config."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable: {err}") from err
    if not isinstance(ckpt, dict) or ckpt.get("format") != fmt:
        raise CheckpointError(f"{path} is not a herd {what} checkpoint")
    if ckpt["config_hash"] != config_hash:
        raise CheckpointError(f"{path} was written with config hash {ckpt['config_hash']}, this config is "
                              f"{config_hash}: refusing to mix runs (use another --runs directory or seed)")
    return ckpt


def load_checkpoint(run: Path, cfg: TrainConfig) -> dict:
    ckpt = read_checkpoint(run / "checkpoint.pt", CHECKPOINT_FORMAT, "training", cfg.hash())
    files = [("replay", "replay.npz")]
    if cfg.demos.enabled and (run / "demos.npz").exists():  # absent: stopped while collecting, collect again
        files.append(("demos", "demos.npz"))
    for key, name in files:
        try:
            ckpt[key] = PrioritizedReplay.load(run / name)
        except Exception as err:
            raise CheckpointError(f"{key} file {run / name} is corrupt or unreadable: {err}") from err
    return ckpt


def evaluate_greedy(network: QNetwork, cfg: TrainConfig, meta: dict, episodes: int, seed0: int,
                    max_steps: int) -> dict:
    """Greedy success rate per training scenario on held-out seeds (in-process, batched sim)."""
    sim_cfg = cfg.sim.replace(episode={"violations": False, "max_steps": max_steps})
    out = {}
    for kind in cfg.env.scenarios:
        specs = [make_episode(kind, seed0 + i, sim_cfg) for i in range(episodes)]
        results, _ = run_episodes(specs, lambda: DQNController(network=network, meta=meta), sim_cfg)
        ok = [r.success for r in results]
        out[kind] = {"success": float(np.mean(ok)),
                     "steps": float(np.mean([r.steps for r in results if r.success])) if any(ok) else math.nan}
    return out


def snapshot_decisions(cfg: TrainConfig) -> list[int]:
    """The decision counts at which :func:`train` evaluates and keeps a snapshot on its way from 0
    to ``cfg.total_decisions`` (its loop: the count grows by ``n_envs``; an evaluation is due at
    the first count at or past each multiple of ``eval_every``; one more at 0 after pre-training)."""
    if not cfg.eval_every:
        return []
    out = [0] if cfg.demos.enabled and cfg.demos.pretrain_updates > 0 else []
    decisions, next_eval = 0, cfg.eval_every
    while decisions < cfg.total_decisions:
        decisions += cfg.n_envs
        if decisions >= next_eval:
            next_eval += cfg.eval_every
            out.append(decisions)
    return out


def snapshot_path(run: Path, decisions: int) -> Path:
    return Path(run) / SNAPSHOT_DIR / f"model_{decisions:09d}.pt"


def model_meta(cfg: TrainConfig, network: QNetwork) -> dict:
    """What a model file of this run would carry, for the in-process greedy evaluations."""
    return {**meta_objects(env_meta(cfg.env)), "network": network.config}


def network_config(cfg: TrainConfig) -> dict:
    """The Q-network's constructor config: one output per action of the regime's action space."""
    return {"n_actions": cfg.env.n_actions}


def _read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def plot_curves(run: Path) -> None:
    """learning_curve.png: episode returns, training and greedy success rates vs decisions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _read_csv(run / "train.csv")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    if rows:
        d = np.array([float(r["decisions"]) for r in rows])
        ret = np.array([float(r["return"]) for r in rows])
        succ = np.array([r["status"] == "success" for r in rows], dtype=float)
        w = max(1, len(ret) // 50)
        axes[0].plot(d, ret, ".", alpha=0.2, color="grey")
        axes[0].plot(d[w - 1:], np.convolve(ret, np.ones(w) / w, mode="valid"), color="black")
        axes[1].plot(d[w - 1:], np.convolve(succ, np.ones(w) / w, mode="valid"), label="training episodes")
    axes[0].set_xlabel("decisions")
    axes[0].set_ylabel("episode return")
    evals = _read_csv(run / "eval.csv")
    if evals:
        d = [float(r["decisions"]) for r in evals]
        for key in evals[0]:
            if key.endswith("_success"):
                axes[1].plot(d, [float(r[key]) for r in evals], "o-", label=f"greedy {key[:-8]}")
    axes[1].set_xlabel("decisions")
    axes[1].set_ylabel("success rate")
    axes[1].set_ylim(-0.02, 1.02)
    if axes[1].get_legend_handles_labels()[0]:  # nothing to label before a run's first point
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(run / "learning_curve.png", dpi=90)
    plt.close(fig)


def _demo_replay_config(cfg: TrainConfig):
    """The demonstration buffer: the replay's settings, sized to hold every demonstration."""
    return dataclasses.replace(cfg.replay, capacity=cfg.demos.decisions)


def _collect(cfg: TrainConfig, log) -> PrioritizedReplay:
    demos = PrioritizedReplay(_demo_replay_config(cfg), rng=np.random.default_rng(np.random.SeedSequence([cfg.seed, 29])))
    t0 = time.monotonic()
    env = HerdVecEnv(cfg.n_envs, cfg.sim, cfg.env, seed=cfg.seed + cfg.demos.seed_offset)
    statuses = collect_demos(env, cfg.demos.expert, cfg.demos.decisions, demos, log, cfg.demos.expert_params)
    log(f"  {len(demos):,} demonstrations of snapped '{cfg.demos.expert}' in {time.monotonic() - t0:.0f} s; "
        f"finished episodes: {statuses}")
    return demos


def _initialise_from(learner: Learner, cfg: TrainConfig, log) -> None:
    """Fine-tuning: copy ``cfg.init_model``'s weights into the online and target networks; a
    model of another network or observation is refused (ModelError naming the file)."""
    path = resolve_model_path(cfg.init_model)
    net, meta = load_model(path)
    if dict(net.config) != dict(learner.online.config):
        raise ModelError(f"init_model {path}: network {dict(net.config)} differs from the regime's "
                         f"{dict(learner.online.config)}")
    ours = meta_objects(env_meta(cfg.env))["env"]
    differ = {k: (meta["env"].get(k), ours[k]) for k in OBSERVATION_KEYS if meta["env"].get(k) != ours[k]}
    if differ:
        raise ModelError(f"init_model {path}: trained on other observations or actions than the regime's: "
                         + ", ".join(f"{k} {a!r} (model) vs {b!r} (regime)" for k, (a, b) in differ.items()))
    learner.online.load_state_dict(net.state_dict())
    learner.sync_target()
    log(f"  initialised from {path} ({meta.get('decisions', 0):,} decisions, config {meta.get('config_hash')})")


def train(cfg: TrainConfig, runs: Path, resume: bool = True, log=print) -> Path:
    torch.set_num_threads(cfg.threads)
    run = Path(runs) / cfg.run_name
    run.mkdir(parents=True, exist_ok=True)
    cfg_file = run / "config.yaml"
    learner = Learner(network_config(cfg), cfg.learner)
    replay = PrioritizedReplay(cfg.replay, rng=np.random.default_rng(np.random.SeedSequence([cfg.seed, 3])))
    demos: PrioritizedReplay | None = None
    act_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 5]))
    counters = {"decisions": 0, "updates": 0, "episodes": 0, "wall_s": 0.0, "next_eval": cfg.eval_every,
                "pretrain_updates": 0, "best_eval": -1.0}
    env_seed = cfg.seed
    if resume and (run / "checkpoint.pt").exists():
        ckpt = load_checkpoint(run, cfg)
        learner.load_state_dict(ckpt["learner"])
        replay = ckpt["replay"]
        demos = ckpt.get("demos")
        counters.update(ckpt["counters"])
        rngs = json.loads(ckpt["rngs"])
        act_rng.bit_generator.state = rngs["act"]
        torch.set_rng_state(ckpt["torch_rng"])
        env_seed = cfg.seed + 7919 * (counters["episodes"] + 1)  # fresh episodes after a resume
        log(f"resumed {run} at {counters['decisions']} decisions, {counters['updates']} updates")
    else:
        if cfg.init_model:
            _initialise_from(learner, cfg, log)
        cfg_file.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        for name in ("train.csv", "eval.csv", "demos.npz", "best_model.pt"):
            (run / name).unlink(missing_ok=True)
        for old in (run / SNAPSHOT_DIR).glob("model_*.pt"):  # a fresh run's snapshots are its own
            old.unlink()
    log(f"run {cfg.run_name}  config hash {cfg.hash()}")
    for k, v in [("n_envs", cfg.n_envs), ("decisions/update", cfg.decisions_per_update), ("batch", cfg.batch_size),
                 ("lr", cfg.learner.lr), ("gamma", cfg.learner.gamma), ("replay", cfg.replay.capacity),
                 ("epsilon", f"{cfg.epsilon.start}->{cfg.epsilon.mid}@{cfg.epsilon.mid_step}->"
                             f"{cfg.epsilon.end}@{cfg.epsilon.end_step}"), ("scenarios", cfg.env.scenarios),
                 ("max_steps", cfg.sim.episode.max_steps), ("sheep", cfg.sim.n_sheep),
                 ("demonstrations", f"{cfg.demos.decisions:,} of {cfg.demos.expert}, "
                                    f"{cfg.demos.pretrain_updates:,} pre-training updates, "
                                    f"{cfg.demos.batch_fraction:.0%} of batches" if cfg.demos.enabled else "none")]:
        log(f"  {k:>18}: {v}")

    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    old_handlers = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    meta = model_meta(cfg, learner.online)
    t0 = time.monotonic()
    wall0 = counters["wall_s"]
    last_ckpt = t0

    def checkpoint() -> None:
        counters["wall_s"] = wall0 + time.monotonic() - t0
        save_checkpoint(run, cfg, learner, replay, counters, {"act": act_rng}, demos)

    def evaluate_and_log() -> None:
        res = evaluate_greedy(learner.online, cfg, meta, cfg.eval_episodes, cfg.eval_seed, cfg.eval_max_steps)
        new = not (run / "eval.csv").exists()
        with open(run / "eval.csv", "a", newline="") as fh:
            w = csv.writer(fh)
            kinds = list(res)
            if new:
                w.writerow(["decisions"] + [f"{k}_success" for k in kinds] + [f"{k}_steps" for k in kinds])
            w.writerow([counters["decisions"]] + [res[k]["success"] for k in kinds] + [res[k]["steps"] for k in kinds])
        score = float(np.mean([v["success"] for v in res.values()]))
        log(f"  eval @ {counters['decisions']:,}: " + ", ".join(f"{k} {v['success']:.2f}" for k, v in res.items()))
        save_model(run / "model.pt", learner.online, cfg.env, cfg.to_dict(), cfg.hash(), counters["decisions"])
        # Every evaluated policy is kept: DQN's greedy policy swings between evaluations, and
        # `ros2 run herd_policy snapshots` re-scores or averages them on more seeds afterwards.
        save_model(snapshot_path(run, counters["decisions"]), learner.online, cfg.env,
                   cfg.to_dict(), cfg.hash(), counters["decisions"])
        if score > counters["best_eval"]:
            counters["best_eval"] = score
            save_model(run / "best_model.pt", learner.online, cfg.env, cfg.to_dict(), cfg.hash(), counters["decisions"])
            log(f"  best so far ({score:.3f}): {run / 'best_model.pt'}")

    train_csv = bar = None
    try:
        # -- demonstrations and pre-training (DQfD) ------------------------------------------
        if cfg.demos.enabled and demos is None:
            demos = _collect(cfg, log)
            checkpoint()
            last_ckpt = time.monotonic()
        if cfg.demos.enabled and counters["pretrain_updates"] < cfg.demos.pretrain_updates:
            tp, supervised, agree = time.monotonic(), [], []
            while counters["pretrain_updates"] < cfg.demos.pretrain_updates and not stop["flag"]:
                batch = demos.sample(cfg.batch_size, step=counters["decisions"])
                out = learner.update(mix(None, batch))
                demos.update_priorities(batch.indices, out["td"])
                counters["pretrain_updates"] += 1
                supervised.append(out["supervised"])
                if counters["pretrain_updates"] % 1000 == 0:
                    agree.append(expert_agreement(learner.q_values(batch.obs), batch.action))
                    log(f"  pre-training {counters['pretrain_updates']:,} / {cfg.demos.pretrain_updates:,}: "
                        f"supervised loss {np.mean(supervised[-1000:]):.3f}  expert agreement {agree[-1]:.2f}  "
                        f"{counters['pretrain_updates'] / (time.monotonic() - tp):.0f} updates/s")
                if time.monotonic() - last_ckpt > cfg.checkpoint_every_s:
                    checkpoint()
                    last_ckpt = time.monotonic()
            if counters["pretrain_updates"] >= cfg.demos.pretrain_updates and cfg.eval_every:
                evaluate_and_log()
                plot_curves(run)

        # -- acting and learning -----------------------------------------------------------
        env = HerdVecEnv(cfg.n_envs, cfg.sim, cfg.env, seed=env_seed)
        train_csv = open(run / "train.csv", "a", newline="")
        train_log = csv.writer(train_csv)
        if train_csv.tell() == 0:
            train_log.writerow(["decisions", "episode", "scenario", "seed", "status", "steps", "return", "epsilon"])
        n_demo = int(round(cfg.batch_size * cfg.demos.batch_fraction)) if cfg.demos.enabled else 0
        labeller = (ExpertLabeller(env, cfg.demos.expert, cfg.demos.expert_params)
                    if cfg.demos.enabled and cfg.demos.label_agent else None)
        obs = env.observation()
        t_loop = time.monotonic()
        last_print = t_loop
        start_decisions = counters["decisions"]
        timing = {"env": 0.0, "learn": 0.0}
        recent: list[float] = []
        losses: list[tuple[float, float]] = []  # (total, supervised) of the updates since the last print
        bar = progress_bar(cfg.total_decisions, unit="dec", initial=counters["decisions"], unit_scale=True)  # a terminal only
        while counters["decisions"] < cfg.total_decisions and not stop["flag"]:
            eps = cfg.epsilon(counters["decisions"])
            actions = learner.act(obs, eps, act_rng)
            te = time.perf_counter()
            labels = labeller.labels() if labeller is not None else None
            next_obs, reward, terminated, truncated, infos = env.step(actions)
            timing["env"] += time.perf_counter() - te
            stored_next = next_obs.copy()
            for i, info in enumerate(infos):
                if info:
                    stored_next[i] = info["final_observation"]
                    ep = info["episode"]
                    counters["episodes"] += 1
                    recent.append(1.0 if ep["status"] == "success" else 0.0)
                    train_log.writerow([counters["decisions"], counters["episodes"], ep["scenario"], ep["seed"],
                                        ep["status"], ep["steps"], f"{ep['return']:.3f}", f"{eps:.4f}"])
                    if labeller is not None:
                        labeller.start(i)
            replay.add(obs, actions, reward, stored_next, terminated, truncated, env_ids=np.arange(cfg.n_envs),
                       labels=labels)
            obs = next_obs
            counters["decisions"] += cfg.n_envs
            bar.update(cfg.n_envs)
            if counters["decisions"] >= cfg.learning_starts:
                tl = time.perf_counter()
                due = (counters["decisions"] - cfg.learning_starts) // cfg.decisions_per_update + 1 - counters["updates"]
                for _ in range(max(0, due)):
                    agent = replay.sample(cfg.batch_size - n_demo, step=counters["decisions"])
                    demo = demos.sample(n_demo, step=counters["decisions"]) if n_demo else None
                    out = learner.update(mix(agent, demo))
                    losses.append((out["loss"], out["supervised"]))
                    replay.update_priorities(agent.indices, out["td"][:len(agent.action)])
                    if demo is not None:
                        demos.update_priorities(demo.indices, out["td"][len(agent.action):])
                    counters["updates"] += 1
                timing["learn"] += time.perf_counter() - tl
            now = time.monotonic()
            if now - last_print > 30:
                rate = (counters["decisions"] - start_decisions) / (now - t_loop)
                log(f"[{counters['decisions']:>9,} / {cfg.total_decisions:,}] eps {eps:.3f}  episodes "
                    f"{counters['episodes']}  success(last 100) {np.mean(recent[-100:]) if recent else 0:.2f}  "
                    f"{rate:.0f} decisions/s  env {timing['env'] / (now - t_loop):.0%} learn "
                    f"{timing['learn'] / (now - t_loop):.0%}"
                    + (f"  loss {np.mean([v[0] for v in losses]):.3f}" if losses else "")
                    + (f" (supervised {np.mean([v[1] for v in losses]):.3f})" if losses and cfg.demos.enabled else ""))
                losses.clear()
                last_print = now
                train_csv.flush()
            if cfg.eval_every and counters["decisions"] >= counters["next_eval"]:
                counters["next_eval"] += cfg.eval_every
                train_csv.flush()
                evaluate_and_log()
                plot_curves(run)
            if now - last_ckpt > cfg.checkpoint_every_s:
                checkpoint()
                last_ckpt = now
                log(f"  checkpoint at {counters['decisions']:,} decisions")
    finally:
        if bar is not None:
            bar.close()
        if train_csv is not None:
            train_csv.close()
        checkpoint()
        save_model(run / "model.pt", learner.online, cfg.env, cfg.to_dict(), cfg.hash(), counters["decisions"])
        plot_curves(run)
        for s, h in old_handlers.items():
            signal.signal(s, h)
        log(f"stopped at {counters['decisions']:,} decisions ({counters['updates']:,} updates, "
            f"{counters['wall_s'] / 3600:.2f} h); checkpoint and model in {run}")
    return run


# -- recipes: a chain of runs and the ensemble that ends it -----------------------------------------

RECIPE_DECISIONS_PER_S = 150.0
"""Acting and learning rate of the DQfD regimes on 2 CPU cores (the shipped model's card), for
the plan's estimate of wall time."""
RECIPE_EVAL_S = 20.0
"""Wall seconds of one greedy evaluation (16 episodes per scene, up to 5,000 steps), ditto."""
RECIPE_UPDATE_S = 0.025
"""Wall seconds of one pre-training update (batch 32, bf16), ditto."""


def run_progress(run: Path, cfg: TrainConfig) -> int | None:
    """Decisions the run's checkpoint has reached (None: it has none); CheckpointError when the
    checkpoint was written with another config."""
    path = Path(run) / "checkpoint.pt"
    if not path.exists():
        return None
    return int(read_checkpoint(path, CHECKPOINT_FORMAT, "training", cfg.hash())["counters"]["decisions"])


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h"


def plan_recipe(recipe: Recipe, runs: Path, threads: int | None = None) -> list[dict]:
    """One row per stage (``stage``, ``config`` with its ``init_model`` under ``runs``, ``run``,
    ``snapshots`` it will keep, ``progress``, ``done``, ``ready``: its init snapshot exists,
    ``estimate_s``) after checking, before any training, that every stage's init snapshot is one
    its earlier stage keeps and, where that stage is complete, exists (ValueError naming the
    recipe and the stage otherwise)."""
    rows: dict[str, dict] = {}
    for st in recipe.stages:
        where = f"recipe {recipe.path}: stage {st.name!r}"
        init = ""
        if st.init_stage is not None:
            src = rows[st.init_stage]
            if st.init_snapshot not in src["snapshots"]:
                near = sorted(src["snapshots"], key=lambda d: (abs(d - st.init_snapshot), d))[:2]
                scfg = src["config"]
                raise ValueError(
                    f"{where}: init.snapshot {st.init_snapshot:,}: stage {st.init_stage!r} ({scfg.regime}: an "
                    f"evaluation every {scfg.eval_every:,} decisions over {scfg.n_envs} environments, to "
                    f"{scfg.total_decisions:,}) keeps no snapshot at that count; nearest: "
                    + ", ".join(f"{d:,}" for d in sorted(near)))
            init = str(snapshot_path(src["run"], st.init_snapshot))
            if src["done"] and not Path(init).is_file():
                raise ValueError(f"{where}: init snapshot {init} does not exist, although stage {st.init_stage!r} "
                                 f"is complete (was the run's snapshots folder cleared?)")
        overrides = {"init_model": init} | ({"threads": threads} if threads is not None else {})
        cfg = dataclasses.replace(st.config, **overrides)
        run = Path(runs) / cfg.run_name
        ready = not init or Path(init).is_file()
        try:
            progress = run_progress(run, cfg) if ready else None
        except CheckpointError as err:
            raise CheckpointError(f"{where}: {err}") from err
        snaps = snapshot_decisions(cfg)
        done = progress is not None and progress >= cfg.total_decisions
        at = progress or 0
        estimate = 0.0 if done else ((cfg.total_decisions - at) / RECIPE_DECISIONS_PER_S
                                     + sum(1 for d in snaps if d > at or (d == 0 and progress is None)) * RECIPE_EVAL_S)
        if not done and progress is None and cfg.demos.enabled:
            estimate += cfg.demos.decisions / RECIPE_DECISIONS_PER_S + cfg.demos.pretrain_updates * RECIPE_UPDATE_S
        rows[st.name] = {"stage": st, "config": cfg, "run": run, "snapshots": snaps, "progress": progress,
                         "done": done, "ready": ready, "estimate_s": estimate}
    return list(rows.values())


def _ensemble_out(recipe: Recipe, runs: Path) -> Path | None:
    if recipe.ensemble is None:
        return None
    out = Path(recipe.ensemble.out)
    return out if out.is_absolute() else Path(runs) / out


def print_plan(recipe: Recipe, rows: list[dict], runs: Path, log=print) -> None:
    log(f"recipe {recipe.path}: {len(rows)} stage(s)" + (" and an ensemble" if recipe.ensemble else "")
        + f", runs under {runs}/")
    for i, r in enumerate(rows, 1):
        st, cfg = r["stage"], r["config"]
        start = f"from {st.init_stage}'s {st.init_snapshot:,} snapshot" if st.init_stage else "from scratch"
        if r["done"]:
            state = f"done ({r['progress']:,})"
        elif r["progress"] is not None:
            state = f"resumes at {r['progress']:,}"
        else:
            state = "new" if r["ready"] else f"after {st.init_stage}"
        config_hash = cfg.hash() if r["ready"] else f"(with {st.init_stage}'s snapshot)"
        log(f"  {i}. {st.name}: {cfg.regime} {start} to {cfg.total_decisions:,} decisions; {state}; "
            f"~{_hours(r['estimate_s'])}; hash {config_hash}; {r['run']}")
    out = _ensemble_out(recipe, runs)
    if out is not None:
        e = recipe.ensemble
        log(f"  ensemble: the {e.top} best snapshots of {e.stage} by the trainer's evaluations"
            + (f" from {e.from_decisions:,} decisions" if e.from_decisions else "")
            + f" -> {out}" + (" (exists, kept)" if out.is_file() else ""))
    total = sum(r["estimate_s"] for r in rows)
    log(f"  estimated wall time left: {_hours(total)} (at ~{RECIPE_DECISIONS_PER_S:.0f} decisions/s and "
        f"~{RECIPE_EVAL_S:.0f} s per evaluation, 2 CPU cores)")


def run_recipe(recipe: Recipe | str, runs: Path, threads: int | None = None, plan_only: bool = False,
               log=print) -> int:
    """Run a recipe's stages in order and build its ensemble: a stage whose run reached its total
    is skipped, an interrupted one resumes from its checkpoint, an existing ensemble file is kept.
    Returns 0 when everything is done (or ``plan_only``), 1 when a stage was interrupted."""
    if isinstance(recipe, str):
        recipe = load_recipe(recipe)
    runs = Path(runs)
    rows = plan_recipe(recipe, runs, threads)
    print_plan(recipe, rows, runs, log)
    if plan_only:
        return 0
    for r in rows:
        st, cfg, run = r["stage"], r["config"], r["run"]
        if cfg.init_model and not Path(cfg.init_model).is_file():
            raise ValueError(f"recipe {recipe.path}: stage {st.name!r}: init snapshot {cfg.init_model} does not "
                             f"exist after stage {st.init_stage!r}")
        progress = run_progress(run, cfg)
        if progress is not None and progress >= cfg.total_decisions:
            log(f"recipe: stage {st.name} ({cfg.run_name}) is done at {progress:,} decisions: skipped")
            continue
        log(f"recipe: stage {st.name}: {cfg.regime}" + (f" from {cfg.init_model}" if cfg.init_model else ""))
        train(cfg, runs, log=log)
        progress = run_progress(run, cfg) or 0
        if progress < cfg.total_decisions:
            log(f"recipe: stage {st.name} stopped at {progress:,} of {cfg.total_decisions:,} decisions; "
                f"run the same command again to resume")
            return 1
    out = _ensemble_out(recipe, runs)
    if out is not None:
        if out.is_file():
            log(f"recipe: ensemble {out} exists: kept")
        else:
            from herd_policy.model import save_ensemble
            from herd_policy.snapshots import top_by_training_eval

            e = recipe.ensemble
            src = next(r for r in rows if r["stage"].name == e.stage)
            members = top_by_training_eval(src["run"], e.top, e.from_decisions)
            save_ensemble(out, members)
            log(f"recipe: wrote {out}: mean Q of {len(members)} snapshots of {e.stage}: "
                + ", ".join(m.name for m in members))
    log("recipe: done")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None,
                    help="regime name (share/herd_policy/config/train_<name>.yaml) or a YAML path (default: filter)")
    ap.add_argument("--recipe", default=None,
                    help="run a recipe instead: `default` (the shipped model's chain, recipe_default.yaml) or a "
                         "YAML path; resumable, completed stages are skipped")
    ap.add_argument("--plan", action="store_true", help="with --recipe: print the plan (stages, totals, hashes, "
                                                        "estimated time) and stop")
    ap.add_argument("--runs", default="runs", help="directory of runs (default: ./runs)")
    ap.add_argument("--seed", type=int, default=None, help="override the config's seed")
    ap.add_argument("--total-decisions", type=int, default=None, help="override the stopping point")
    ap.add_argument("--init-model", default=None,
                    help="override the config's init_model: fine-tune from this model file (its sha256 enters the hash)")
    ap.add_argument("--threads", type=int, default=None, help="override torch threads (1 on a busy machine)")
    ap.add_argument("--fresh", action="store_true", help="start over even if a checkpoint exists")
    args = ap.parse_args(argv)
    try:
        if args.recipe is not None:
            clash = [f"--{k.replace('_', '-')}" for k in ("config", "seed", "total_decisions", "init_model")
                     if getattr(args, k) is not None] + (["--fresh"] if args.fresh else [])
            if clash:
                raise ValueError(f"--recipe takes its regimes, totals and init models from the recipe; drop {clash}")
            return run_recipe(args.recipe, Path(args.runs), threads=args.threads, plan_only=args.plan)
        if args.plan:
            raise ValueError("--plan goes with --recipe")
        cfg = load_train_config(args.config or "filter", seed=args.seed, total_decisions=args.total_decisions,
                                init_model=args.init_model, threads=args.threads)
        train(cfg, Path(args.runs), resume=not args.fresh)
    except (ValueError, OSError) as err:
        print(f"train: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
