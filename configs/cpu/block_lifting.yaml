# Block Lifting (Robosuite Lift) at the CPU scale; oracle slots: the cube and the gripper
# (comet/envs/block_lifting.py). Continuous actions go through the sampled search (K =
# 20, the default); the continuous tasks' support, loss weights and segment length
# (configs/paper/continuous_tasks.md). Rendering costs most of a step here (MuJoCo
# through Mesa's software EGL): learning it is a GPU job (benchmarks/RESULTS.md).
_base_: base.yaml
env: {task: BlockLifting}
slots: {oracle_slots: 2}
model: {support_size: 101}
replay: {segment_length: 100}
loss: {reward_coef: 0.1, policy_coef: 0.1, value_coef: 0.1}
