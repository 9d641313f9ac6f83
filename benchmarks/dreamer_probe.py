"""Can an OCDreamer run's imagination tell its actions apart? A probe of a checkpoint.

From the posterior states of replayed chunks, each action is imagined one step (the
prior drawn ``--draws`` times) and valued as Q(s, a) = r + discount * continue * V(s');
the spread of Q over actions is the signal the actor's REINFORCE gradient has. Also the
decoder's reconstruction error of the slots (a world model that cannot place the agent
to within one step cannot predict what a step does), the reward head's mean prediction
at the replayed records that were rewarded against the others (a sparse reward the head
has not yet told apart gives imagination nothing to act on), and the actor's
probabilities.

    python benchmarks/dreamer_probe.py RUN_DIR [--chunks 16] [--draws 8]

(docs/decisions.md#ocdreamer-tuning: the CPU config's Object Goal run at 10k env steps
had a spread of 0.0002 with V = 0.20 everywhere.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from comet.baselines.ocdreamer import DreamerTrainer
from comet.baselines.ocrssm import Latent
from comet.baselines.sequence_replay import sample_chunks
from comet.config import load_config
from comet.train.checkpoint import load_checkpoint
from comet.train.config import TrainConfig


@torch.no_grad()
def probe(run: Path, chunks: int, draws: int) -> dict[str, float]:
    config = load_config(TrainConfig, run / "config.yaml", ["env.num_envs=1", "eval.envs=1"])
    trainer = DreamerTrainer(config)
    try:
        state, buffer, counters, _ = load_checkpoint(run, config.replay.capacity, "cpu")
        trainer.load_state_dict({"torch_rng": torch.get_rng_state(), **state})
        net, learner, d = trainer.net, trainer.learner, trainer.s
        batch = sample_chunks(buffer, np.random.default_rng(0), chunks, d.batch_length)
        slots = torch.as_tensor(batch.states).float()
        post, _, _ = net.rssm.observe(slots, net.encode_actions(torch.as_tensor(batch.actions)),
                                      torch.as_tensor(batch.first))
        start = Latent(post.deter.flatten(0, 1), post.stoch.flatten(0, 1))
        n = len(start.deter)
        error = ((net.decoder(start.features) - slots.flatten(0, 1)) ** 2).mean()
        predicted = learner.two_hot.mean(net.reward(start.features))
        rewarded = torch.as_tensor(batch.rewards).flatten() > 0
        q = torch.zeros(n, net.num_actions)
        for a in range(net.num_actions):
            action = torch.zeros(n, net.num_actions)
            action[:, a] = 1
            for _ in range(draws):
                nxt = net.rssm.imagine_step(start, action)
                reward = learner.two_hot.mean(net.reward(nxt.features))
                cont = (net.cont(nxt.features).squeeze(-1) > 0).float()
                value = learner.two_hot.mean(net.critic(nxt.features))
                q[:, a] += (reward + d.discount * cont * value) / draws
        probs = net.policy(start.features).probs
        return {"env_steps": counters["env_steps"], "grad_steps": counters["grad_steps"],
                "states": n, "q_spread_over_actions": (q.max(1).values - q.min(1).values
                                                       ).mean().item(),
                "value_mean": learner.two_hot.mean(net.critic(start.features)).mean().item(),
                "value_std": learner.two_hot.mean(net.critic(start.features)).std().item(),
                "slot_rms_error": error.sqrt().item(),
                "rewarded_records": int(rewarded.sum()),
                "reward_at_rewarded": predicted[rewarded].mean().item(),
                "reward_elsewhere": predicted[~rewarded].mean().item(),
                "policy_max_prob": probs.max(1).values.mean().item(),
                "policy_agrees_with_q": (probs.argmax(1) == q.argmax(1)).float().mean().item()}
    finally:
        trainer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--chunks", type=int, default=16)
    parser.add_argument("--draws", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for key, value in probe(args.run, args.chunks, args.draws).items():
        print(f"{key}: {value:.4f}" if isinstance(value, float) else f"{key}: {value}")


if __name__ == "__main__":
    main()
