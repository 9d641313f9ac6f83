# Object Reaching's extractor at the paper's settings (the authors' release: SLATE's
# `slate_3d` config at 64 px, 10 slots x 192, as OCRL for CausalWorld; SPEC §3): CNN
# encoder at full resolution, dVAE over 4x4 patches with 4096 codes, a 4-layer 4-head
# autoregressive transformer decoder. Trained from scratch (no pretrained weights):
#   comet collect --task ObjectReaching --steps 300000 --out runs/or.h5
#   comet pretrain --extractor slate --config configs/slots/slate_object_reaching.yaml \
#       --data runs/or.h5 --out runs/or_slots
num_slots: 10
slot_dim: 192
image_size: 64
cnn_stride: 1
vocab_size: 4096
patch_size: 4
d_model: 192
decoder_layers: 4
decoder_heads: 4
