# Defend The Line (VizDoom) at the CPU scale; oracle slots: the simulator's monsters and
# fireballs and the agent, 4 kinds (comet/envs/defend_the_line.py). Ten table rows, not
# the env's 16: random play never had more than 9 monsters and fireballs on the field
# (5 games, 562 steps), and each empty row is two tokens a block (1.45x a run's cost at
# 16; docs/decisions.md, "Simulator tasks"); with more, the nearest are kept.
_base_: base.yaml
env: {task: DefendTheLine, kwargs: {max_objects: 10}}
slots: {oracle_slots: 10}
