# Learning from the solver's demonstrations (not pure RL) on the ten generated 8-12-task
# products x 3 training seeds, two at a time (docs/results.md, "Learning from the solver's
# demonstrations"); `recipe` is the setting `--recipe demonstrations` gives:
#   hrcd sweep benchmarks/sweeps/generated-8-12-demonstrations.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
seeds: 3
seconds: 600
configs:
  replay64: {demonstrations: 64}
  margin: {demonstrations: 64, demonstration_margin: 2}
  samples64: {demonstrations: 64, plan_samples: 64}
  recipe:
    demonstrations: 64
    demonstration_margin: 2
    reward_scale: 100
    epsilon_start: 0.05
    shaping_walk: 1
    timeout_charge: true
    plan_samples: 64
