# hrcd sweep examples/sweeps/lr_lambda.yaml --out runs/lr-lambda
#
# The learning rate and the TD(λ) weight of QMIX-HRC on the paper's module and on two
# generated 8-task products, 3 seeds each: 3 products × 4 configurations × 3 seeds = 36
# trials of at most 2,000 episodes (a trial stops once its plan has stayed at J*). On a
# cluster (`--address auto`) the trials spread over every node's CPUs.
products:
  - ../ms372p5s_module.yaml                      # files: relative to this sweep file
  - generate: {tasks: 8, mode: dag, seeds: [0, 1]}   # generated: gen8-dag-s0, gen8-dag-s1
algos: [qmix]
seeds: 3
episodes: 2000
grid:                    # every combination of these TrainConfig settings
  lr: [0.001, 0.002]
  td_lambda: [0.5, 0.8]
