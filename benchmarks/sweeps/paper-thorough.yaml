# The paper module x 10 training seeds, the default beside the thorough recipe, two runs at a
# time (docs/results.md, "The thorough recipe"):
#   hrcd sweep benchmarks/sweeps/paper-thorough.yaml --engine local --jobs 2
products: [../../examples/ms372p5s_module.yaml]
seeds: 10
seconds: 600
configs:
  default: {}
  thorough: {budget_factor: 1.5, plan_samples: 16}
