# OCDreamer at the sizes of its authors' dev branch (dreamerv3-torch, branch dev, configs
# shapes2d-slots and cw-slots; ../shared/reference: dev-branch values, not a paper table):
# 16 envs, per-slot deter 4096 and 32x32 stochastic, graph networks 512 wide (the dev
# branch's MLPs are 1024; here one width serves both), chunks 16 x 64, train ratio 512
# (one gradient step per 2 env steps), world model lr 1e-4, actor and critic 3e-5,
# discount 0.997: the dreamer section's defaults but for the sizes. Layer it over a
# paper task config (configs/paper/*.yaml): a GPU configuration.
algo: ocdreamer
env: {num_envs: 16}
run: {replay_ratio: 0.5, learning_starts: 5000}
dreamer: {deter: 4096, stoch: 32, classes: 32, hidden: 512}
