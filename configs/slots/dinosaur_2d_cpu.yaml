# A CPU-sized DINOSAUR-style extractor for the 2D shape tasks: Slot Attention over
# 4x4 pixel patches, reconstructed by an MLP decoder with per-slot alpha masks at pixel
# resolution (pixel_masks: one alpha per pixel of each patch; masks per patch cap FG-ARI
# at 0.84 on RandomObjs). Each slot carries a position (slot_positions): inputs enter
# its keys and values relative to it and the decoder draws in its frame, so one template
# per shape serves every place; that put shape in the slots (probe 0.54 -> 0.94) and
# separates same-coloured neighbours. Eight slots for RandomObjs' five objects leave the
# background room to spread; each step decodes a random quarter of the patches (3.5x
# faster steps); five Slot Attention iterations outside training, three in it. Outside
# training, each first frame is encoded from four draws of the slot prior, keeping the
# one that reconstructs it best (restarts: 0.836 -> 0.860 held-out FG-ARI).
# Used by benchmarks/pretrain_extractor.py; results in benchmarks/RESULTS.md, each choice in
# docs/decisions.md ("Slot extractor").
num_slots: 8
slot_dim: 64
image_size: 64
iterations: 3
eval_iterations: 5
restarts: 4
backbone: "patches:4"
decoder_hidden: [128, 128]
pixel_masks: true
slot_positions: true
decode_fraction: 0.25
init: gaussian
steps: 20000
batch_size: 32
lr: 0.0004
warmup_steps: 500
half_life: 10000
grad_clip: 1.0
