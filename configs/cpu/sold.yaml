# SOLD (comet/baselines/sold.py) at a CPU scale: tokens 64 wide (the reference's 256),
# feed-forward 128, 4 heads, dynamics 2 layers and heads 2 (4 and 3), the reference's
# schedule otherwise (2 gradient steps per 25 env steps, 250 seed steps, batch 8 x 16
# frames from 3 real ones, imagination 15, discount 0.96); learning rates 3x the
# reference's with the actor's a third of the world model's, as for OCDreamer
# (docs/decisions.md#sold). Whole episodes per replay segment: a segment boundary would
# read as an episode start. Continuous tasks only; layer it over a task's CPU config
# (configs/cpu/object_reaching.yaml); the search, model and optim sections are unused.
algo: sold
run: {replay_ratio: 0.08, learning_starts: 250}
replay: {segment_length: 1000}
sold: {dim: 64, heads: 4, ff: 128, dynamics_layers: 2, head_layers: 2,
       model_lr: 0.0003, actor_lr: 0.0001, critic_lr: 0.0001}
