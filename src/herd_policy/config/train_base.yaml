# The root of every training regime: the TrainConfig defaults, stated (their one home is the
# dataclass, herd_policy/train_config.py and the sections' classes; test_train.py keeps this file
# equal to them). A regime file names what it extends (`extends: filter`; absent: `base`) and
# states only what it changes, each change with its reason; resolution is a deep merge from here
# down (mappings merge key by key, any other value replaces). Not repeated here: the simulator's
# physics (herd_sim config/sim.yaml), the reward (herd_policy.reward.RewardParams), the action
# space (herd_policy.actions.ActionParams) and the sub-goal planner (herd_planner PlannerParams)
# keep their own packages' defaults. `--config base` trains the paper's plain double DQN.
# Units: decisions (one action choice of one environment, frame_skip simulation steps).
regime: base
seed: 0
total_decisions: 2000000
n_envs: 16
decisions_per_update: 4
batch_size: 32
learning_starts: 5000
eval_every: 50000
eval_episodes: 8
eval_max_steps: 5000
eval_seed: 1000000
checkpoint_every_s: 600.0
threads: 2
init_model: ""
sim:
  # Training episodes: violations end them (the paper's rule) and they run 6,000 steps.
  episode: {max_steps: 6000, violations: true}
env:
  scenarios: [filter-0, filter-1]
  sheep_mode: circle
  frame_stack: 4
  # The paper's actions (8 force directions) and view (centred on the shepherd); `steering` /
  # `flock` choose the steering-point actions and the flock-centred view (herd_policy.env).
  action_space: force
  view_centre: shepherd
  steering: {angles: 16, radius_offsets: [2.5, 6.0, 12.0, 20.0], angle_offset_deg: 0.0}
learner:
  lr: 0.0001
  gamma: 0.99
  adam_eps: 0.00015
  huber_delta: 1.0
  grad_clip: 10.0
  target_sync: 2000
  fused_adam: true
  channels_last: false
  compile: false
  bf16: false
  supervised: softmax
  temperature: 1.0
  margin_weight: 1.0
  seed: 0
replay:
  capacity: 20000
  stack: 4
  frame_shape: [84, 84]
  frame_reserve: null
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  beta_steps: 200000
  priority_eps: 0.000001
epsilon:
  start: 1.0
  mid: 0.5
  end: 0.02
  mid_step: 50000
  end_step: 200000
demos:
  expert: null
  decisions: 50000
  pretrain_updates: 20000
  batch_fraction: 0.25
  expert_params: {}
  label_agent: false
  seed_offset: 104729
