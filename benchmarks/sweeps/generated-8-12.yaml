# The ten generated 8-12-task products (task counts spread over the range, the modes
# alternating) x 3 training seeds, the default and the thorough recipe side by side, two
# runs at a time (docs/results.md):
#   hrcd sweep benchmarks/sweeps/generated-8-12.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
seeds: 3
seconds: 600
configs:
  default: {}
  thorough: {budget_factor: 1.5, plan_samples: 16}
