# OCDreamer's tried settings on Object Goal with oracle slots, seed 0, at the 2D
# comparison's budget and schedule (issue 29's check; the first setting is
# 2d_cpu_ocdreamer.yaml's ocdreamer_oracle run). Its first setting's actor stayed at a
# uniform policy (entropy 1.37 of ln 4 = 1.39 at 20k env steps): Adam moves a weight by
# about one learning rate per step, and 5,000 steps at 1e-4 cannot move the logits far.
# Since session 23 the base configs carry the fifth setting (ocdreamer_oracle_wm_d95):
# configs/cpu/ocdreamer.yaml the world model first, object_goal.yaml the discount 0.95;
# the settings before it ran on the older base, and each run's config.yaml (kept in
# docs/results/2d_cpu/runs) records what it ran.
# Every setting and its result: docs/decisions.md. Run from the repository root:
#   comet sweep configs/sweeps/2d_cpu_tuning_ocdreamer.yaml --out runs/2d_cpu/tuning
budget: 60000
eval_every: 5000
seeds: [0]
overrides: [eval.episodes=30]
tasks:
  ObjectGoal: {config: [../cpu/object_goal.yaml]}
algos:
  # the actor 10x faster, the critic 3x. Stopped at 15k (0.03, 0.03, 0.17; entropy
  # 1.34): the diagnosis below applies, so it was not taken further
  ocdreamer_oracle_actor1e-3:
    budget: 15000
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, dreamer.actor_lr=0.001, dreamer.critic_lr=0.0003]
  # actor and critic at the world model's rate. Stopped at 15k (0.03, 0.10, 0.13). Its
  # 10k checkpoint, probed (benchmarks/dreamer_probe.py, docs/decisions.md): Q(s, a) = r + gamma V(s') differs by 0.0002
  # between actions (V = 0.20 everywhere) and the world model reconstructs the slots
  # with an RMS error of 0.08 per number, more than one agent step (0.05): imagination
  # cannot tell the actions apart, so the actor has no signal
  ocdreamer_oracle_lr3e-4:
    budget: 15000
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, dreamer.actor_lr=0.0003, dreamer.critic_lr=0.0003]
  # the world model first: twice the gradient steps at the same compute (chunks 16 x 16,
  # imagination from 64 states, one step per 6 env steps), its learning rate 1e-3 (the
  # rate the test task learns at), actor and critic 3e-4. 0.17 / 0.13 at 5k / 10k
  # (session 19; its probe: a better model, still no action signal); run again in session
  # 20 and stopped at 1k for the next setting
  ocdreamer_oracle_wm:
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, run.replay_ratio=0.1667, dreamer.batch_length=16,
                dreamer.imag_starts=64, dreamer.model_lr=0.001, dreamer.actor_lr=0.0003,
                dreamer.critic_lr=0.0003]
  # the same with the task's discount: Object Goal's config gives COMET 0.95 (a contact
  # is worth its reward and each step of delay costs 5%), while OCDreamer kept the dev
  # branch's 0.997, at which a reward 5 or 6 steps away differs by 0.3% and the critic's
  # bootstrap dominates 15-step imagined returns: the action signal the probe missed.
  # 0.17 / 0.13 / 0.10 / 0.13 at 5k-20k (random 0.25); stopped at 20k (session 21)
  ocdreamer_oracle_wm_d95:
    config: [../cpu/ocdreamer.yaml]
    overrides: [algo=ocdreamer, run.replay_ratio=0.1667, dreamer.batch_length=16,
                dreamer.imag_starts=64, dreamer.model_lr=0.001, dreamer.actor_lr=0.0003,
                dreamer.critic_lr=0.0003, dreamer.discount=0.95]
