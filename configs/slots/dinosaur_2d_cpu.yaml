# A CPU-sized DINOSAUR-style extractor for the 2D shape tasks: Slot Attention over
# 4x4 pixel patches (plus their positions), reconstructed by an MLP decoder with
# per-slot alpha masks at pixel resolution (pixel_masks: one alpha per pixel of each
# patch; masks per patch cap FG-ARI at 0.84 on RandomObjs and split the agent between
# slots). Eight slots for RandomObjs' five objects leave the background room to spread
# without forcing objects to share a slot; each step decodes a random quarter of the
# patches (3.5x faster steps). Used by benchmarks/pretrain_2d.py.
num_slots: 8
slot_dim: 64
image_size: 64
iterations: 3
backbone: "patches:4"
decoder_hidden: [128, 128]
pixel_masks: true
decode_fraction: 0.25
init: gaussian
steps: 20000
batch_size: 32
lr: 0.0004
warmup_steps: 500
half_life: 20000
grad_clip: 1.0
