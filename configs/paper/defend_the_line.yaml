# Defend The Line at the paper's settings (configs/paper/continuous_tasks.md's table): the
# default sizes (GPU), 1M env steps.
env: {task: DefendTheLine}
run: {total_env_steps: 1000000}
# oracle slots (the default extractor): the monsters and fireballs (up to 15), the agent
slots: {oracle_slots: 16}
