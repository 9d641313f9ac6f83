# The 2D tasks' extractor at the paper's settings (OCRL's SLATE, as the authors' release:
# 64 px, 6 slots x 192, CNN encoder at full resolution, dVAE over 4x4 patches with 4096
# codes, a 4-layer 4-head autoregressive transformer decoder; SPEC §3), pretrained on 1M
# RandomObjs frames and shared by the four 2D tasks:
#   comet collect --task RandomObjs --steps 1000000 --out runs/randomobjs.h5
#   comet pretrain --extractor slate --config configs/slots/slate_2d.yaml \
#       --data runs/randomobjs.h5 --out runs/slots_2d
num_slots: 6
slot_dim: 192
image_size: 64
cnn_stride: 1
vocab_size: 4096
patch_size: 4
d_model: 192
decoder_layers: 4
decoder_heads: 4
