# herd simulator configuration (herd_sim.params.SimConfig). Units: px (250 x 250 world,
# 1 m = 5 px), s, px/s; forces in the group simulator's force units. These are the defaults;
# a test keeps this file equal to the dataclass defaults.
n_sheep: 3
world:
  size: 250.0        # px
  px_per_m: 5.0
  dt: 0.05           # s per simulation step
  clearance: 1.0     # px kept between agents and obstacles/walls
sheep:
  mass: 5.0
  damping: 1.0       # -d v, v in m/s (outside the force budget)
  max_force: 30.0    # budget: fear, obstacle, separation, alignment, cohesion in that order
  max_speed: 12.5    # px/s (2.5 m/s)
  view_radius: 25.0  # px (5 m), 360 deg
  separation: 1.0
  alignment: 3.0
  cohesion: 5.0
  fear: 15.0
  obstacle: 10.0
  restitution: 0.1
shepherd:
  mass: 0.2
  damping: 1.0
  max_force: 15.0    # terminal speed 15 m/s = 75 px/s
  restitution: 0.1
episode:
  max_steps: 5000
  frame_skip: 5
  violations: false
  flock_radius_penalty: 25.0
  flock_radius_limit: 30.0
  shepherd_distance_penalty: 50.0
  shepherd_distance_limit: 60.0
  violation_patience: 0     # steps a crossed limit may last before a violation ends the episode
randomization:       # clipped Gaussians per episode; null keeps the sheep value
  separation: null
  alignment: null
  cohesion: null
  fear: null
