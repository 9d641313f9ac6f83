# Changes to configs/cpu/object_goal.yaml for COMET with a pretrained slot-position
# extractor (not oracle slots), the best found on this machine (docs/decisions.md, "Training").
# Layer it over the task's config:
#   comet train --config configs/cpu/object_goal.yaml \
#       --config configs/cpu/object_goal_pretrained_slots.yaml --extractor PATH
slots:
  vector_scale: 0.1  # the vectors at full size outweigh the positions in each token
  appearance: true  # each slot's mask colour, size and moments: what the object is
  overrides: [num_slots=6]  # Object Goal's five objects and one background slot
# the next-slot loss: the appearance dims, which change whenever masks touch, swamped the
# agent's motion in the position dims, and the imagined agent went astray
model: {residual_slots: true}
loss: {position_weight: 10}
# replay: the newest 30k transitions, and the n-step horizon shortened by one per 10k
# transitions added since (EfficientZero's off-policy correction): old returns are
# the early policies', and with them the value rated states before a distractor highly
replay: {capacity: 30000, td_age_steps: 10000}
