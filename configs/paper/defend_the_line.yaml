# Defend The Line at the paper's settings (configs/paper/continuous_tasks.md's table): the
# default sizes (GPU), 1M env steps.
env: {task: DefendTheLine}
run: {total_env_steps: 1000000}
