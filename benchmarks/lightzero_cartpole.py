"""LightZero 0.2.0's UniZero on CartPole-v1 at the peer settings, for the fidelity check
of our UniZero (benchmarks/unizero_fidelity.py). Runs only inside LightZero's own venv
(the install recipe: ../shared/reference/lightzero_peer.md), which cannot import comet.

Its stock ``zoo/classic_control/cartpole/config/cartpole_unizero_config.py``, changed to
the settings of the speed peer (50 simulations, batch 64, 8 collector envs collecting 8
episodes per call, replay ratio 0.25, one torch thread, CPU, in-process env manager),
CartPole-v1 instead of its CartPole-v0, no early stop, and an evaluation on
``--eval-episodes`` greedy episodes about every ``--eval-every`` env steps (LightZero
counts its evaluation interval in learner iterations: env steps x replay ratio).
Evaluations land in OUT's TensorBoard log as ``evaluator_step/reward_mean``.

    PEER/bin/python benchmarks/lightzero_cartpole.py --seed 0 --steps 20000 --out DIR
"""

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")


def peer_config(out: str, eval_episodes: int, eval_every: int):
    """LightZero's (main_config, create_config) at the peer settings (the docstring)."""
    from zoo.classic_control.cartpole.config.cartpole_unizero_config import (
        create_config,
        main_config,
    )

    main_config.exp_name = os.path.relpath(out)  # LightZero puts it under ./
    env = main_config.env
    env.env_id = "CartPole-v1"
    env.stop_value = 1e9
    env.evaluator_env_num = env.n_evaluator_episode = eval_episodes
    env.manager.shared_memory = False
    policy = main_config.policy
    policy.num_simulations = 50
    policy.batch_size = 64
    policy.cuda = False
    policy.device = "cpu"
    policy.model.world_model_cfg.device = "cpu"
    policy.model.world_model_cfg.evaluator_env_num = eval_episodes
    policy.model.world_model_cfg.env_num = max(8, eval_episodes)
    policy.evaluator_env_num = eval_episodes
    policy.eval_freq = max(1, int(eval_every * policy.replay_ratio))
    create_config.env_manager.type = "base"
    return main_config, create_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()

    import torch
    from lzero.entry import train_unizero

    torch.set_num_threads(1)
    train_unizero(list(peer_config(args.out, args.eval_episodes, args.eval_every)),
                  seed=args.seed, max_env_step=args.steps)


if __name__ == "__main__":
    main()
