"""Cost per env step of each algorithm's CPU config on one thread, measured in one run
(issue 24: UniZero's encoder must keep it within 1.5x of COMET's CPU config; issue 29:
the throughput of the model-based baselines beside COMET's).

Each variant trains ``--steps`` env steps of a task from scratch (collection, gradient
steps at the config's replay ratio from the first step, no evaluation) and is timed;
the table gives seconds per 1k env steps, env steps/s, gradient steps/s of the learner
alone, and the cost's ratio to the first variant (COMET).

    python benchmarks/algo_cost.py [--steps 1000] [--task ObjectGoal] [--extractor PATH]
        [--variant NAME=OVERRIDES ...]

A variant is a name and space-separated dotted overrides or config files (``.yaml``)
layered over ``configs/cpu/base.yaml``
(``--variant "u16=algo=unizero model.encoder_channels=[16,32,32,32]"``); without
--variant: COMET, UniZero at LightZero's encoder and at the CPU configs', OCRL-PPO
(whose first update comes at 2048 env steps: below that, --steps times its collection
alone) and OCDreamer.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from comet.config import load_config
from comet.train.config import TrainConfig
from comet.train.run import train

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = {
    "comet": "",
    "unizero_lightzero_cnn": "algo=unizero",
    "unizero_cpu": str(ROOT / "configs/cpu/unizero.yaml"),
    "ocrl_ppo": str(ROOT / "configs/cpu/ocrl_ppo.yaml"),
    "ocdreamer": str(ROOT / "configs/cpu/ocdreamer.yaml"),
}


def cost(overrides: list[str], task: str, steps: int, extractor: str
         ) -> tuple[float, float]:
    """(seconds per 1k env steps, the learner's gradient steps per second) of a fresh
    run."""
    files = [ROOT / "configs/cpu/base.yaml"] + [o for o in overrides if o.endswith(".yaml")]
    values = [o for o in overrides if not o.endswith(".yaml")]
    slots = [] if extractor == "oracle" or "algo=unizero" in values else [
        f"slots.extractor={extractor}"]
    config = load_config(TrainConfig, files, [
        f"env.task={task}", f"run.total_env_steps={steps}", f"run.checkpoint_every={steps}",
        f"eval.every={10 * steps}", "eval.episodes=1", "eval.envs=1", "run.learning_starts=0",
        *slots, *values])
    with tempfile.TemporaryDirectory() as out:
        tic = time.time()
        summary = train(config, Path(out) / "run", progress=False)  # a 1-episode eval: ~1 s
        seconds = time.time() - tic
        grad_steps = json.loads((Path(out) / "run" / "latest.json").read_text())[
            "counters"]["grad_steps"]
        learning = summary["learn_minutes"] * 60
        return seconds / steps * 1000, grad_steps / learning if learning else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--task", default="ObjectGoal")
    parser.add_argument("--extractor", default="oracle")
    parser.add_argument("--variant", action="append", default=None, help="NAME=OVERRIDES")
    args = parser.parse_args()
    variants = DEFAULTS if args.variant is None else dict(
        v.split("=", 1) for v in args.variant)
    base = None
    print(f"| variant | s per 1k env steps | env steps/s | gradient steps/s | "
          f"ratio to {next(iter(variants))} | load |\n|---|---|---|---|---|---|")
    for name, overrides in variants.items():
        seconds, updates = cost(overrides.split(), args.task, args.steps, args.extractor)
        base = base or seconds
        print(f"| {name} | {seconds:.1f} | {1000 / seconds:.1f} | {updates:.2f} | "
              f"{seconds / base:.2f} | {os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
