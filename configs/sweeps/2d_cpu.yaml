# The paper's comparison on the four 2D tasks at the CPU scale (issue 24): COMET, UniZero
# and OCRL-PPO, three seeds, COMET and OCRL-PPO on one extractor pretrained here on
# RandomObjs (configs/sweeps/README.md says how), plus both with oracle slots on seed 0
# (perception against planning). Run from the repository root:
#   comet sweep configs/sweeps/2d_cpu.yaml --out runs/2d_cpu/sweep --kept docs/results/2d_cpu/runs
# and build its report from the kept records as configs/sweeps/README.md shows.
# Greedy evaluation on 30 episodes every 5k env steps (10k on Object Interaction), so that
# tau = 0.25 and 0.5 of each budget are evaluation points.
budget: 60000
eval_every: 5000
seeds: [0, 1, 2]
overrides: [eval.episodes=30]
tasks:
  ObjectGoal: {config: [../cpu/object_goal.yaml]}
  ObjectInteraction: {config: [../cpu/object_interaction.yaml], budget: 120000,
                      eval_every: 10000}
  ObjectComparison: {config: [../cpu/object_comparison.yaml]}
  PropertyComparison: {config: [../cpu/property_comparison.yaml]}
# The searching algorithms run their search's network step through torch.compile from
# session 28 on (1.4x their collection, the same trees: docs/decisions.md, "Speed"); it
# changes how a run computes, not what it learns, so earlier runs and their kept records
# stand (a resumable change, as device and threads are). From session 30 on, UniZero's
# learner runs its image encoders compiled too (about 1.15x its learner step).
algos:
  comet:
    config: [../cpu/object_goal_pretrained_slots.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors, compile=true]
  unizero: {config: [../cpu/unizero.yaml], overrides: [compile=true]}
  ocrl_ppo:
    config: [../cpu/ocrl_ppo.yaml, ../cpu/pretrained_slots.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors]
  comet_oracle: {seeds: [0], overrides: [algo=comet, compile=true]}
  ocrl_ppo_oracle: {seeds: [0], config: [../cpu/ocrl_ppo.yaml]}
  # a uniform random policy on the same schedule and evaluation episodes (session 33):
  # the level every score is read against, in the report's tables beside the others;
  # about a minute a run
  random: {}
