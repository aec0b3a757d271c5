# The complex rule (herd_baselines.complex_rule). Lengths px (1 m = 5 px), speeds px/s, angles deg, durations decisions.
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
# Travel around the flock (along tangents of the circle of radius R + safe_margin) when the
# straight line to the target would cross it.
safe_zone: true
# px added to R for the safe zone and for the stop-turn point (FACTS 2.5, read as 2.5 m).
safe_margin: 12.5
# deg: how far around the safe circle one waypoint leads when the shepherd is on it.
safe_step_deg: 45.0
# Stop a flock that runs the wrong way by going in front of it (FACTS (b)).
stop_turn: true
# deg: trigger when the flock's mean velocity is more than this off the push direction.
stop_turn_angle_deg: 45.0
# px: only for compact groups, R <= this (FACTS 6, read as 6 m).
stop_turn_max_radius: 30.0
# px/s: the flock counts as heading somewhere only above this mean speed (max 12.5).
stop_turn_min_speed: 3.0
# px/s: the stop-turn ends once the flock's mean speed falls below this (stopped).
stop_turn_release_speed: 1.5
# Longest stop-turn in decisions (10 s), then normal steering resumes.
stop_turn_max_decisions: 40
# Decisions after a stop-turn during which none starts (steer from the new side first).
stop_turn_cooldown: 8
# false: a memoryless stop-turn, decided afresh at every decision from the trigger's test alone
# (no duration, release, cooldown or stored direction).
stop_turn_memory: true
# Optional (c): swing the steering point by +-swing_angle_deg about C.
swing: false
swing_angle_deg: 60.0
# Decisions on each side of a swing.
swing_period: 8
# Optional (c): close to M1, already aim part-way at M2 (turn the flock before the corner).
preventive_turn: false
# px: start blending the push direction towards M2 when C is this close to M1.
preventive_distance: 40.0
