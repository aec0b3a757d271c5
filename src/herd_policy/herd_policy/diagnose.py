"""Why a trained model fails: its agreement with the expert along its own trajectories, and the
state of the flock when it does.

``diagnose --model filter-dqfd-patience-ensemble.pt --scenario filter-0,filter-1 --episodes 16 --seed 0``

Runs the model greedily on evaluation episodes (the evaluation's settings: fear fixed, no
violations, ``--max-steps``) and, at every decision, asks the snapped expert rule
(``herd_policy.expert.SnappedRule``, which the DQfD regimes imitate) what it would do in
the same state, without acting on it. Prints:

- per episode: status, steps, the share of decisions with the flock radius (largest sheep
  distance to the flock centre) over training's termination limit (30 px), and with the
  shepherd over its limit (60 px) from the centre, and the final radius: a split flock and a lost flock are
  the two ways an episode times out;
- the model's agreement with the expert (same action; same or a neighbouring direction) by
  flock radius, over all decisions.

The expert keeps its own state (groups, stop-turn phase) along the model's trajectory, as the
DAgger labeller of training does.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

import numpy as np

def radius_bins(episode=None) -> tuple[float, ...]:
    """Flock-radius bins of the agreement table, px: 0, 10, 20, then the episode's penalty and
    termination radii (``herd_sim.params.EpisodeParams``: 25 / 30 by default)."""
    from herd_sim.params import EpisodeParams

    ep = episode or EpisodeParams()
    return (0.0, 10.0, 20.0, ep.flock_radius_penalty, ep.flock_radius_limit, np.inf)


@dataclass(frozen=True)
class Decision:
    """One decision of the model: the flock's state and both actions."""

    episode: int
    radius: float  # px, largest sheep distance to the flock centre
    shepherd_distance: float  # px, shepherd to flock centre
    model_action: int
    expert_action: int


def trace(model: str, scenario: str, seeds, cfg, expert: str = "complex"):
    """Run ``model`` on ``scenario`` with ``seeds``; returns (EpisodeResults, [Decision])."""
    from herd_policy.controller import DQNController
    from herd_policy.expert import SnappedRule
    from herd_sim.control import HerdSim, observe
    from herd_sim.episode import make_episode

    seeds = list(seeds)
    episodes = [make_episode(scenario, s, cfg) for s in seeds]
    sim = HerdSim(episodes, cfg)
    models = [DQNController(model) for _ in episodes]
    experts = [SnappedRule(expert) for _ in episodes]
    for m, x, e in zip(models, experts, episodes):
        m.reset(e.scene.world, cfg, e.seed)
        x.reset(e.scene.world, cfg, e.seed)
    force = np.zeros((sim.batch, 2))
    decisions = []
    while not sim.done.all():
        for i in np.flatnonzero(~sim.done):
            obs = observe(sim, i)
            force[i] = models[i].act(obs)
            sheep = sim.state.sheep_pos[i]
            centre = sheep.mean(axis=0)
            decisions.append(Decision(int(i), float(np.linalg.norm(sheep - centre, axis=1).max()),
                                      float(np.linalg.norm(sim.state.shepherd_pos[i] - centre)),
                                      int(np.argmax(models[i].last_q)), experts[i].rule_action(obs)))
        sim.step(force)
    return sim.results(), decisions


def agreement_table(decisions, n_actions: int = 8, bins=None) -> list[dict]:
    """Per flock-radius bin: share of the decisions, exact agreement, agreement within one
    direction (actions are ``n_actions`` directions around the circle). Empty bins are left out;
    ``bins`` default: :func:`radius_bins` of the default episode."""
    if not decisions:
        return []
    bins = radius_bins() if bins is None else bins
    radius = np.array([d.radius for d in decisions])
    model = np.array([d.model_action for d in decisions])
    expert = np.array([d.expert_action for d in decisions])
    off = np.abs((model - expert + n_actions // 2) % n_actions - n_actions // 2)  # directions apart
    rows = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = (radius >= lo) & (radius < hi)
        if m.any():
            rows.append({"radius_px": [float(lo), float(hi)], "share": float(m.mean()),
                         "agreement": float(np.mean(off[m] == 0)), "within_one": float(np.mean(off[m] <= 1))})
    return rows


def episode_modes(results, decisions, radius_limit: float, distance_limit: float) -> list[dict]:
    """Per episode: status, steps, share of decisions with the flock split (radius over
    ``radius_limit``, px) or lost (shepherd over ``distance_limit`` px from its centre), final
    radius. The limits are training's termination limits (``EpisodeParams``: 30 / 60 px)."""
    out = []
    for i, r in enumerate(results):
        mine = [d for d in decisions if d.episode == i]
        radius = np.array([d.radius for d in mine])
        dist = np.array([d.shepherd_distance for d in mine])
        out.append({"seed": r.seed, "status": r.status, "steps": r.steps,
                    "split_share": float(np.mean(radius > radius_limit)) if mine else 0.0,
                    "lost_share": float(np.mean(dist > distance_limit)) if mine else 0.0,
                    "final_radius_px": float(radius[-1]) if mine else float("nan")})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="model file, or a shipped model's name")
    ap.add_argument("--scenario", default="filter-0,filter-1", help="comma-separated scenario kinds")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0, help="first seed (episode i uses seed + i)")
    ap.add_argument("--max-steps", type=int, default=None, help="step limit (default: the sim config's, 5000)")
    ap.add_argument("--fear", type=float, default=None, help="fixed fear (default: the sim config's, 15)")
    ap.add_argument("--expert", default="complex", help="rule whose snapped action is compared")
    ap.add_argument("--json", help="write the tables to this file")
    args = ap.parse_args(argv)
    if args.episodes < 1 or (args.max_steps is not None and args.max_steps < 1):
        ap.error("--episodes and --max-steps must be positive")

    from herd_sim.evaluate import build_config
    from herd_policy.model import ModelError, load_model, resolve_model_path

    try:
        model = str(resolve_model_path(args.model))
        load_model(model)  # a missing or corrupt file fails here, with its name
    except ModelError as err:
        print(f"diagnose: {err}", file=sys.stderr)
        return 2
    cfg = build_config(args.max_steps, args.fear)
    report = {"model": model, "scenarios": {}}
    for scenario in args.scenario.split(","):
        results, decisions = trace(model, scenario, range(args.seed, args.seed + args.episodes), cfg, args.expert)
        modes = episode_modes(results, decisions, cfg.episode.flock_radius_limit, cfg.episode.shepherd_distance_limit)
        table = agreement_table(decisions, bins=radius_bins(cfg.episode))
        report["scenarios"][scenario] = {"episodes": modes, "agreement": table,
                                         "success": float(np.mean([r.success for r in results]))}
        print(f"{scenario}: success {report['scenarios'][scenario]['success']:.2f} over {len(results)} episodes")
        for m in modes:
            print(f"  seed {m['seed']:>6}: {m['status']:<8} {m['steps']:>5} steps  flock split {m['split_share']:.2f}"
                  f"  shepherd lost {m['lost_share']:.2f}  final radius {m['final_radius_px']:.1f} px")
        print(f"  agreement with snapped '{args.expert}' ({len(decisions):,} decisions):")
        for row in table:
            lo, hi = row["radius_px"]
            print(f"    flock radius {lo:>4.0f}-{hi:<4.0f} px: {row['share']:.2f} of decisions, same action "
                  f"{row['agreement']:.2f}, within one direction {row['within_one']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
