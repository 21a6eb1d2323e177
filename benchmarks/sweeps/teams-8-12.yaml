# Pure RL with a team: the ten generated 8-12-task products in cells of 3-4 agents (product
# i in the i-th cell, cycling) x 3 training seeds, the defaults, 5-minute runs, two at a
# time (docs/results.md, "Learning with a team"):
#   hrcd sweep benchmarks/sweeps/teams-8-12.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12], teams: [1+2, 2+1, 1+3, 2+2]}
seeds: 3
seconds: 300
