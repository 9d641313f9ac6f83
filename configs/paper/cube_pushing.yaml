# Cube Pushing at the paper's settings (configs/paper/continuous_tasks.md): the default
# sizes (GPU), sampled search K = 20, support 101, 4 decision heads, segments of 100,
# discount 0.925, the continuous tasks' loss weights, 500k env steps.
env: {task: CubePushing}
run: {total_env_steps: 500000}
model: {support_size: 101, decision_heads: 4}
search: {discount: 0.925}
replay: {segment_length: 100}
loss: {reward_coef: 0.1, policy_coef: 0.1, value_coef: 0.1}
# oracle slots (the default extractor): the cube, the goal and the gripper
slots: {oracle_slots: 3}
