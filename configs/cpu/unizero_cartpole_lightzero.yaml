# UniZero on CartPole-v1 at the settings of LightZero 0.2.0's run on this machine
# (../shared/reference/lightzero_peer.md: its stock cartpole_unizero_config with 50
# simulations, batch 64, 8 collector envs, replay ratio 0.25, one torch thread): the
# speed peer (benchmarks/vs_lightzero.py) and the fidelity check
# (configs/sweeps/unizero_cartpole.yaml).
algo: unizero
threads: 1
env: {task: CartPole-v1, num_envs: 8}
search: {num_simulations: 50, discount: 0.997}
eval: {simulations: 50}
optim: {batch_size: 64}
loss: {entropy_coef: 0.0, bootstrap_context: bootstrap}  # its policy_entropy_weight, its targets
acting: {context_length: 4}  # LightZero's context of 8 tokens: 4 steps
replay: {unroll_steps: 5, td_steps: 5, segment_length: 50}
# its world model: 2 layers, 2 heads, width 64, dropout 0.1, a 101-bin support; the
# position table covers our context plus the deepest search path (LightZero: rotary)
model: {embed_dim: 64, num_layers: 2, num_heads: 2, decision_heads: 2, support_size: 101,
        max_blocks: 54, dropout: 0.1}
