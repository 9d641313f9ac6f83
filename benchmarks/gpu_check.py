"""COMET at the paper's sizes on a GPU, in a few minutes: collection and learner speed
and peak memory, the check to run wherever a GPU is lent (issue 26).

Object Goal with the paper config (K = 6 slots of 192 from a randomly initialised SLATE
on the device, 8 collector envs, 50 simulations, batch 128, 10-block context):

    bash benchmarks/gpu_check.sh                 # --device cuda, under 5 minutes
    bash benchmarks/gpu_check.sh --compile       # the search's network step compiled
    python benchmarks/gpu_check.py --device cpu --warmup 2 --steps 2 --learner-steps 1

prints env steps/s of the collector, learner steps/s, the network's share of acting
time, the peak GPU memory and the load average beside them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch
from throughput import collection_rate, learner_rate

from comet.config import load_config
from comet.errors import torch_device
from comet.slots import build_extractor, save_extractor
from comet.train.config import TrainConfig
from comet.train.run import Trainer

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper" / "object_goal.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--warmup", type=int, default=10, help="steps that fill the histories")
    parser.add_argument("--steps", type=int, default=20, help="timed collection steps")
    parser.add_argument("--learner-steps", type=int, default=20)
    parser.add_argument("--compile", action="store_true",
                        help="compile=true (its compile falls in the warm-up steps)")
    args = parser.parse_args()
    device = torch_device(args.device)
    torch.manual_seed(0)
    tic = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        slate = Path(tmp) / "slate.safetensors"
        save_extractor(build_extractor("slate"), slate)  # OCRL's configuration, random weights
        config = load_config(TrainConfig, CONFIG, [
            f"slots.extractor={slate}", f"device={args.device}", "search.num_simulations=50",
            "optim.batch_size=128", f"compile={str(args.compile).lower()}"])
        trainer = Trainer(config)
        try:
            if device.type == "cuda":
                torch.cuda.reset_peak_memory_stats(device)
            rate = collection_rate(trainer, args.warmup, args.steps)
            seconds = learner_rate(trainer, args.learner_steps)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
        finally:
            trainer.close()
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    peak = (f"{torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB"
            if device.type == "cuda" else "-")
    print(f"device {name}, compile={args.compile}, load average {os.getloadavg()[0]:.2f}, "
          f"{time.time() - tic:.0f} s in all")
    print(f"collection: {rate['env_steps_per_s']:.1f} env steps/s (8 envs, 50 simulations), "
          f"network {rate['network_share']:.0%} of it")
    print(f"learner: {1 / seconds:.2f} steps/s ({seconds:.3f} s per batch-128 step)")
    print(f"peak GPU memory: {peak}")


if __name__ == "__main__":
    main()
