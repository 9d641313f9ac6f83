# COMET on ObjectInteraction at the paper's sizes (SPEC §6-§7, the paper's appendix table): the GPU
# configuration. Pass --extractor PATH (a pretrained SLATE, 6 slots x 192) or oracle.
task: ObjectInteraction
algo: comet
total_env_steps: 2000000
num_envs: 8
replay_ratio: 0.25
eval_every: 20000
eval_episodes: 30
model: {embed_dim: 192, num_layers: 2, num_heads: 8, dropout: 0.1, decision_layers: 1,
        decision_heads: 4, support_size: 601, max_blocks: 32}
num_simulations: 50
eval_simulations: 50
context_length: 10
temperature: 0.25
buffer_capacity: 1000000
segment_length: 400
unroll_steps: 10
td_steps: 5
discount: 0.997
batch_size: 64
lr: 0.0001
weight_decay: 0.0001
grad_clip: 5.0
target_momentum: 0.05
obs_coef: 10.0
reward_coef: 1.0
policy_coef: 1.0
value_coef: 0.5
entropy_coef: 0.0001
