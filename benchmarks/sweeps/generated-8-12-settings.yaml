# Pure-RL settings side by side on the ten generated 8-12-task products x 3 training seeds,
# 10-minute runs, two at a time (docs/results.md, "What narrows the spread over seeds" and
# the sections after it name the configuration of each figure):
#   hrcd sweep benchmarks/sweeps/generated-8-12-settings.yaml --engine local --jobs 2
products:
  - series: {count: 10, tasks: [8, 12]}
seeds: 3
seconds: 600
configs:
  samples16: {plan_samples: 16}
  lambda16: {td_lambda: 0.8, plan_samples: 16}
  envs16: {num_envs: 32, plan_samples: 16}
  advantage16: {advantage_learning: 0.9, plan_samples: 16}
  greedy15: {budget_factor: 1.5}
  timeout: {timeout_charge: true}
  limit15: {episode_limit_makespans: 1.5}
  return100: {shaping_walk: 1, timeout_charge: true, reward_scale: 100, plan_samples: 64}
