# make demo: a few minutes of COMET with oracle slots on Object Goal on a CPU.
task: ObjectGoal
algo: comet
extractor: oracle
total_env_steps: 3000
num_envs: 8
replay_ratio: 0.25
eval_every: 3000
eval_episodes: 30
eval_envs: 10
checkpoint_every: 3000
log_every: 500
model: {embed_dim: 64, num_layers: 2, num_heads: 4, dropout: 0.0, decision_layers: 1,
        decision_heads: 4, support_size: 101, max_blocks: 24}
num_simulations: 16
eval_simulations: 16
context_length: 4
segment_length: 100
unroll_steps: 5
td_steps: 5
batch_size: 32
lr: 0.0003
