_base_: base.yaml
env: {task: ObjectGoal}
# absorbing terminal states with a short horizon: a contact is worth exactly its reward
# and each step of delay costs 5% (docs/decisions.md#absorbing_terminal); OCDreamer
# imagines with the same discount (at the dev branch's 0.997 a reward 5 steps away was
# worth 0.3% less than one at hand, and its 15-step returns carried no action signal)
search: {discount: 0.95}
loss: {absorbing_terminal: true}
dreamer: {discount: 0.95}
