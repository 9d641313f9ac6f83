# Cube Pushing's extractor at the paper's settings (the authors' release: SlotContrast on
# frozen DINOv2 ViT-S/14 at 336 px, 3 slots x 64; SPEC §3), otherwise as Defend The
# Line's (slotcontrast_defend_the_line.yaml). The ViT's weights come from a local file or,
# online, from the hub name:
#   comet collect --task CubePushing --steps 300000 --render-size 336 --out runs/push.h5
#   comet pretrain --extractor slotcontrast --config configs/slots/slotcontrast_cube_pushing.yaml \
#       --data runs/push.h5 --out runs/push_slots backbone_weights=/path/to/dinov2_vits14.safetensors
_base_: slotcontrast_defend_the_line.yaml
num_slots: 3
