# The CPU-sized extractor of the 2D tasks (dinosaur_2d_cpu.yaml says why each setting) on
# the simulator tasks' 64x64 frames. Measured along 400 random-policy steps: Object
# Reaching always shows its four cubes and the fingertip (median 36 pixels each), so
# eight slots leave three for the arena, floor and raised fingers; Defend The Line shows
# 3.4 monsters and fireballs on average, up to 8, median 15 pixels (about one 4x4
# patch), so it is pretrained with num_slots=10 (benchmarks/RESULTS.md has the command).
# Block Lifting (cube, gripper) and Cube Pushing (cube, goal, gripper) fit eight.
# The cameras are fixed, so each frame enters minus the training frames' median: without
# it the decoder learnt Object Reaching's static arena from positions alone and the slots
# collapsed (held-out FG-ARI 0.001 -> 0.255; docs/decisions.md#background).
# Used by benchmarks/pretrain_extractor.py --config.
_base_: dinosaur_2d_cpu.yaml
background: median
