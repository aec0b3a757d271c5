# The simple rule (herd_baselines.simple_rule). Lengths px (1 m = 5 px), speeds px/s, angles deg, durations decisions.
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
# px: sheep closer than this are linked into one group; 0 = the sheep view radius of the SimConfig
# passed to ``reset`` (25 px by default).
link_radius: 0.0
# px: floor of the group radius R (FACTS ``R >= 2``, read as 2 m).
min_radius: 10.0
# px: M1 is the first roadmap path node farther than this from C (5 m); M2 the next node farther
# than this beyond M1.
milestone_distance: null  # px; null = the planner's (herd_planner planner.yaml, 25 px = 5 m)
# With several groups, push the group nearest the shepherd to the largest group's centre.
collect: true
# Link two sheep only when the segment between them is free (a wall splits a group).
line_of_sight: true
