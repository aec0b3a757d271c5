# herd_policy.fallback.FallbackParams: when a rule relieves the DQN (the policy node's
# `fallback` parameter, `evaluate --controller dqn-fallback`). Units: px and decisions (5 steps).
# These are the defaults; a test keeps them equal.
rule: simple            # the rule that takes over
recovery_model: ""      # a DQN model file that takes over instead of the rule ("" = the rule)
enter_radius: 30.0      # px: flock radius past which the rule acts (training's termination limit)
enter_distance: 60.0    # px: shepherd distance to the flock centre past which the rule acts
exit_radius: 25.0       # px: the DQN acts again once the radius is at most this ...
exit_distance: 50.0     # px: ... and the distance at most this (the penalty thresholds)
stall_decisions: 50     # DQN decisions without stall_progress of geodesic progress -> the rule (0: off)
stall_progress: 5.0     # px (1 m) of geodesic progress of the flock centre that counts
