# OCRL-PPO at OCRL's own settings (the ppo section's defaults: 2048 env steps per update
# as 512 per env over 4 envs, batch 32, lr 3e-4, entropy 0.01, gamma 0.99, clip 0.2).
# Layer it over a task's CPU config; the search, model and replay sections are unused.
algo: ocrl_ppo
env: {num_envs: 4}
