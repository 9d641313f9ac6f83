# OCDreamer on the four 2D tasks at the CPU scale of the 2D comparison (2d_cpu.yaml: the
# same budgets, evaluation points, seeds and extractor), in a file of its own because it
# joined after that sweep had started. Oracle slots on seed 0 first: the issue's check
# (Object Goal, oracle slots, against a random policy). Run from the repository root:
#   comet sweep configs/sweeps/2d_cpu_ocdreamer.yaml --out runs/2d_cpu/ocdreamer
#   comet report runs/2d_cpu/sweep runs/2d_cpu/ocdreamer --out docs/results/2d_cpu/report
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
algos:
  ocdreamer_oracle: {seeds: [0], config: [../cpu/ocdreamer.yaml]}
  ocdreamer:
    config: [../cpu/ocdreamer.yaml, ../cpu/pretrained_slots.yaml]
    overrides: [slots.extractor=docs/results/2d_cpu/extractor.safetensors]
