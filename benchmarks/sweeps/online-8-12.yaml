# The online learner on the ten generated 8-12-task products (task counts spread over the
# range, the modes alternating) x 3 training seeds, with its own defaults (no recipe), two
# runs at a time (docs/results.md, "The online learner"):
#   hrcd sweep benchmarks/sweeps/online-8-12.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
algos: [pqn-qmix]
seeds: 3
seconds: 120
