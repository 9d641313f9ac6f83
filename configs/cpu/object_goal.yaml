_base_: base.yaml
env: {task: ObjectGoal}
# absorbing terminal states with a short horizon: a contact is worth exactly its reward
# and each step of delay costs 5% (docs/decisions.md#absorbing_terminal)
search: {discount: 0.95}
loss: {absorbing_terminal: true}
