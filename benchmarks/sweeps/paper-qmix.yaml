# QMIX-HRC on the paper module, 10 seeds, one run at a time with every core (docs/results.md):
#   hrcd sweep benchmarks/sweeps/paper-qmix.yaml --engine local --jobs 1
products: [../../examples/ms372p5s_module.yaml]
algos: [qmix]
seeds: 10
seconds: 150
