# DAgger regime "filter-pixels-d4": "filter-pixels" (below) with three changes, after its first
# six rounds (docs/results/dagger_filter.md): the network fit the learner's own states badly
# (agreement with the expert on a new round's states fell from 0.42 to 0.20, and to 0.48 on a
# round's states even after training on them). So: every training row is turned or mirrored by a
# random symmetry of the square with its label (augment: eight views of each state); the expert
# keeps driving longer (beta 0.8^r instead of 0.5^r: round 5 follows it a third of the time, so
# rounds keep visiting the states near its trajectories that recovery needs); 3,000 updates per
# round instead of 2,000. Held-out evaluation every second round (it costs ~50 s).
#
# DAgger regime "filter-pixels" (ros2 run herd_policy dagger --config filter-pixels): the
# Q-network trained as a classifier of the snapped complex rule's action (0.995 / 0.995 on the
# filter scenes in the DQN's action space), on the states the network itself visits.
# Why pixels: the complex rule acts on the individual sheep (the largest group when collecting,
# the flock's velocity for stop-turns); with 3 sheep drawn as 3 x 3 px the local view shows them,
# while the circle shows only the centre and radius.
# Rollouts run as evaluation does: fear 15, violations do not end an episode, 5,000-step limit.
# Units: decisions (one action of one environment, 5 steps), updates (one Adam step).
regime: filter-pixels-d4
seed: 0
rounds: 30
n_envs: 16
expert: complex
first_round_decisions: 48000
round_decisions: 16000
beta_decay: 0.8
first_round_updates: 4000
round_updates: 3000
batch_size: 128
lr: 0.00025
grad_clip: 10.0
label_smoothing: 0.0
augment: true
bf16: true
channels_last: true
eval_every_rounds: 2
eval_episodes: 16
eval_max_steps: 5000
eval_seed: 1000000
threads: 2
sim:
  n_sheep: 3
  episode: {max_steps: 5000, frame_skip: 5, violations: false}
  randomization:
    separation: {low: 0.5, high: 1.5}
    alignment: {low: 2.0, high: 4.0}
    cohesion: {low: 3.0, high: 7.0}
    fear: null
env:
  scenarios: [filter-0, filter-1]
  sheep_mode: pixels
