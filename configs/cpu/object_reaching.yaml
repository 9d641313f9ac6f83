# Object Reaching (CausalWorld) at the CPU scale; oracle slots: the four cubes and the
# fingertip, 6 columns with z (comet/envs/object_reaching.py). Continuous actions go
# through the sampled search (K = 20, the default); the continuous tasks' support, loss
# weights and segment length (configs/paper/continuous_tasks.md).
_base_: base.yaml
env: {task: ObjectReaching}
slots: {oracle_slots: 5}
model: {support_size: 101}
replay: {segment_length: 100}
loss: {reward_coef: 0.1, policy_coef: 0.1, value_coef: 0.1}
