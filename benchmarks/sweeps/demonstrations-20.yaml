# Learning from the solver's demonstrations (not pure RL) on 20-task products: five per
# mode x 3 training seeds, 5-minute runs, two at a time (docs/results.md):
#   hrcd sweep benchmarks/sweeps/demonstrations-20.yaml --engine local --jobs 2
products:
  - generate: {tasks: 20, mode: dag, seeds: 5}
  - generate: {tasks: 20, mode: layered, seeds: 5}
recipe: demonstrations
seeds: 3
seconds: 300
