"""Probes of what slots know: pair each object of an environment's info table with the
slot that holds most of its pixels, then train a small classifier from that slot to
the object's colour or shape. A planner can only tell the target from a distractor of
the same colour if shape survives in the slot; FG-ARI does not show whether it does."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from comet.envs import make_env

COLOUR, SHAPE = 0, 1  # columns of info["objects"]


@torch.no_grad()
def object_slots(extractor, task: str = "ObjectGoal", episodes: int = 150, steps: int = 6,
                 seed: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Random-policy episodes encoded with temporal seeding -> (slots (M, D), object rows
    (M, F)): one pair per object per step, the slot with the largest share of its mask."""
    env = make_env(task, masks=True)
    env.action_space.seed(seed)
    slots_out, rows = [], []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        slots = None
        for _ in range(steps):
            slots, masks = extractor.encode(torch.from_numpy(obs[None]), slots)
            soft = extractor.slot_masks(slots, masks)
            truth = torch.from_numpy(info["masks"][1:]).float()[None]  # (1, N, H, W)
            soft = F.interpolate(soft, size=truth.shape[-2:], mode="bilinear",
                                 align_corners=False)
            owner = torch.einsum("bkhw,bnhw->bnk", soft, truth).argmax(-1)[0]  # (N,)
            slots_out.append(slots[0, owner].double().cpu().numpy())
            rows.append(np.asarray(info["objects"]))
            obs, _, terminated, truncated, info = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    env.close()
    return np.concatenate(slots_out), np.concatenate(rows)


def probe_accuracy(features: np.ndarray, labels: np.ndarray, train_fraction: float = 0.7,
                   hidden: int = 128, steps: int = 1500, seed: int = 0) -> float:
    """Held-out accuracy of a one-hidden-layer MLP trained on the first ``train_fraction``
    of (features, integer labels); features are standardised on the training part."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(features, dtype=torch.float32)
    classes, y = np.unique(labels, return_inverse=True)
    y = torch.as_tensor(y)
    n = int(train_fraction * len(x))
    if n < 1 or n == len(x):
        raise ValueError(f"need samples on both sides of train_fraction, got {len(x)}")
    mean, std = x[:n].mean(0), x[:n].std(0) + 1e-6
    x = (x - mean) / std
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], hidden), torch.nn.ReLU(),
                              torch.nn.Linear(hidden, len(classes)))
    for p in net.parameters():  # seeded, whatever the global RNG holds
        torch.nn.init.normal_(p, std=x.shape[1] ** -0.5 if p.dim() > 1 else 0.0, generator=gen)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(steps):
        loss = F.cross_entropy(net(x[:n]), y[:n])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((net(x[n:]).argmax(1) == y[n:]).float().mean())
