"""The simulator tasks' GPU (paper) configs, checked by a short run of the same command
on a CPU with tiny sizes: COMET with the discrete search on Defend The Line and the
sampled search on Object Reaching, Block Lifting and Cube Pushing, OCDreamer on Defend
The Line, SOLD on Object Reaching. Each run trains (finite losses), evaluates greedily
and leaves its checkpoint (resuming is the same code on every task: test_train.py).
Robosuite and ManiSkill take seconds to build an env on a CPU, so their runs have one."""

import json
import math
from pathlib import Path

import pytest

from comet.cli import main
from comet.config import load_config
from comet.train.config import TrainConfig

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"
# short episodes and few steps; everything else as the paper's files set it
SHORT = ["env.num_envs=2", "run.total_env_steps=60", "run.learning_starts=0",
         "run.replay_ratio=0.25", "run.checkpoint_every=60", "run.log_every=20",
         "eval.every=60", "eval.episodes=2", "eval.envs=1", "eval.simulations=2",
         "env.kwargs={max_steps: 15, render_size: 16}"]  # oracle slots: pixels unused
TINY = {
    "comet": ["model.embed_dim=16", "model.num_heads=2", "search.num_simulations=2",
              "optim.batch_size=4", "replay.segment_length=10", "acting.context_length=2"],
    "ocdreamer": ["dreamer.deter=8", "dreamer.stoch=2", "dreamer.classes=2",
                  "dreamer.hidden=8", "dreamer.batch_size=2", "dreamer.batch_length=4",
                  "dreamer.imag_horizon=3"],
    "sold": ["sold.dim=16", "sold.heads=2", "sold.ff=16", "sold.dynamics_layers=1",
             "sold.head_layers=1", "sold.batch_size=2", "sold.batch_length=6",
             "sold.imag_horizon=3"],
}
RUNS = [  # (simulator, task file, algorithm file, what the paper's file sets[, more])
    ("vizdoom", "defend_the_line", None, {"algo": "comet", "run.total_env_steps": 1_000_000}),
    ("causal_world", "object_reaching", None,
     {"algo": "comet", "model.support_size": 101, "model.decision_heads": 4,
      "replay.segment_length": 100, "loss.value_coef": 0.1}),
    ("vizdoom", "defend_the_line", "ocdreamer",
     {"algo": "ocdreamer", "dreamer.deter": 4096, "env.num_envs": 16}),
    ("robosuite", "block_lifting", None,
     {"algo": "comet", "model.support_size": 101, "slots.oracle_slots": 2}, ["env.num_envs=1"]),
    ("mani_skill", "cube_pushing", None,
     {"algo": "comet", "search.discount": 0.925, "slots.oracle_slots": 3}, ["env.num_envs=1"]),
    ("causal_world", "object_reaching", "sold",
     {"algo": "sold", "sold.dim": 256, "model.support_size": 101}),
]


def value(config, dotted: str):
    for key in dotted.split("."):
        config = getattr(config, key)
    return config


@pytest.mark.parametrize("simulator, task, algo_file, paper, more",
                         [(*r, [])[:5] for r in RUNS],
                         ids=[f"{r[1]}-{r[2] or 'comet'}" for r in RUNS])
def test_the_paper_config_runs_the_same_command_at_tiny_sizes(tmp_path, simulator, task,
                                                              algo_file, paper, more):
    pytest.importorskip(simulator)
    files = [PAPER / f"{task}.yaml"] + ([PAPER / f"{algo_file}.yaml"] if algo_file else [])
    full = load_config(TrainConfig, files)
    for key, expected in paper.items():
        assert value(full, key) == expected, key
    out = tmp_path / "run"
    tiny = SHORT + TINY[full.algo] + more
    command = ["train", *[a for f in files for a in ("--config", str(f))], "--out", str(out),
               "--quiet", *tiny]
    assert main(command) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    losses = [v for r in rows for k, v in r.items() if k.startswith("train/") and "loss" in k]
    assert losses and all(math.isfinite(v) for v in losses)
    evals = [r for r in rows if "eval/success_rate" in r]
    assert evals and evals[-1]["eval/episodes"] == 2
    assert json.loads((out / "latest.json").read_text())["counters"]["env_steps"] == 60
