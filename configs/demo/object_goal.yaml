# make demo: COMET with oracle slots on Object Goal, sized to learn within 10 minutes of
# a 2-core CPU (docs/decisions.md#demo): the task's CPU config with a 32-wide model at
# learning rate 1e-3, 32 environments in one batched search (collection costs little
# more per search than with 8), two torch threads (the learner's matrix products, 1.2x
# a gradient step with the second core). Training stops at 30k env steps or after 8
# minutes, whichever comes first; then 100 greedy episodes in one batch of 100
# environments with 20 simulations (the most max_blocks 24 leaves beside a context of 4;
# collection searches with 16, as the release evaluates with more than it collects:
# fewer greedy episodes stuck at a wall, docs/decisions.md#demo), printed beside a
# uniform random policy on the same episodes.
_base_: ../cpu/object_goal.yaml
threads: 2
env: {num_envs: 32}
run: {total_env_steps: 30000, checkpoint_every: 5000, log_every: 2000, max_minutes: 8}
eval: {every: 30000, episodes: 100, envs: 100, beside_random: true, simulations: 20}
model: {embed_dim: 32, num_heads: 2}
optim: {lr: 0.001}
