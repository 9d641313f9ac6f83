# Other settings tried on the simulator tasks (issue 27), oracle slots, seed 0, at
# sim_cpu.yaml's budget and schedule; each setting and its result: docs/decisions.md,
# "Simulator tasks". Run from the repository root:
#   comet sweep configs/sweeps/sim_cpu_tuning.yaml --out runs/sim_cpu_tuning --kept docs/results/sim_cpu/runs
budget: 60000
eval_every: 5000
seeds: [0]
overrides: [eval.episodes=30]
tasks:
  ObjectReaching: {config: [../cpu/object_reaching.yaml]}
algos:
  # CausalWorld pays 0.04 for reaching the target: in the two-hot value and reward
  # targets (bins of 1 in the transformed scale) that is 2% of one bin; scaled by 25 the
  # rewards the agent learns from are 1, Object Goal's
  comet_oracle_r25: {overrides: [algo=comet, env.reward_scale=25]}
  # SOLD's second setting (session 39), the same scaling: its plain run fell to timing
  # out on every greedy episode from 35k on (0.10 at 60k)
  sold_oracle_r25: {config: [../cpu/sold.yaml], overrides: [algo=sold, env.reward_scale=25]}
