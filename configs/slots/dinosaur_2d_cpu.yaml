# A CPU-sized DINOSAUR-style extractor for the 2D shape tasks: Slot Attention over
# 4x4 pixel patches (plus their positions), reconstructed by an MLP decoder with
# per-slot alpha masks. Used by benchmarks/pretrain_2d.py.
num_slots: 6
slot_dim: 64
image_size: 64
iterations: 3
backbone: "patches:4"
decoder_hidden: [128, 128]
init: gaussian
steps: 20000
batch_size: 32
lr: 0.0004
warmup_steps: 500
half_life: 20000
grad_clip: 1.0
