# The paper's comparison at its own scale, for a GPU machine: the eight tasks at their
# paper configs (configs/paper/, budgets included), COMET and the paper's baselines,
# three seeds, greedy evaluation on 30 episodes every 20k env steps (the release's).
# COMET, OCRL-PPO, OCDreamer and SOLD read each task's pretrained extractor from
# runs/paper/extractors/TASK.safetensors (the commands in configs/slots/*.yaml: SLATE on
# the 2D tasks, slate_2d.yaml's one checkpoint copied to each of the four, and on Object
# Reaching; Slot Contrast on Defend The Line and Cube Pushing; DINOSAUR on Block
# Lifting); UniZero learns from pixels. SOLD runs on the continuous
# tasks only. Not run here (no GPU); every run's config is checked by the tests.
#   comet sweep configs/sweeps/paper.yaml --out runs/paper --max-parallel 4
#   comet report runs/paper --out runs/paper/report
eval_every: 20000
seeds: [0, 1, 2]
overrides: [eval.episodes=30, device=cuda]
tasks:
  ObjectGoal:
    config: [../paper/object_goal.yaml]
    overrides: [slots.extractor=runs/paper/extractors/ObjectGoal.safetensors]
  ObjectInteraction:
    config: [../paper/object_interaction.yaml]
    overrides: [slots.extractor=runs/paper/extractors/ObjectInteraction.safetensors]
  ObjectComparison:
    config: [../paper/object_comparison.yaml]
    overrides: [slots.extractor=runs/paper/extractors/ObjectComparison.safetensors]
  PropertyComparison:
    config: [../paper/property_comparison.yaml]
    overrides: [slots.extractor=runs/paper/extractors/PropertyComparison.safetensors]
  ObjectReaching:
    config: [../paper/object_reaching.yaml]
    overrides: [slots.extractor=runs/paper/extractors/ObjectReaching.safetensors]
  BlockLifting:
    config: [../paper/block_lifting.yaml]
    overrides: [slots.extractor=runs/paper/extractors/BlockLifting.safetensors]
  CubePushing:
    config: [../paper/cube_pushing.yaml]
    overrides: [slots.extractor=runs/paper/extractors/CubePushing.safetensors]
  DefendTheLine:
    config: [../paper/defend_the_line.yaml]
    overrides: [slots.extractor=runs/paper/extractors/DefendTheLine.safetensors]
algos:
  comet: {}
  unizero: {overrides: [slots.extractor=oracle, loss.bootstrap_context=bootstrap]}
  ocrl_ppo: {}
  ocdreamer: {config: [../paper/ocdreamer.yaml]}
  sold:
    tasks: [ObjectReaching, BlockLifting, CubePushing]
    config: [../paper/sold.yaml]
