# Experiment suites of `ros2 run herd_sim experiments --suite NAME` (herd_sim.experiments).
# A suite is a list of experiments; an experiment runs every chosen controller on `runs` seeded
# episodes (seeds `seed`, `seed + 1`, ...) of each of its scenarios at each point of its sweep.
#   sheep:         behaviour coefficients fixed for the whole experiment (their randomization off)
#   randomization: coefficients drawn per episode, {low, high} (clipped Gaussian, sd = range / 4)
#   sweep:         one list per swept name, zipped point by point; a name is a scenario option
#                  (gaps, density) or a behaviour coefficient (fear, separation, cohesion, alignment)
#   x:             the swept name the figures put on their x axis
# Units: steps (max_steps), px (density is a probability per grid cell).
# The paper's test settings (../shared/paper/FACTS.md "The paper's settings", and the .tex):
# filter 500 runs per setting, 5,000-step limit, fear 5..25 with separation 1 / cohesion 5, and
# separation 0.5 -> 1.5 with cohesion 7.5 -> 2.5 at fear 15; perturbed 3- and 4-layer fences 100
# runs, 10,000-step limit, fear drawn in 13-17; the fixed 4-layer scene (four gaps) with the same
# two sweeps; random obstacles at densities 0..0.3 with a 4,000-step limit.
paper:
  seed: 0
  experiments:
    - name: filter-fear
      scenarios: [filter-0, filter-1]
      runs: 500
      max_steps: 5000
      sheep: {separation: 1.0, cohesion: 5.0}
      sweep: {fear: [5.0, 10.0, 15.0, 20.0, 25.0]}
      x: fear
    - name: filter-sepcoh
      scenarios: [filter-0, filter-1]
      runs: 500
      max_steps: 5000
      sheep: {fear: 15.0}
      sweep: {separation: [0.5, 0.75, 1.0, 1.25, 1.5], cohesion: [7.5, 6.25, 5.0, 3.75, 2.5]}
      x: separation
    - name: fences-3-gaps
      scenarios: [fences-3]
      runs: 100
      max_steps: 10000
      randomization: {fear: {low: 13.0, high: 17.0}}
      sweep: {gaps: [1, 2, 3]}
      x: gaps
    - name: fences-4-gaps
      scenarios: [fences-4]
      runs: 100
      max_steps: 10000
      randomization: {fear: {low: 13.0, high: 17.0}}
      sweep: {gaps: [1, 2, 3, 4]}
      x: gaps
    - name: fences-4-fixed-fear
      scenarios: [fences-4-fixed]
      runs: 100
      max_steps: 10000
      sheep: {separation: 1.0, cohesion: 5.0}
      sweep: {fear: [5.0, 10.0, 15.0, 20.0, 25.0]}
      x: fear
    - name: fences-4-fixed-sepcoh
      scenarios: [fences-4-fixed]
      runs: 100
      max_steps: 10000
      sheep: {fear: 15.0}
      sweep: {separation: [0.5, 0.75, 1.0, 1.25, 1.5], cohesion: [7.5, 6.25, 5.0, 3.75, 2.5]}
      x: separation
    - name: random-density
      scenarios: [random]
      runs: 100
      max_steps: 4000
      sheep: {fear: 15.0}
      sweep: {density: [0.0, 0.1, 0.2, 0.3]}
      x: density
# Beyond the paper (issue 27): flocks of 3, 8, 15 and 30 sheep on the filter (its test settings,
# fear 15) and the perturbed 3-layer fences (the follow-up's 8-sheep scene; fear drawn in 13-17).
flocks:
  seed: 0
  experiments:
    - name: filter-flock
      scenarios: [filter-0, filter-1]
      runs: 100
      max_steps: 5000
      sheep: {fear: 15.0}
      sweep: {n_sheep: [3, 8, 15, 30]}
      x: n_sheep
    - name: fences-3-flock
      scenarios: [fences-3]
      runs: 100
      max_steps: 10000
      randomization: {fear: {low: 13.0, high: 17.0}}
      sweep: {n_sheep: [3, 8, 15, 30]}
      x: n_sheep
flocks-quick:
  extends: flocks
  runs_scale: 0.1
# The same experiments with a tenth of the runs: a CI-sized check of the whole pipeline.
quick:
  extends: paper
  runs_scale: 0.1
