# The simulator tasks of issue 27 at the CPU scale, oracle slots (the simulator's own
# object table), seed 0: COMET, OCDreamer and SOLD (continuous tasks only). Each must
# beat the random policy (benchmarks/RESULTS.md, "Simulator tasks") by more than three
# standard errors of its 30-episode evaluation. The same 60k env steps as the 2D tasks;
# Defend The Line's evaluations run whole games (up to 2,100 steps), so every 15k.
# Run from the repository root:
#   comet sweep configs/sweeps/sim_cpu.yaml --out runs/sim_cpu --kept docs/results/sim_cpu/runs
#   comet report docs/results/sim_cpu/runs --out docs/results/sim_cpu/report
budget: 60000
eval_every: 5000
seeds: [0]
overrides: [eval.episodes=30]
tasks:
  ObjectReaching: {config: [../cpu/object_reaching.yaml]}
  DefendTheLine: {config: [../cpu/defend_the_line.yaml], eval_every: 15000}
algos:
  comet_oracle: {overrides: [algo=comet]}
  ocdreamer_oracle: {config: [../cpu/ocdreamer.yaml], overrides: [algo=ocdreamer]}
  sold_oracle: {tasks: [ObjectReaching], config: [../cpu/sold.yaml], overrides: [algo=sold]}
