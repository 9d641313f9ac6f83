"""Collection and learner speed at the paper's sizes on Object Goal, against the
authors' release measured on this machine with the same settings (K = 6 slots of 192,
8 collector envs, 10-block context, one torch thread, randomly initialised SLATE):
1.1 env steps/s at 25 simulations, 0.68 at 50, and 7.7 s per batch-128 learner step.

    python benchmarks/paper_size_speed.py [--steps 10] [--learner-steps 3]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from throughput import collection_rate, learner_rate

from comet.config import load_config
from comet.slots import build_extractor, save_extractor
from comet.train.config import TrainConfig
from comet.train.run import Trainer

RELEASE = {25: 1.1, 50: 0.68}
RELEASE_LEARNER_SECONDS = 7.7
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper" / "object_goal.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10, help="timed collection steps")
    parser.add_argument("--warmup", type=int, default=10, help="steps that fill the histories")
    parser.add_argument("--learner-steps", type=int, default=3)
    args = parser.parse_args()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        slate = Path(tmp) / "slate.safetensors"
        save_extractor(build_extractor("slate"), slate)  # OCRL configuration, random weights
        print("COMET at paper sizes, Object Goal, random SLATE (6 x 192), 8 envs, 1 thread")
        print(f"{'simulations':>11s} {'env steps/s':>12s} {'release':>8s} {'speed-up':>9s} "
              f"{'network share':>14s}")
        trainer = None
        for sims in (25, 50):
            config = load_config(TrainConfig, CONFIG, [f"slots.extractor={slate}", "threads=1",
                                                      f"search.num_simulations={sims}",
                                                      "optim.batch_size=128"])
            trainer = Trainer(config)
            rate = collection_rate(trainer, args.warmup, args.steps)
            print(f"{sims:11d} {rate['env_steps_per_s']:12.2f} {RELEASE[sims]:8.2f} "
                  f"{rate['env_steps_per_s'] / RELEASE[sims]:8.1f}x "
                  f"{rate['network_share']:13.0%}")
            if sims == 50:
                seconds = learner_rate(trainer, args.learner_steps)
                print(f"learner: {seconds:.2f} s per batch-128 step (H=10); release "
                      f"{RELEASE_LEARNER_SECONDS} s: {RELEASE_LEARNER_SECONDS / seconds:.1f}x")
            trainer.close()


if __name__ == "__main__":
    main()
