# SOLD at the reference's sizes (../shared/reference: token 256, feed-forward 512, 8
# heads, dynamics 4 layers with a context of 5 frames, actor/critic/reward 3 layers;
# batch 8, imagination 15 from 3 frames, discount 0.96, lambda 0.95, world model lr 1e-4,
# actor and critic 3e-5, entropy 3e-4, 2 gradient steps per 25 env steps after 250 seed
# steps): the sold section's defaults. Whole episodes per replay segment. Layer it over a
# continuous paper task config (configs/paper/object_reaching.yaml): a GPU configuration.
algo: sold
run: {replay_ratio: 0.08, learning_starts: 250}
replay: {segment_length: 1000}
