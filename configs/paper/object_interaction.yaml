# COMET on ObjectInteraction at the paper's sizes (SPEC §6-§7, the paper's appendix table), which are
# the defaults: the GPU configuration. Pass --extractor PATH (a pretrained SLATE, 6 slots
# x 192) or oracle.
env: {task: ObjectInteraction}
run: {total_env_steps: 2000000}
