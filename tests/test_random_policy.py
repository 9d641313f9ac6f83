"""The random policy as an algorithm of a comparison (``algo=random``): it learns nothing,
its evaluations are a uniform random policy's on the evaluator's episodes, and a
stopped run resumes to the evaluations of one never stopped."""

import json

import pytest
import torch

from comet.config import load_config
from comet.errors import CometError
from comet.train.actor import RandomActor
from comet.train.checkpoint import load_checkpoint
from comet.train.config import TrainConfig
from comet.train.run import build_task, evaluate_run, train

ARGS = ["algo=random", "env.num_envs=2", "env.kwargs={max_steps: 20}", "eval.every=200",
        "eval.episodes=6", "eval.envs=2", "run.checkpoint_every=200", "run.log_every=100"]


def config(steps: int, *more: str) -> TrainConfig:
    return load_config(TrainConfig, overrides=[*ARGS, f"run.total_env_steps={steps}", *more])


def evaluations(out) -> list[tuple[int, float, float]]:
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    return [(r["step"], r["eval/success_rate"], r["eval/length"]) for r in rows
            if "eval/success_rate" in r]


def test_a_random_run_learns_nothing_and_evaluates_a_random_policy_on_its_episodes(tmp_path):
    out = tmp_path / "run"
    summary = train(config(600, "seed=3"), out, progress=False)
    assert summary["env_steps"] == 600
    state = torch.load(sorted((out / "checkpoints").glob("*.pt"))[-1], weights_only=True)
    assert state["counters"]["grad_steps"] == 0 and state["algo"] == "random"
    _, buffer, _, _ = load_checkpoint(out, 10, "cpu")
    assert len(buffer) == 0  # nothing recorded
    # the reference: a uniform random policy on the evaluation environments the other
    # algorithms are evaluated on at this seed (seed + 10,000), its random numbers going
    # on from one evaluation to the next
    c = config(600, "seed=3")
    envs, eval_envs, states = build_task(c, "cpu")
    actor = RandomActor(eval_envs, states, seed=3 + 10_000)
    expected = [(step, (r := actor.evaluate(6))["success_rate"], r["length"])
                for step in (200, 400, 600)]
    envs.close()
    eval_envs.close()
    assert evaluations(out) == expected
    # three draws on the same episodes: the random numbers did go on (the lengths of 6
    # random episodes repeating three times over would take a stuck generator)
    assert len({length for _, _, length in expected}) > 1
    assert evaluate_run(out, 6)["env_steps"] == 600


def test_a_stopped_random_run_resumes_to_the_evaluations_of_one_never_stopped(tmp_path):
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    train(config(600), whole, progress=False)
    train(config(200), stopped, progress=False)
    summary = train(config(600), stopped, resume=True, progress=False)
    assert summary["env_steps"] == 600 and summary["session_env_steps"] == 400
    assert evaluations(stopped) == evaluations(whole)


def test_a_random_run_refuses_reanalysis_and_another_algorithms_checkpoint(tmp_path):
    with pytest.raises(CometError, match="reanalyze_every"):
        config(200, "replay.reanalyze_every=100")
    out = tmp_path / "ppo"
    ppo = ["algo=ocrl_ppo", "ppo.n_steps=32", "ppo.batch_size=16", "ppo.n_epochs=1",
           "ppo.embed_dim=16", "ppo.num_heads=2", "ppo.ff_dim=32"]
    train(load_config(TrainConfig, overrides=[*ARGS, "run.total_env_steps=200", *ppo]), out,
          progress=False)
    text = (out / "config.yaml").read_text().replace("algo: ocrl_ppo", "algo: random")
    (out / "config.yaml").write_text(text)
    with pytest.raises(CometError, match="not a random policy's run"):
        evaluate_run(out, 2)


def test_a_random_run_neither_loads_nor_runs_an_extractor(tmp_path):
    # it reads nothing: given a pretrained extractor's path (here one that does not exist,
    # so loading it would fail), it plays exactly the oracle-slot run's episodes
    oracle, pretrained = tmp_path / "oracle", tmp_path / "pretrained"
    train(config(400, "seed=1"), oracle, progress=False)
    train(config(400, "seed=1", f"slots.extractor={tmp_path / 'absent.pt'}",
                 "slots.appearance=true"), pretrained, progress=False)
    assert evaluations(pretrained) == evaluations(oracle)
    envs, eval_envs, states = build_task(config(200, f"slots.extractor={tmp_path / 'x.pt'}"),
                                         "cpu")
    envs.close()
    eval_envs.close()
    assert states.encode(torch.zeros(3, 64, 64, 3).numpy())[0].shape == (3, 0)
