# OCDreamer (comet/baselines/ocdreamer.py) at a CPU scale: per-slot states and graph
# networks 64 wide (the dev branch's: deter 4096, hidden 1024, graph 512), chunks of
# 16 x 32 records, imagination from 128 of their 512 posterior states, one gradient step
# per 12 env steps, so that a run costs about what COMET's CPU config does (measured);
# learning rates 3x the dev branch's, the actor's a third of the world model's, for a
# budget of about 5,000 gradient steps (why: docs/decisions.md#ocdreamer). Layer it over
# a task's CPU config; the search, model and optim sections are unused. Whole episodes
# per replay segment: a segment boundary would read as an episode start (the 2D tasks'
# episodes fit the 100 of their configs; Object Reaching's 125 do not).
algo: ocdreamer
run: {replay_ratio: 0.0833, learning_starts: 1000}
replay: {segment_length: 1000}
dreamer: {deter: 64, hidden: 64, batch_size: 16, batch_length: 32, imag_starts: 128,
          model_lr: 0.0003, actor_lr: 0.0001, critic_lr: 0.0001}
