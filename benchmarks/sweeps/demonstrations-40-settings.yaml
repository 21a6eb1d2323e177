# Learning from the solver's demonstrations (not pure RL) on three 40-task DAG products x 3
# training seeds, the settings before the demonstrations recipe, 20-minute runs, two at a
# time (docs/results.md, "Learning from the solver's demonstrations"):
#   hrcd sweep benchmarks/sweeps/demonstrations-40-settings.yaml --engine local --jobs 2
products:
  - generate: {tasks: 40, mode: dag, seeds: 3}
seeds: 3
seconds: 1200
configs:
  walk: {demonstrations: 64, shaping_walk: 1, timeout_charge: true}
  margin64:
    demonstrations: 64
    shaping_walk: 1
    timeout_charge: true
    demonstration_margin: 2
    plan_samples: 64
