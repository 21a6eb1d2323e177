# hrcd sweep examples/sweeps/asha_random.yaml --out runs/asha-random
#
# A random search over four QMIX-HRC settings on the paper's module: 12 configurations
# drawn once from the seed below, 2 seeds each. ASHA stops a trial at 250, 750 or 2,250
# episodes when its greedy plan's gap to J* is in the worse two thirds of the trials that
# got that far.
products:
  - ../ms372p5s_module.yaml
algos: [qmix]
seeds: 2
episodes: 3000
random:
  samples: 12
  seed: 0
  space:
    lr: {loguniform: [0.0003, 0.005]}
    td_lambda: {uniform: [0.0, 0.9]}
    epsilon_anneal_episodes: {randint: [500, 2500]}
    rnn: {choice: [lstm, gru]}
asha:
  grace_episodes: 250
  reduction_factor: 3
