# Defend The Line's extractor at the paper's settings (the authors' release:
# SlotContrast on frozen DINOv2 ViT-S/14 at 336 px, 7 slots x 64; SPEC §3): fixed learned
# initial slots, 3 Slot Attention iterations on a clip's first frame and 2 after, a
# 1-layer 4-head predictor from slots_t to the initial slots of t+1, MLP decoder, no
# slot-slot contrastive loss. The ViT's weights come from a local file or, online, from
# the hub name (timm's spelling):
#   comet collect --task DefendTheLine --steps 500000 --render-size 336 --out runs/dtl.h5
#   comet pretrain --extractor slotcontrast --config configs/slots/slotcontrast_defend_the_line.yaml \
#       --data runs/dtl.h5 --out runs/dtl_slots backbone_weights=/path/to/dinov2_vits14.safetensors
num_slots: 7
slot_dim: 64
image_size: 336
backbone: vit_small_patch14_dinov2.lvd142m
iterations: 2
first_iterations: 3
init: learned
predictor_heads: 4
contrastive_weight: 0.0
decoder_hidden: [1024, 1024, 1024]
steps: 100000
