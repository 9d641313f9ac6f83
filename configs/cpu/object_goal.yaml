# COMET on ObjectGoal at a CPU scale (smaller width, fewer simulations, shorter context) for
# the learning benchmarks on a 2-core machine; the paper's sizes are in configs/paper/.
task: ObjectGoal
algo: comet
extractor: oracle
total_env_steps: 100000
num_envs: 8
replay_ratio: 0.25
eval_every: 10000
eval_episodes: 30
checkpoint_every: 10000
model: {embed_dim: 64, num_layers: 2, num_heads: 4, dropout: 0.0, decision_layers: 1,
        decision_heads: 4, support_size: 101, max_blocks: 24}
num_simulations: 16
eval_simulations: 16
context_length: 4
temperature: 0.25
segment_length: 100
unroll_steps: 5
td_steps: 5
# absorbing terminal states with a short horizon: a contact is worth exactly its reward
# and each step of delay costs 5% (0.90 at 100k steps with oracle slots, against 0.86
# with masked terminal states at the paper's 0.997; benchmarks/RESULTS.md)
discount: 0.95
absorbing_terminal: true
batch_size: 32
lr: 0.0003
