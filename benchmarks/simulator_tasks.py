"""The simulator tasks' throughput and their random policy (issue 27): steps/s of each at
64x64 (without and with masks), without the camera (``pixels=False``, what runs on
oracle slots step; "-" where the task renders in its engine either way) and at the
paper's resolution, and a uniform random
policy's return and success over ``--episodes`` episodes (mean and standard error, the
return also as the paper's normalized score).

    python benchmarks/simulator_tasks.py [--episodes 100] [--seconds 5] [--tasks A,B]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from comet.envs import make_env, pixels_optional
from comet.report.scores import PAPER_TASKS

# task -> its kwargs at the paper's resolution (Defend The Line: 336x336 from a 640x480
# screen, the paper's DINOv2 input; Object Reaching: OCRL's 320x240 render resized to 64;
# Block Lifting: 256x256, 224 of it to the encoder; Cube Pushing: 224x224)
TASKS = {"DefendTheLine": {"render_size": 336, "screen": "RES_640X480"},
         "ObjectReaching": {"render_from": (320, 240)},
         "BlockLifting": {"render_size": 256},
         "CubePushing": {"render_size": 224}}


def steps_per_second(task: str, seconds: float, **kwargs) -> float:
    env = make_env(task, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        n += 1
        if terminated or truncated:
            env.reset()
    env.close()
    return n / (time.perf_counter() - start)


def random_policy(task: str, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    env = make_env(task)
    env.action_space.seed(0)
    returns, successes = [], []
    for e in range(episodes):
        env.reset(seed=e)
        total = 0.0
        while True:
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            total += reward
            if terminated or truncated:
                break
        returns.append(total)
        successes.append(bool(info.get("is_success", False)))
    env.close()
    return np.array(returns), np.array(successes, float)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated")
    args = parser.parse_args()
    tasks = args.tasks.split(",")
    unknown = set(tasks) - set(TASKS)
    if unknown:
        parser.error(f"unknown tasks {sorted(unknown)}; use some of {list(TASKS)}")
    print(f"load average {os.getloadavg()[0]:.2f}")
    print("| task | steps/s 64x64 | with masks | no camera | paper resolution | random return "
          "(normalized) | random success |\n|---|---|---|---|---|---|---|")
    for task in tasks:
        paper = TASKS[task]
        fast = steps_per_second(task, args.seconds)
        masked = steps_per_second(task, args.seconds, masks=True)
        blind = (f"{steps_per_second(task, args.seconds, pixels=False):.0f}"
                 if pixels_optional(task) else "-")
        big = steps_per_second(task, args.seconds, **paper)
        returns, successes = random_policy(task, args.episodes)
        se = returns.std(ddof=1) / np.sqrt(len(returns))
        norm = PAPER_TASKS[task].normalizer
        print(f"| {task} | {fast:.0f} | {masked:.0f} | {blind} | {big:.0f} | "
              f"{returns.mean():.2f} +- {se:.2f} ({returns.mean() / norm:.3f}) | "
              f"{successes.mean():.2f} |", flush=True)


if __name__ == "__main__":
    main()
