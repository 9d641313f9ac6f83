"""How many rewarded records does OCDreamer's reward readout need? A sparse-reward check.

A uniform random policy plays a task with the config's slots (oracle by default); each
recorded step's slots after the step are paired with the reward that step paid. The
readout OCDreamer uses for its reward (comet/baselines/ocdreamer.py's ``SlotReadout``: a
graph network over slots, their mean, an MLP; two-hot symlog output), and for comparison
an MLP on all slots flattened, are trained on these pairs alone, with no world model in
between, on batches drawn uniformly (as replay draws them) or half from rewarded records.
Printed every ``--every`` steps: the mean prediction at rewarded records and elsewhere.

    python benchmarks/reward_readout.py [--task-config configs/cpu/object_goal.yaml]
        [--env-steps 10000] [--steps 2000] [--batch 256] [--lr 1e-3]

(docs/decisions.md#ocdreamer-tuning: on Object Goal, 1% of records rewarded, uniform
batches told nothing apart in 1,000 steps; half-rewarded ones gave 0.77 against 0.23 at
500 and 0.94 against 0.05 at 1,000, ``--steps 1000``.)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from comet.baselines.dreamer_math import SymlogTwoHot
from comet.baselines.ocdreamer import SlotReadout
from comet.baselines.slot_gnn import mlp
from comet.config import load_config
from comet.train.actor import RandomActor
from comet.train.config import TrainConfig
from comet.train.run import build_task

ROOT = Path(__file__).resolve().parents[1]


class RecordedRandomActor(RandomActor):
    """The uniform random policy with its (uniform) policy recorded, so that its steps
    can be stored as segments; discrete actions."""

    def act(self, greedy: bool, temperature: float):
        actions, _, values, child = super().act(greedy, temperature)
        n = self.envs.single_action_space.n
        return actions, np.full((self.num_envs, n), 1 / n, np.float32), values, child


def random_records(config: TrainConfig, env_steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(slots after each step (N, K, D), the reward it paid (N,)) from a random policy."""
    envs, eval_envs, states = build_task(config, "cpu")
    try:
        actor = RecordedRandomActor(envs, states, record=True, seed=config.seed)
        after, rewards, steps = [], [], 0
        while steps < env_steps:
            for seg in actor.step()[1]:
                after.append(seg.states[1:])
                rewards.append(seg.rewards)
                steps += len(seg)
    finally:
        envs.close()
        eval_envs.close()
    return (torch.as_tensor(np.concatenate(after)).float(),
            torch.as_tensor(np.concatenate(rewards)).float())


def train(head: torch.nn.Module, slots, rewards, balanced: bool, args) -> list[tuple]:
    """Two-hot regression of rewards -> [(step, mean prediction rewarded, elsewhere)]."""
    two_hot = SymlogTwoHot(255)
    opt = torch.optim.Adam(head.parameters(), lr=args.lr)
    rng = torch.Generator().manual_seed(0)
    rewarded = rewards > 0
    pos, neg = torch.nonzero(rewarded).squeeze(1), torch.nonzero(~rewarded).squeeze(1)
    rows = []
    for step in range(1, args.steps + 1):
        if balanced:
            half = args.batch // 2
            idx = torch.cat([pos[torch.randint(len(pos), (half,), generator=rng)],
                             neg[torch.randint(len(neg), (args.batch - half,), generator=rng)]])
        else:
            idx = torch.randint(len(slots), (args.batch,), generator=rng)
        loss = two_hot.loss(head(slots[idx]), rewards[idx]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % args.every == 0:
            with torch.no_grad():
                predicted = two_hot.mean(head(slots))
            rows.append((step, predicted[rewarded].mean().item(),
                         predicted[~rewarded].mean().item()))
    return rows


class FlatMLP(torch.nn.Module):
    def __init__(self, slots: int, dim: int, hidden: int):
        super().__init__()
        self.net = mlp(slots * dim, hidden, 255, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.flatten(-2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task-config", default=str(ROOT / "configs/cpu/object_goal.yaml"))
    parser.add_argument("--env-steps", type=int, default=10_000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--hidden", type=int, default=64, help="OCDreamer's CPU width")
    parser.add_argument("--every", type=int, default=250)
    parser.add_argument("overrides", nargs="*", help="config overrides (key=value)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = load_config(TrainConfig, args.task_config, ["algo=ocdreamer", *args.overrides])
    tic = time.perf_counter()
    slots, rewards = random_records(config, args.env_steps)
    print(f"{len(rewards)} records, {int((rewards > 0).sum())} rewarded "
          f"({(rewards > 0).float().mean():.2%}); collected in {time.perf_counter() - tic:.0f} s")
    k, d = slots.shape[1:]
    heads = {"graph readout": lambda: SlotReadout(d, 255, args.hidden, zero_output=True),
             "flat MLP": lambda: FlatMLP(k, d, 4 * args.hidden)}
    for name, make in heads.items():
        for balanced in (False, True):
            tic = time.perf_counter()
            rows = train(make(), slots, rewards, balanced, args)
            print(f"{name}, {'half rewarded' if balanced else 'uniform'} batches of "
                  f"{args.batch}, lr {args.lr} ({time.perf_counter() - tic:.0f} s):")
            for step, at_rewarded, elsewhere in rows:
                print(f"  step {step}: {at_rewarded:.3f} at rewarded records, "
                      f"{elsewhere:.4f} elsewhere")


if __name__ == "__main__":
    main()
