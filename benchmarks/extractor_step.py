"""The pretrained-slot path of one vector-env step, on one thread: the extractor's encode
(seeded with the previous slots), its decoder's masks at image resolution and each
slot's appearance features (what COMET and OCRL-PPO compute per step with
`configs/cpu/pretrained_slots.yaml`), on ``--envs`` frames of a task.

    python benchmarks/extractor_step.py [--extractor docs/results/2d_cpu/extractor.safetensors]
        [--envs 4] [--rounds 3] [--baseline DIR]

``--baseline DIR``: a checkout of another commit (``git worktree add --detach DIR REV``),
measured by this same script with DIR's code, in alternated rounds (this tree, then
DIR's); prints each round's milliseconds, the medians and their ratio, and the largest
difference between the two trees' features (they must agree to float rounding).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(extractor: str, envs: int, calls: int, out: str) -> float:
    """Milliseconds per step (median of 5 blocks of ``calls``); saves the features."""
    import numpy as np
    import torch

    from comet.envs import make_env
    from comet.slots.appearance import slot_appearance
    from comet.slots.checkpoint import load_extractor
    from comet.slots.extractor import to_images

    torch.set_num_threads(1)
    ex = load_extractor(extractor).eval()
    env = make_env("ObjectGoal")
    env.reset(seed=0)
    env.action_space.seed(0)
    x = torch.as_tensor(np.stack([env.step(env.action_space.sample())[0]
                                  for _ in range(envs)]))
    with torch.no_grad():
        torch.manual_seed(0)
        prev, _ = ex.encode(x)

        def step():
            slots, masks = ex.encode(x, prev)
            masks = ex.slot_masks(slots, masks)
            return slot_appearance(to_images(x, ex.config.image_size).float(), masks.float())

        torch.manual_seed(1)
        np.save(out, step().numpy())
        blocks = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(calls):
                step()
            blocks.append((time.perf_counter() - start) / calls * 1e3)
    return statistics.median(blocks)


def run_in(tree: Path, args, out: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    result = subprocess.run(
        [sys.executable, __file__, "--measure", out,
         "--extractor", str(Path(args.extractor).resolve()),
         "--envs", str(args.envs), "--calls", str(args.calls)],
        env=env, cwd=tree, check=True, capture_output=True, text=True)
    return json.loads(result.stdout.strip().splitlines()[-1])["ms"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--extractor", default=str(ROOT / "docs/results/2d_cpu/extractor.safetensors"))
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--calls", type=int, default=50)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--baseline", type=Path, default=None)
    p.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.measure:
        print(json.dumps({"ms": measure(args.extractor, args.envs, args.calls, args.measure)}))
        return
    import numpy as np

    trees = {"here": ROOT} | ({"baseline": args.baseline.resolve()} if args.baseline else {})
    times = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, tree in trees.items():
                times[name].append(run_in(tree, args, f"{tmp}/{name}.npy"))
            print(f"round {r + 1}: " + ", ".join(f"{n} {t[-1]:.2f} ms" for n, t in times.items())
                  + f" (load {os.getloadavg()[0]:.2f})", flush=True)
        here = statistics.median(times["here"])
        line = f"{args.envs} frames a step: here {here:.2f} ms ({here / args.envs:.2f} per frame)"
        if args.baseline:
            base = statistics.median(times["baseline"])
            diff = np.abs(np.load(f"{tmp}/here.npy") - np.load(f"{tmp}/baseline.npy")).max()
            line += (f", baseline {base:.2f} ms: {base / here:.2f}x; largest feature "
                     f"difference {diff:.2e}")
        print(line)


if __name__ == "__main__":
    main()
