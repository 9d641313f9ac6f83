"""Single-process environment throughput of the 2D tasks (goal: >= 2,000 steps/s at 64x64).

For each task: steps/s of the raw env and of ``gym.make`` (with gymnasium's checker and
order-enforcing wrappers), random actions, resets included. As a baseline measured in
the same run, the frames/s of OCRL-style rendering of the same scenes (PIL polygons on a
640 px canvas, LANCZOS-downsampled to 64 px) is printed with our renderer's speed-up.

    python benchmarks/env_speed.py [--seconds 3] [--render-size 64]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

from comet.envs import SHAPE_TASKS  # the simulator tasks: benchmarks/simulator_tasks.py
from comet.envs.sprites import RGB, SHAPE_PATHS, SHAPES


def steps_per_second(env, seconds: float) -> float:
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(env.action_space.n, size=100_000)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions[n % 90_000 : n % 90_000 + 1000]:
            _, _, terminated, truncated, _ = env.step(int(a))
            if terminated or truncated:
                env.reset()
        n += 1000
    return n / (time.perf_counter() - start)


def pil_frame(objects: np.ndarray, size: int, canvas: int = 640):
    """The OCRL way: draw large with PIL, downsample with LANCZOS, flip so y points up."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (canvas, canvas))
    draw = ImageDraw.Draw(image)
    for colour, shape, scale, x, y in objects:
        path = (SHAPE_PATHS[SHAPES[int(shape)]] * scale + (x, y)) * canvas
        draw.polygon([tuple(p) for p in path], fill=tuple(int(c) for c in RGB[int(colour)]))
    small = image.resize((size, size), Image.LANCZOS).transpose(Image.FLIP_TOP_BOTTOM)
    return np.asarray(small)


def frames_per_second(render, seconds: float) -> float:
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        render()
        n += 1
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--render-size", type=int, default=64)
    args = parser.parse_args()
    print(f"{'task':20s} {'raw steps/s':>12s} {'gym.make steps/s':>17s} "
          f"{'our frames/s':>13s} {'PIL frames/s':>13s} {'speed-up':>9s} {'load':>5s}")
    for task in SHAPE_TASKS:
        env = gym.make(f"comet/{task}-v0", render_size=args.render_size)
        raw = env.unwrapped
        made = steps_per_second(env, args.seconds)
        raw_sps = steps_per_second(raw, args.seconds)
        raw.reset(seed=1)
        objects = raw.objects()

        def ours(raw=raw):
            raw._background = None  # redraw every sprite, as a fair per-frame comparison
            return raw._observation()

        ours_fps = frames_per_second(ours, args.seconds / 2)
        try:
            pil_fps = frames_per_second(lambda o=objects: pil_frame(o, args.render_size),
                                        args.seconds / 2)
            pil = f"{pil_fps:13.0f} {ours_fps / pil_fps:8.1f}x"
        except ImportError:
            pil = f"{'(no Pillow)':>13s} {'':>9s}"
        print(f"{task:20s} {raw_sps:12.0f} {made:17.0f} {ours_fps:13.0f} {pil} "
              f"{os.getloadavg()[0]:5.1f}")


if __name__ == "__main__":
    main()
