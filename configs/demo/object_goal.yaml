# make demo: a few minutes of COMET with oracle slots on Object Goal on a CPU (the CPU
# base's discount 0.997 and masked terminal states).
_base_: ../cpu/base.yaml
env: {task: ObjectGoal}
run: {total_env_steps: 3000, checkpoint_every: 3000, log_every: 500}
eval: {every: 3000}
