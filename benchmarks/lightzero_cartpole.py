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

LightZero's loop ends after the collect that passes ``--steps``, before the next
evaluation (its last one came at 17k of 20k env steps), so the final checkpoint (the
learner's ``after_run`` one) is then evaluated with LightZero's own ``eval_muzero``, on
the evaluation episodes of the periodic evaluations (the evaluator env's seed), and
written to OUT/final_eval.json with the run's last env step. ``--final-eval-only`` does
that alone, for a run that has finished.

    PEER/bin/python benchmarks/lightzero_cartpole.py --seed 0 --steps 20000 --out DIR
"""

import argparse
import glob
import json
import os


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


def last_env_step(out: str) -> int:
    """The env step of the run's last collect, from its TensorBoard log."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    steps = [0]
    for path in glob.glob(f"{out}*/log/serial/events*"):
        events = EventAccumulator(path)
        events.Reload()
        if "collector_step/episode_count" in events.Tags()["scalars"]:
            steps += [e.step for e in events.Scalars("collector_step/episode_count")]
    return max(steps)


def final_evaluation(out: str, seed: int, eval_episodes: int) -> None:
    from lzero.entry import eval_muzero

    final = max(glob.glob(f"{out}/ckpt/iteration_*.pth.tar"),
                key=lambda p: int(p.rsplit("_", 1)[1].split(".")[0]))
    config = peer_config(os.path.join(out, "final_eval"), eval_episodes, 1)
    mean, _ = eval_muzero(list(config), seed=seed, model_path=os.path.abspath(final))
    record = {"env_step": last_env_step(out), "return": float(mean),
              "checkpoint": os.path.basename(final), "episodes": eval_episodes}
    with open(os.path.join(out, "final_eval.json"), "w") as f:
        json.dump(record, f, indent=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--out", required=True)
    parser.add_argument("--final-eval-only", action="store_true")
    args = parser.parse_args()

    os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch, which reads it
    import torch
    from lzero.entry import train_unizero

    torch.set_num_threads(1)
    if not args.final_eval_only:
        train_unizero(list(peer_config(args.out, args.eval_episodes, args.eval_every)),
                      seed=args.seed, max_env_step=args.steps)
    final_evaluation(args.out, args.seed, args.eval_episodes)


if __name__ == "__main__":
    main()
