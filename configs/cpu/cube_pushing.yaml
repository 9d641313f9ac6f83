# Cube Pushing (ManiSkill3 PushCube-v1) at the CPU scale; oracle slots: the cube, the goal
# and the gripper (comet/envs/cube_pushing.py). Continuous actions go through the sampled
# search (K = 20, the default); the paper's discount 0.925 and the continuous tasks'
# support, loss weights and segment length (configs/paper/continuous_tasks.md). ManiSkill
# renders through Vulkan (Mesa's lavapipe on a CPU): learning it is a GPU job
# (benchmarks/RESULTS.md).
_base_: base.yaml
env: {task: CubePushing}
slots: {oracle_slots: 3}
model: {support_size: 101}
search: {discount: 0.925}
replay: {segment_length: 100}
loss: {reward_coef: 0.1, policy_coef: 0.1, value_coef: 0.1}
