# OCDreamer (comet/baselines/ocdreamer.py) at a CPU scale: per-slot states and graph
# networks 64 wide (the dev branch's: deter 4096, hidden 1024, graph 512). The world
# model first: chunks of 16 x 16 records, imagination from 64 of their 256 posterior
# states, one gradient step per 6 env steps (twice the steps at half the cost each), so
# that a run costs about what COMET's CPU config does (measured); the world model's
# learning rate 1e-3, the actor's and critic's 3e-4 (a third, the dev branch's ratio),
# for a budget of about 10,000 gradient steps. Found on Object Goal with oracle slots,
# the fifth setting tried (0.73 / 0.90 at 30k / 35k; why the others did not learn:
# docs/decisions.md#ocdreamer-tuning). A task's discount comes from its own config
# (Object Goal's 0.95). Layer it over a task's CPU config; the search, model and optim
# sections are unused. Whole episodes per replay segment: a segment boundary would read
# as an episode start (the 2D tasks' episodes fit the 100 of their configs; Object
# Reaching's 125 do not).
algo: ocdreamer
run: {replay_ratio: 0.1667, learning_starts: 1000}
replay: {segment_length: 1000}
dreamer: {deter: 64, hidden: 64, batch_size: 16, batch_length: 16, imag_starts: 64,
          model_lr: 0.001, actor_lr: 0.0003, critic_lr: 0.0003}
