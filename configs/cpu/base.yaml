# COMET at a CPU scale (smaller width, fewer simulations, shorter context) for the learning
# benchmarks on a 2-core machine; each task's file names its task on top of this. Only
# what differs from the defaults (the paper's sizes) is here; why: docs/decisions.md.
run: {total_env_steps: 100000, checkpoint_every: 10000}
eval: {every: 10000, simulations: 16}
model: {embed_dim: 64, num_heads: 4, dropout: 0.0, support_size: 101, max_blocks: 24}
search: {num_simulations: 16}
acting: {context_length: 4}
replay: {segment_length: 100, unroll_steps: 5, td_steps: 5}
optim: {batch_size: 32, lr: 0.0003}
