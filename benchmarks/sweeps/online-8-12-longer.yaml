# The online learner on the ten generated 8-12-task products x 3 training seeds with a
# larger episode budget: with the ε anneal that comes with it, and with the default's
# anneal, two runs at a time (docs/results.md, "The online learner"):
#   hrcd sweep benchmarks/sweeps/online-8-12-longer.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
algos: [pqn-qmix]
seeds: 3
seconds: 300
configs:
  longer: {budget_factor: 8.0}
  longer-short-anneal: {budget_factor: 8.0, epsilon_anneal_episodes: 6000}
