# hrcd sweep examples/sweeps/quick.yaml --out runs/quick-sweep
#
# A first sweep: two learning rates of QMIX-HRC on the paper's module, 2 seeds each:
# 4 trials of at most 1,500 episodes, two at a time on a 2-core machine.
products:
  - ../ms372p5s_module.yaml
algos: [qmix]
seeds: 2
episodes: 1500
grid:
  lr: [0.001, 0.002]
