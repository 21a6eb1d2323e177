# Pure RL on 20-task products with the large recipe's settings and thorough's budget
# (budget_factor 1.5), and with the waiting refunded, 10-minute runs, two at a time
# (docs/results.md, "What lets pure RL finish a 20-task product"):
#   hrcd sweep benchmarks/sweeps/large-20-600s.yaml --engine local --jobs 2
products:
  - generate: {tasks: 20, mode: dag, seeds: 5}
  - generate: {tasks: 20, mode: layered, seeds: 5}
recipe: large
seeds: 3
seconds: 600
configs:
  budget15: {budget_factor: 1.5}
  refund: {budget_factor: 1.5, refund_walking: true}
