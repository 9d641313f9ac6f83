# Fidelity of our UniZero to LightZero 0.2.0's (issue 24): CartPole-v1 at the peer's
# settings, three seeds, greedy evaluation on 30 episodes every 5k env steps to 20k.
#   comet sweep configs/sweeps/unizero_cartpole.yaml --out runs/unizero_cartpole
budget: 20000
eval_every: 5000
seeds: [0, 1, 2]
overrides: [eval.episodes=30]
tasks:
  CartPole-v1: {config: [../cpu/unizero_cartpole_lightzero.yaml]}
algos:
  unizero: {}
