# Learning from the solver's demonstrations (not pure RL, --recipe demonstrations) on 30-
# and 40-task products: three per size and mode x 3 training seeds, 7-minute runs, two at a
# time (docs/results.md, "One recipe from 8 to 40 tasks"):
#   hrcd sweep benchmarks/sweeps/demonstrations-30-40.yaml --engine local --jobs 2
products:
  - generate: {tasks: 30, mode: dag, seeds: 3}
  - generate: {tasks: 30, mode: layered, seeds: 3}
  - generate: {tasks: 40, mode: dag, seeds: 3}
  - generate: {tasks: 40, mode: layered, seeds: 3}
recipe: demonstrations
seeds: 3
seconds: 420
