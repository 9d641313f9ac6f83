# Defend The Line (VizDoom) at the CPU scale; oracle slots: the simulator's monsters and
# fireballs (up to 15) and the agent, 4 kinds (comet/envs/defend_the_line.py).
_base_: base.yaml
env: {task: DefendTheLine}
slots: {oracle_slots: 16}
