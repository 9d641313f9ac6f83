algo: ocdreamer
seed: 0
device: cpu
threads: 1
compile: false
env:
  task: ObjectReaching
  kwargs: {}
  num_envs: 8
  reward_scale: 1.0
run:
  total_env_steps: 60000
  replay_ratio: 0.1667
  learning_starts: 1000
  checkpoint_every: 5000
  keep_weights: false
  log_every: 1000
  max_minutes: null
eval:
  every: 5000
  episodes: 30
  envs: 10
  simulations: 16
  beside_random: false
slots:
  extractor: oracle
  overrides: []
  oracle_slots: 5
  oracle_slot_dim: 16
  vector_scale: 1.0
  appearance: false
  fit_episodes: 100
model:
  embed_dim: 64
  num_layers: 2
  num_heads: 4
  dropout: 0.0
  decision_layers: 1
  decision_heads: 4
  support_size: 101
  max_blocks: 24
  residual_slots: false
  encoder_channels:
  - 32
  - 64
  - 128
  - 128
search:
  num_simulations: 16
  discount: 0.997
  c1: 1.25
  c2: 19652.0
  dirichlet_alpha: 0.3
  dirichlet_weight: 0.25
  value_delta: 0.01
  random_ties: true
  num_sampled_actions: 20
acting:
  context_length: 4
  temperature: 0.25
  policy_target_temperature: 1.0
  policy_target: visits
replay:
  capacity: 1000000
  segment_length: 1000
  unroll_steps: 5
  td_steps: 5
  td_age_steps: 0
  random_block_offset: true
  reanalyze_every: 0
  reanalyze_segments: 8
optim:
  batch_size: 32
  lr: 0.0003
  weight_decay: 0.0001
  grad_clip: 5.0
  lr_schedule: constant
  target_momentum: 0.05
  target_hard_update: 0
loss:
  obs_coef: 10.0
  reward_coef: 0.1
  policy_coef: 0.1
  value_coef: 0.1
  entropy_coef: 0.0001
  adaptive_entropy: false
  entropy_decay_steps: 500000
  obs_sum_over_slots: false
  position_weight: 1.0
  label_smoothing: 0.0
  absorbing_terminal: false
  bootstrap_context: sequence
ppo:
  n_steps: 512
  batch_size: 32
  n_epochs: 10
  lr: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  embed_dim: 128
  num_heads: 8
  ff_dim: 2048
  dropout: 0.1
  shared:
  - 64
  - 64
  head:
  - 64
dreamer:
  deter: 64
  stoch: 8
  classes: 8
  hidden: 64
  unimix: 0.01
  batch_size: 16
  batch_length: 16
  imag_horizon: 15
  imag_starts: 64
  discount: 0.997
  return_lambda: 0.95
  model_lr: 0.001
  actor_lr: 0.0003
  critic_lr: 0.0003
  model_grad_clip: 1000.0
  actor_grad_clip: 100.0
  critic_grad_clip: 100.0
  entropy: 0.0003
  kl_dynamics: 0.5
  kl_representation: 0.1
  free_nats: 1.0
  slow_critic_decay: 0.98
  return_scale_decay: 0.99
  bins: 255
sold:
  dim: 256
  heads: 8
  ff: 512
  dynamics_layers: 4
  head_layers: 3
  context: 5
  start_frames: 3
  batch_size: 8
  batch_length: 16
  imag_horizon: 15
  discount: 0.96
  return_lambda: 0.95
  model_lr: 0.0001
  actor_lr: 3.0e-05
  critic_lr: 3.0e-05
  grad_clip: 100.0
  entropy: 0.0003
  slow_critic_decay: 0.98
  return_scale_decay: 0.99
  bins: 255
