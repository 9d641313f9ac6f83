# Block Lifting's extractor at the paper's settings (the authors' release: DINOSAUR on
# frozen DINO ViT-B/16 at 224 px, 5 slots x 64; the paper names ViT-B/8; SPEC §3): an MLP
# decoder (4 layers, 1024 hidden) reconstructing the features with per-slot alpha masks.
# The ViT's weights come from a local file or, online, from the hub name (timm's
# spelling); the paper renders 256 px and gives the encoder 224:
#   comet collect --task BlockLifting --steps 300000 --render-size 224 --out runs/lift.h5
#   comet pretrain --extractor dinosaur --config configs/slots/dinosaur_block_lifting.yaml \
#       --data runs/lift.h5 --out runs/lift_slots backbone_weights=/path/to/dino_vitb16.safetensors
num_slots: 5
slot_dim: 64
image_size: 224
backbone: vit_base_patch16_224.dino
iterations: 3
decoder_hidden: [1024, 1024, 1024]
steps: 500000
