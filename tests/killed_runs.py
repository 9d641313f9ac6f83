"""Runs killed partway by SIGKILL, as a crash or an out-of-memory kill leaves them: what
the resume tests of the algorithms share."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch

from comet.config import load_config
from comet.train.checkpoint import load_checkpoint
from comet.train.config import TrainConfig
from comet.train.run import train, trainer_class


def kill_at(out: Path, args: list[str], env_steps: int, timeout: float = 180) -> int:
    """Runs ``comet train --out OUT --quiet ARGS`` and kills it once its newest
    checkpoint reaches ``env_steps``; returns that checkpoint's env steps."""
    proc = subprocess.Popen([sys.executable, "-m", "comet.cli", "train", "--out", str(out),
                             "--quiet", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=os.environ | {"OMP_NUM_THREADS": "1"})
    deadline, killed_at = time.time() + timeout, None
    while time.time() < deadline and proc.poll() is None:
        latest = out / "latest.json"
        if latest.is_file():
            steps = json.loads(latest.read_text())["counters"]["env_steps"]
            if steps >= env_steps:
                proc.send_signal(signal.SIGKILL)
                killed_at = steps
                break
        time.sleep(0.05)
    proc.wait()
    assert killed_at is not None, proc.stderr.read().decode()[-2000:]
    return killed_at


def resume_after_kill(out: Path, algo: str, more_steps: int) -> tuple[dict, dict]:
    """Checks what a resume of the killed run in ``out`` starts from (the checkpoint's
    counters, its learner's step count and both RNG states), resumes it for
    ``more_steps`` env steps; returns (the checkpoint's counters, the newest checkpoint
    after the resume)."""
    head = json.loads((out / "latest.json").read_text())
    counters = head["counters"]
    saved = torch.load(out / "checkpoints" / f"{head['checkpoint']}.pt", weights_only=True)
    config = load_config(TrainConfig, out / "config.yaml")
    t = trainer_class(algo)(config, fit_slots=False)
    state, _, got, rng_state = load_checkpoint(out, 10**6, "cpu")
    t.load_state_dict(state)
    assert got == counters and t.learner.steps == counters["grad_steps"] > 0
    assert torch.equal(torch.get_rng_state(), saved["torch_rng"])
    assert rng_state == saved["numpy_rng"]
    t.close()
    steps = counters["env_steps"]
    more = load_config(TrainConfig, out / "config.yaml",
                       [f"run.total_env_steps={steps + more_steps}"])
    summary = train(more, out, resume=True, progress=False)
    assert summary["env_steps"] == steps + more_steps
    assert summary["session_env_steps"] == more_steps
    after = torch.load(sorted((out / "checkpoints").glob("*.pt"))[-1], weights_only=True)
    assert after["learner"]["steps"] == after["counters"]["grad_steps"]
    return counters, after
