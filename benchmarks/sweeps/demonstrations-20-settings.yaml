# Learning from the solver's demonstrations (not pure RL) on five 20-task products per mode
# x 3 training seeds, the settings that led to the demonstrations recipe, 10-minute runs
# (the margin's at half the default episode budget: 4,000 episodes), two at a time (docs/results.md, "Learning from the solver's
# demonstrations"):
#   hrcd sweep benchmarks/sweeps/demonstrations-20-settings.yaml --engine local --jobs 2
products:
  - generate: {tasks: 20, mode: dag, seeds: 5}
  - generate: {tasks: 20, mode: layered, seeds: 5}
seeds: 3
seconds: 600
configs:
  replay64: {demonstrations: 64}
  walk: {demonstrations: 64, shaping_walk: 1, timeout_charge: true}
  margin:
    demonstrations: 64
    shaping_walk: 1
    timeout_charge: true
    demonstration_margin: 2
    budget_factor: 0.5
    epsilon_anneal_episodes: 2000
    eval_interval: 16
  margin64:
    demonstrations: 64
    shaping_walk: 1
    timeout_charge: true
    demonstration_margin: 2
    budget_factor: 0.5
    epsilon_anneal_episodes: 2000
    eval_interval: 16
    plan_samples: 64
