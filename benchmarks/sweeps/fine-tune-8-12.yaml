# Fine-tuning the shipped generalist on each of the ten generated 8-12-task products x 3
# training seeds, 1,000 episodes a run, plans read from 64 rollouts, two at a time
# (docs/results.md, "Generalization"):
#   hrcd sweep benchmarks/sweeps/fine-tune-8-12.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
init: generalist
seeds: 3
episodes: 1000
seconds: 600
configs:
  samples64: {plan_samples: 64}
