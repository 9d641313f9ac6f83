# OCDreamer's tried settings on Object Goal with oracle slots, seed 0, at the 2D
# comparison's budget and schedule (issue 29's check; the first setting is
# 2d_cpu_ocdreamer.yaml's ocdreamer_oracle run). Its first setting's actor stayed at a
# uniform policy (entropy 1.37 of ln 4 = 1.39 at 20k env steps): Adam moves a weight by
# about one learning rate per step, and 5,000 steps at 1e-4 cannot move the logits far.
# Every setting and its result: docs/decisions.md. Run from the repository root:
#   comet sweep configs/sweeps/2d_cpu_tuning_ocdreamer.yaml --out runs/2d_cpu/tuning --max-parallel 2
budget: 60000
eval_every: 5000
seeds: [0]
overrides: [eval.episodes=30]
tasks:
  ObjectGoal: {config: [../cpu/object_goal.yaml]}
algos:
  # the actor 10x faster, the critic 3x
  ocdreamer_oracle_actor1e-3:
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, dreamer.actor_lr=0.001, dreamer.critic_lr=0.0003]
  # actor and critic at the world model's rate
  ocdreamer_oracle_lr3e-4:
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, dreamer.actor_lr=0.0003, dreamer.critic_lr=0.0003]
