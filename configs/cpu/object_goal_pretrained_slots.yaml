# COMET with a pretrained slot-position extractor (not oracle slots): the recipe found on
# Object Goal on this machine (docs/decisions.md, "Training"), used on every 2D task.
# Layer it over the task's config:
#   comet train --config configs/cpu/object_goal.yaml \
#       --config configs/cpu/object_goal_pretrained_slots.yaml --extractor PATH
_base_: pretrained_slots.yaml
# the next-slot loss: the appearance dims, which change whenever masks touch, swamped the
# agent's motion in the position dims, and the imagined agent went astray
model: {residual_slots: true}
loss: {position_weight: 10}
# replay: the newest 30k transitions, and the n-step horizon shortened by one per 10k
# transitions added since (EfficientZero's off-policy correction): old returns are
# the early policies', and with them the value rated states before a distractor highly
replay: {capacity: 30000, td_age_steps: 10000}
