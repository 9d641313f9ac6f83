# Tuning runs for the 2D comparison (issue 24): each algorithm's other tried settings on
# Object Goal, seed 0, at the comparison's budget and schedule; its first setting is the
# comparison's own run (2d_cpu.yaml). Every setting and its result: docs/decisions.md,
# "The 2D comparison". Run from the repository root:
#   comet sweep configs/sweeps/2d_cpu_tuning.yaml --out runs/2d_cpu/tuning
budget: 60000
eval_every: 5000
seeds: [0]
overrides: [eval.episodes=30]
tasks:
  ObjectGoal: {config: [../cpu/object_goal.yaml]}
  ObjectComparison: {config: [../cpu/object_comparison.yaml]}
# compile=true on the searching algorithms: see 2d_cpu.yaml
algos:
  # Object Comparison (session 22): COMET learns it with oracle slots and not with the
  # extractor's, whose segmentation, content and slot order are as good as on Object
  # Goal; its pretrained-slot recipe was tuned on Object Goal (next slots as changes,
  # positions weighted 10x, replay of the newest 30k). One setting each for COMET and
  # OCRL-PPO on this task: COMET with the slots alone, without that recipe; OCRL-PPO on
  # the extractor's plain slots
  comet_slots_only:
    tasks: [ObjectComparison]
    config: [../cpu/pretrained_slots.yaml]
    overrides: [algo=comet, slots.extractor=docs/results/2d_cpu/extractor.safetensors,
                compile=true]
  ocrl_ppo_plain_oc:
    tasks: [ObjectComparison]
    config: [../cpu/ocrl_ppo.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors,
                "slots.overrides=[num_slots=6]"]
  # OCRL-PPO: 8x more updates in a 60k budget (2048 -> 512 steps per update)
  ocrl_ppo_n128:
    tasks: [ObjectGoal]
    config: [../cpu/ocrl_ppo.yaml, ../cpu/pretrained_slots.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors, ppo.n_steps=128]
  # OCRL-PPO: 8x more updates and a 3.3x higher learning rate, for a budget 20-30x shorter
  # than the ones PPO is tuned for
  ocrl_ppo_fast:
    tasks: [ObjectGoal]
    config: [../cpu/ocrl_ppo.yaml, ../cpu/pretrained_slots.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors, ppo.n_steps=128,
                ppo.lr=0.001]
  # OCRL-PPO: the extractor's plain slots (OCRL's input), without COMET's appearance
  ocrl_ppo_plain:
    tasks: [ObjectGoal]
    config: [../cpu/ocrl_ppo.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors,
                "slots.overrides=[num_slots=6]"]
  # UniZero: COMET's replay settings (the newest 30k transitions, n-step horizon aged)
  unizero_replay30k:
    tasks: [ObjectGoal]
    config: [../cpu/unizero.yaml]
    overrides: [replay.capacity=30000, replay.td_age_steps=10000, compile=true]
  # UniZero: absorbing terminal off and discount 0.997 (the CPU base, not Object Goal's)
  unizero_masked:
    tasks: [ObjectGoal]
    config: [../cpu/unizero.yaml]
    overrides: [search.discount=0.997, loss.absorbing_terminal=false, compile=true]
