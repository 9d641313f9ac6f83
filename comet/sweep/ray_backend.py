"""Runs a sweep's runs as Ray tasks (``comet sweep --backend ray [--address ADDR]``),
each asking for as many CPUs as its torch threads and one GPU when it trains on CUDA.
Run directories must be on storage that every node sees (a shared filesystem): the
runs write there and the driver reads their progress from there. Ray is an extra:
``pip install comet-rl[ray]``."""

from __future__ import annotations

from pathlib import Path

from comet.errors import CometError
from comet.sweep.runner import train_one


class RayBackend:
    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError as e:
            raise CometError("--backend ray needs Ray: pip install 'comet-rl[ray]'") from e
        self.ray = ray
        if not ray.is_initialized():
            # a new local cluster unless an address is given (or RAY_ADDRESS is set)
            ray.init(address=address, num_cpus=num_cpus, include_dashboard=False,
                     log_to_driver=False)
        self.task = ray.remote(max_retries=0)(train_one)

    def start(self, config, directory: Path, resume: bool):
        gpus = 1 if str(config.device).startswith("cuda") else 0
        return self.task.options(num_cpus=config.threads, num_gpus=gpus).remote(
            config, str(directory), resume)

    def poll(self, ref) -> str | None:
        ready, _ = self.ray.wait([ref], timeout=0)
        if not ready:
            return None
        try:
            self.ray.get(ref)
        except Exception as e:  # the task's error; FAILED in the run holds its summary
            return f"{type(e).__name__}: {e}".splitlines()[0]
        return ""

    def stop(self, ref) -> None:
        self.ray.cancel(ref, force=True)
