# herd_policy.fallback.FallbackParams: when a rule relieves the DQN (the policy node's
# `fallback` parameter, `evaluate --controller dqn-fallback`). Units: px and decisions (5 steps).
# These are the defaults; a test keeps them equal. The four thresholds are null: the episode's
# violation thresholds (herd_sim EpisodeParams, share/herd_sim/config/sim.yaml), their one home.
rule: simple            # the rule that takes over
enter_radius: null      # px: flock radius past which the rule acts (null: flock_radius_limit, 30)
enter_distance: null    # px: shepherd distance to the flock centre past which the rule acts (shepherd_distance_limit, 60)
exit_radius: null       # px: the DQN acts again once the radius is at most this ... (flock_radius_penalty, 25)
exit_distance: null     # px: ... and the distance at most this (shepherd_distance_penalty, 50)
stall_decisions: 50     # DQN decisions without stall_progress of geodesic progress -> the rule (0: off)
stall_progress: 5.0     # px (1 m) of geodesic progress of the flock centre that counts
