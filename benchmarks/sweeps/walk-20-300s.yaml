# Pure RL on the five 20-task DAG products with the walking shaped and a cut charged, with
# and without rewards in units of J* (reward_scale 100), 5-minute runs, two at a time
# (docs/results.md, "One recipe from 8 to 40 tasks"):
#   hrcd sweep benchmarks/sweeps/walk-20-300s.yaml --engine local --jobs 2
products:
  - generate: {tasks: 20, mode: dag, seeds: 5}
seeds: 1
seconds: 300
configs:
  walk: {shaping_walk: 1, timeout_charge: true, plan_samples: 64}
  scaled: {shaping_walk: 1, timeout_charge: true, plan_samples: 64, reward_scale: 100}
