"""``comet slots show``: run a random-policy episode, extract slots with temporal seeding
and draw each slot's attention map beside the frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from comet.envs import TASKS, make_env
from comet.errors import torch_device
from comet.report.slot_maps import slot_map_grid
from comet.slots.checkpoint import load_extractor


def show_slots(checkpoint: str, task: str, out: str | Path, frames: int = 6, seed: int = 0,
               device: str = "cpu") -> Path:
    extractor = load_extractor(checkpoint, torch_device(device))
    # our tasks render at the extractor's size; other envs' frames are resized by encode()
    kwargs = {"render_size": extractor.config.image_size} if task in TASKS else {}
    env = make_env(task, **kwargs)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    images, maps, slots = [], [], None
    with torch.no_grad():
        for _ in range(frames):
            batch = torch.from_numpy(obs[None]).to(device)
            slots, masks = extractor.encode(batch, slots)
            images.append(obs)
            maps.append(masks[0].cpu().numpy())
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    env.close()
    return slot_map_grid(np.stack(images), np.stack(maps), out,
                         titles=[f"t={t}" for t in range(len(images))])
