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
acting: {context_length: 4}  # LightZero's context of 8 tokens: 4 steps
replay: {unroll_steps: 10, td_steps: 5, segment_length: 50}
model: {embed_dim: 64, num_layers: 2, num_heads: 2, decision_heads: 2, support_size: 101,
        max_blocks: 54, dropout: 0.0}
