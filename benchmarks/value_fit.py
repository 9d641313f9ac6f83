"""How well a run's newest world model knows values and episode ends, read on its own
replay buffer (the newest checkpoint's, so the run must have kept one). Any task.

    python benchmarks/value_fit.py --run runs/learn_object_goal/extractor [--parts 8]

Prints (1) for the buffer cut into ``--parts`` by age (oldest first), the correlation
and mean error of the network's value against the discounted return that each step of a
terminated episode went on to get (teacher-forced over each episode's first blocks; how
well the values fit data seen often against data seen rarely); (2) at the ends of the
newest terminated episodes: the reward predicted for the last step, the value of the
terminal state imagined from the state before it and of the real terminal state.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from comet.config import load_config
from comet.train.buffer import Segment
from comet.train.checkpoint import load_checkpoint
from comet.train.config import TrainConfig
from comet.train.run import Trainer


def discounted_returns(seg: Segment, discount: float) -> np.ndarray:
    out, g = np.zeros(len(seg)), 0.0
    for j in range(len(seg) - 1, -1, -1):
        g = seg.rewards[j] + discount * g
        out[j] = g
    return out


@torch.no_grad()
def value_fit(t: Trainer, segments: list[Segment], blocks: int) -> tuple[float, float, int]:
    """(correlation, mean |error|, steps) of values against returns on terminated segments."""
    wm, values, returns = t.net.world_model, [], []
    for seg in segments:
        if not seg.terminated:
            continue
        n = min(len(seg), blocks)
        out = wm(t.net.encode(torch.as_tensor(seg.states[None, :n], device=t.device)),
                 torch.as_tensor(seg.actions[None, :n], device=t.device))
        values.append(wm.value_scalar(out.prediction.value)[0].cpu().numpy())
        returns.append(discounted_returns(seg, t.config.search.discount)[:n])
    if not values:
        return np.nan, np.nan, 0
    v, z = np.concatenate(values), np.concatenate(returns)
    return float(np.corrcoef(v, z)[0, 1]), float(np.abs(v - z).mean()), len(v)


def history(t: Trainer, seg: Segment, end: int, context: int):
    """A root's inputs: up to ``context`` blocks ending at state ``end``, the actions between."""
    lo = max(0, end + 1 - context)
    slots = t.net.encode(torch.as_tensor(seg.states[None, lo:end + 1], device=t.device))
    actions = (torch.as_tensor(seg.actions[None, lo:end], device=t.device) if end > lo
               else None)
    return slots, actions


@torch.no_grad()
def episode_ends(t: Trainer, segments: list[Segment]) -> dict[str, np.ndarray]:
    """At each terminated segment's last step, from its history of context_length blocks."""
    wm, c = t.net.world_model, t.config.acting.context_length
    rows: dict[str, list] = {k: [] for k in ("reward", "true reward", "imagined", "real")}
    for seg in segments:
        if not seg.terminated:
            continue
        last = len(seg) - 1
        slots, actions = history(t, seg, last, c)
        _, context = wm.initial_inference(slots, actions)
        action = torch.as_tensor(seg.actions[last:last + 1], device=t.device)
        dynamics, imagined, _ = wm.recurrent_inference(context, slots[:, -1], action)
        real, _ = wm.initial_inference(*history(t, seg, last + 1, c))
        rows["reward"].append(wm.reward_scalar(dynamics.reward).item())
        rows["true reward"].append(float(seg.rewards[last]))
        rows["imagined"].append(wm.value_scalar(imagined.value).item())
        rows["real"].append(wm.value_scalar(real.value).item())
    return {k: np.array(v) for k, v in rows.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a run directory (with config.yaml)")
    parser.add_argument("--parts", type=int, default=8)
    parser.add_argument("--ends", type=int, default=300, help="newest segments for (2)")
    args = parser.parse_args()
    out = Path(args.run)
    if not (out / "config.yaml").is_file():
        raise SystemExit(f"{out} is not a training run (config.yaml is missing)")
    config = load_config(TrainConfig, out / "config.yaml")
    t = Trainer(config, fit_slots=False)
    state, buffer, counters, _ = load_checkpoint(out, config.replay.capacity, t.device)
    t.load_state_dict(state)
    t.net.eval()
    segs = buffer.segments
    blocks = config.replay.unroll_steps + config.replay.td_steps
    print(f"{out} at {counters['env_steps']} env steps; buffer of {len(buffer)} transitions "
          f"in {len(segs)} segments")
    print("buffer part (oldest first)  value-return correlation  mean |error|  steps")
    for i in range(args.parts):
        part = segs[i * len(segs) // args.parts:(i + 1) * len(segs) // args.parts]
        corr, err, n = value_fit(t, part, blocks)
        print(f"{i + 1:>26}  {corr:24.3f}  {err:12.3f}  {n:5d}")
    ends = episode_ends(t, segs[-args.ends:])
    print(f"episode ends in the newest {args.ends} segments: predicted (true)")
    for name, chosen in (("rewarded", ends["true reward"] > 0), ("unrewarded",
                                                                 ends["true reward"] <= 0)):
        if chosen.any():
            e = {k: v[chosen].mean() for k, v in ends.items()}
            print(f"  {name} ends (n={chosen.sum()}): last step's reward {e['reward']:.3f} "
                  f"({e['true reward']:.3f}), value of the imagined terminal state "
                  f"{e['imagined']:.3f} and of the real one {e['real']:.3f} (0)")


if __name__ == "__main__":
    main()
