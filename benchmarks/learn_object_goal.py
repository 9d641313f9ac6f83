"""Learning benchmark on Object Goal (issue 6): COMET with oracle slots, and optionally
with a pretrained extractor, at the CPU scale of ``configs/cpu/object_goal.yaml``;
a uniform random policy's success is measured beside them.

Targets: >= 0.9 evaluation success within 100k env steps with oracle slots, >= 0.8
with an extractor trained on this machine.

    python benchmarks/learn_object_goal.py [--extractor PATH] [--recipe YAML] [--max-minutes 60]
        [--resume]

``--recipe`` layers a config file over the task's (for a pretrained extractor:
``configs/cpu/object_goal_pretrained_slots.yaml``).

``--resume`` continues the run in --out (after a time limit), overrides applied.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from comet.config import load_config
from comet.envs import make_env
from comet.train.config import TrainConfig
from comet.train.run import train

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "cpu" / "object_goal.yaml"


def random_success(episodes: int = 300, seed: int = 0) -> float:
    env = make_env("ObjectGoal")
    env.action_space.seed(seed)
    wins = 0
    for e in range(episodes):
        env.reset(seed=seed + e)
        while True:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            if terminated or truncated:
                wins += info["is_success"]
                break
    return wins / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extractor", default="oracle")
    parser.add_argument("--max-minutes", type=float, default=None)
    parser.add_argument("--recipe", default=None, help="a config file layered over the task's")
    parser.add_argument("--out", default="runs/learn_object_goal")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("overrides", nargs="*", help="TrainConfig values (dotted keys)")
    args = parser.parse_args()
    name = "oracle" if args.extractor == "oracle" else "extractor"
    overrides = [f"slots.extractor={args.extractor}", *args.overrides]
    if args.max_minutes is not None:
        overrides.append(f"run.max_minutes={args.max_minutes}")
    out = Path(args.out) / name
    if args.resume:
        config = load_config(TrainConfig, out / "config.yaml", overrides)
    else:
        config = load_config(TrainConfig, [CONFIG] + ([args.recipe] if args.recipe else []),
                             overrides)
    summary = train(config, out, resume=args.resume, overwrite=not args.resume, progress=False)
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    curve = [(x["step"], x["eval/success_rate"]) for x in lines if "eval/success_rate" in x]
    rates = [x["collect_steps_per_s"] for x in lines if "collect_steps_per_s" in x]
    result = {"slots": name, "final_success": summary.get("success_rate"),
              "best_success": max(s for _, s in curve) if curve else None,
              "eval_curve": curve, "env_steps": summary["env_steps"],
              "wall_minutes": summary["wall_minutes"],
              "learn_minutes": summary["learn_minutes"],
              "collect_env_steps_per_s": float(np.nanmean(rates)) if rates else None,
              "session_env_steps": summary["session_env_steps"],
              "env_steps_per_s_overall": (summary["session_env_steps"]
                                          / (60 * summary["wall_minutes"])),
              "random_policy_success": random_success()}
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
