"""Strombom et al. 2014, "Solving the shepherding problem": the driving / collecting shepherd.

Per decision, with G the sheep's centre of mass and N the number of sheep:

- if the shepherd is within ``standstill_distance`` of any sheep, it stands still;
- else if every sheep is within ``f(N) = r_a N^(2/3)`` of G, it **drives**: it heads for
  ``G + r_a sqrt(N) unit(G - goal)`` (behind the flock as seen from the goal, or from the
  roadmap milestone M1 with ``use_milestones``);
- else it **collects**: it heads for ``A_far + r_a unit(A_far - G)``, just behind the sheep
  farthest from G;

moving at ``speed_ratio x`` the sheep speed cap, its heading perturbed by ``noise x`` a random
unit vector (the published e; drawn from the controller's seeded Generator).

Mapping of the published defaults (r_s 65, r_a 2, rho_a 2, c 1.05, rho_s 1, h 0.5, e 0.3,
delta 1, delta_s 1.5) to this simulator. The published ratio r_s / r_a = 32.5 (agents notice the
shepherd from 32 inter-agent distances away) cannot be kept: here the fear radius is 25 px and
the boids' rest spacing 10-13 px (ratio ~2.5). So each length is scaled with what it measures:

| published | here | why |
|---|---|---|
| r_a = 2 (flock geometry) | ``r_a`` = 10 px | the agents' interaction distance = the boids' rest spacing; f(3) = 20.8 px then separates a connected flock (radius ~7 px) from a straggler out of view (> 25 px from its mates), the drive point lies 17 px behind G, inside the fear radius of the rear sheep |
| stand still within 3 r_a = 6 (6/65 of r_s) | ``standstill_distance`` = 2.3 px (6/65 of the 25 px fear radius) | keeps its purpose (do not walk into the flock) while staying inside the fear radius; the literal 30 px lies outside it: the shepherd would freeze where no sheep feels it (measured: 33 % success in open fields, against 97-100 % with 2.3 px) |
| delta_s / delta = 1.5 | ``speed_ratio`` 1.5 x 12.5 px/s = 18.75 px/s | the sheep speed cap plays delta |
| e = 0.3 | ``noise`` 0.3 | heading noise of the shepherd |
| r_s, rho_a, c, rho_s, h, delta | - | parameters of the agents' model; the sheep here are the simulator's boids |

The original has no obstacles; here the shepherd itself routes around them like the rules do
(straight when free, else along the roadmap), and ``use_milestones`` (off by default) lets it
drive towards M1 instead of straight at the goal.
"""

from __future__ import annotations

import numpy as np

from herd_sim.control import Observation
from herd_baselines.base import Plan, RuleController
from herd_baselines.params import StrombomParams
from herd_baselines.steering import unit


class Strombom(RuleController):
    """Strombom's shepherd; parameters :class:`~herd_baselines.params.StrombomParams`."""

    name = "strombom"
    Params = StrombomParams

    @property
    def uses_milestones(self) -> bool:
        return bool(self.params.use_milestones)

    def plan(self, obs: Observation) -> Plan:
        p = self.params
        sheep = obs.sheep_pos
        n = sheep.shape[0]
        centre = np.add.reduce(sheep, axis=0) / n  # the mean, as np.mean computes it
        speed = p.speed_ratio * self.cfg.sheep.max_speed
        noise = None
        if p.noise > 0.0:
            a = self.rng.uniform(0.0, 2.0 * np.pi)
            noise = p.noise * np.array([np.cos(a), np.sin(a)])
        nearest = float(np.hypot(*(sheep - obs.shepherd_pos).T).min())
        if nearest < p.standstill_distance:
            return Plan(obs.shepherd_pos.copy(), "stand", hold=True)
        spread = np.hypot(*(sheep - centre).T)
        if (spread <= p.r_a * n ** (2.0 / 3.0)).all():
            aim = obs.goal
            if p.use_milestones:
                aim, _ = self.roadmap.milestones(centre, obs.goal, p.milestone_distance)
            away = unit(centre - aim, unit(centre - obs.goal, np.array([1.0, 0.0])))
            target = self.space.pull_free(centre + p.r_a * np.sqrt(n) * away, centre, p.edge_clearance)
            return Plan(target, "drive", speed=speed, noise=noise)
        far = sheep[int(np.argmax(spread))]
        target = self.space.pull_free(far + p.r_a * unit(far - centre), far, p.edge_clearance)
        return Plan(target, "collect", speed=speed, noise=noise)
