# Pure RL on 20-task products: five DAG and five layered products x 3 training seeds with
# the large recipe, 20-minute runs, two at a time (docs/results.md):
#   hrcd sweep benchmarks/sweeps/large-20.yaml --engine local --jobs 2
products:
  - generate: {tasks: 20, mode: dag, seeds: 5}
  - generate: {tasks: 20, mode: layered, seeds: 5}
recipe: large
seeds: 3
seconds: 1200
