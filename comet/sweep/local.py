"""The default sweep backend: each run in its own worker process on this machine
(standard library ``multiprocessing``, spawned), with its own torch threads (its
config's ``threads``)."""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

from comet.sweep.runner import RunStopped, train_one

STOPPED = 3  # the exit code of a worker stopped by SIGTERM, checkpointed


def _work(config, directory: str, resume: bool) -> None:
    try:
        train_one(config, directory, resume)
    except RunStopped as e:
        raise SystemExit(STOPPED) from e
    except BaseException as e:  # already in FAILED; the exit code tells the parent
        raise SystemExit(1) from e


class LocalBackend:
    def __init__(self):
        self.ctx = mp.get_context("spawn")

    def start(self, config, directory: Path, resume: bool) -> mp.Process:
        proc = self.ctx.Process(target=_work, args=(config, str(directory), resume),
                                name=str(directory))
        proc.start()
        return proc

    def poll(self, proc: mp.Process) -> str | None:
        if proc.is_alive():
            return None
        proc.join()
        if proc.exitcode == STOPPED:
            return "stopped by SIGTERM (checkpointed; the next sweep resumes it)"
        return "" if proc.exitcode == 0 else f"exit code {proc.exitcode}"

    def stop(self, proc: mp.Process) -> None:
        proc.terminate()
        proc.join()
