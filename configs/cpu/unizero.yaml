# The UniZero baseline from pixels at the CPU scale: COMET's CPU sizes (width 64, 2
# layers, 16 simulations, context 4) with a smaller image encoder than LightZero's
# (32, 64, 128, 128), so that a run costs about what COMET's does
# (docs/decisions.md#encoder_channels), and LightZero's bootstrap values (a target pass
# over the bootstrap sequence alone: docs/decisions.md#bootstrap_context). Layer it over
# a task's CPU config.
algo: unizero
model: {encoder_channels: [16, 32, 32, 32]}
loss: {bootstrap_context: bootstrap}
