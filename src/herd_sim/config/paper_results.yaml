# The paper's numbers (Zhi & Lien 2021), read from the authors' charts (+-0.02), as
# ../shared/paper/FACTS.md "Results to beat" gives them. Keyed like herd_sim.experiments'
# summary: experiment -> scenario -> controller -> {x value: success rate}; `learned` is the
# paper's DQN (our `dqn`). Times in steps, paths in metres, where the paper reports them.
success:
  filter-fear:
    filter-0:
      simple: {5.0: 0.21, 15.0: 0.13, 25.0: 0.10}
      complex: {5.0: 0.59, 15.0: 0.35, 25.0: 0.29}
      learned: {5.0: 0.83, 15.0: 0.74, 25.0: 0.46}
    filter-1:
      simple: {15.0: 0.36}
      complex: {15.0: 0.60}
      learned: {15.0: 0.96}
  fences-3-gaps:
    fences-3:
      simple: {1: 0.68, 2: 0.49, 3: 0.39}
      complex: {1: 0.59, 2: 0.60, 3: 0.50}
      learned: {1: 0.69, 2: 0.66, 3: 0.69}
  fences-4-gaps:
    fences-4:
      simple: {1: 0.63, 2: 0.48, 3: 0.29, 4: 0.19}
      complex: {1: 0.52, 2: 0.50, 3: 0.37, 4: 0.43}
      learned: {1: 0.69, 2: 0.60, 3: 0.54, 4: 0.50}
  fences-4-fixed-fear:
    fences-4-fixed:
      simple: {15.0: 0.06}
      complex: {15.0: 0.37}
      learned: {15.0: 0.46}
# filter-0 at fear 15: completion time of the successful runs and shepherd path of the successes.
time_success:
  filter-fear:
    filter-0:
      simple: {15.0: 2520}
      complex: {15.0: 1980}
      learned: {15.0: 1100}
path_success_m:
  filter-fear:
    filter-0:
      simple: {15.0: 240}
      complex: {15.0: 355}
      learned: {15.0: 118}
