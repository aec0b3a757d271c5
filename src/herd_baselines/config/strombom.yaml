# Strombom et al. 2014 (herd_baselines.strombom), published defaults mapped to px (see its docstring).
# Every key is optional (missing = the default shown); unknown keys and out-of-range values are rejected.
# ``arrive``: the force that moves the shepherd ``arrive_gain`` of the way to its target within
# one decision (exact for the simulator's damped point mass, clipped to max force), so it stops at
# the target; ``direct``: the paper's ``max_force * unit(target - p)``, which at the 5-step action
# hold overshoots a fixed target by ~8 px and oscillates around it.
steering: "arrive"
# Fraction (0, 1] of the remaining distance to cover per decision with ``arrive``.
arrive_gain: 0.85
# Where the milestones M1/M2 come from: ``planner`` = herd_planner's OMPL PRM and geodesic field
# (the paper's roadmap), ``lattice`` = this package's lattice roadmap (navigation.py). The
# shepherd's own routing always uses the lattice roadmap.
roadmap: "planner"
# px between the nodes of the lattice roadmap (navigation.py).
roadmap_spacing: 5.0
# px: a roadmap node needs this much free space around it.
node_clearance: 2.0
# px: free space along roadmap edges and along straight shepherd moves.
edge_clearance: 1.5
# px: roadmap edges closer than this to an obstacle cost up to ``clearance_cost`` x more, so flock
# paths keep away from corners.
preferred_clearance: 8.0
# Extra relative edge cost at zero clearance (0 = shortest paths).
clearance_cost: 1.0
# px: agent interaction distance, mapped to the boids' rest spacing (10-13 px); gives the drive
# offset r_a sqrt(N), the collect offset r_a and the flock-spread threshold f(N) = r_a N^(2/3).
r_a: 10.0
# px: the shepherd stands still this close to any sheep. Published 3 r_a = 6, i.e. 6/65 of the
# agents' shepherd-detection range r_s; scaled to the 25 px fear radius: 2.3 px.
standstill_distance: 2.3
# delta_s / delta: shepherd speed as a multiple of the sheep speed cap (published 1.5).
speed_ratio: 1.5
# e: weight of a random unit vector added to the shepherd's heading (published 0.3).
noise: 0.3
# Drive towards the roadmap milestone M1 instead of straight at the goal (not in the original,
# which has no obstacles); the shepherd itself always routes around obstacles.
use_milestones: false
# px, as for the rules (only with use_milestones).
milestone_distance: null  # px; null = the planner's (herd_planner planner.yaml, 25 px = 5 m)
