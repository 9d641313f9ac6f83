"""Run metrics, written as they come."""

from __future__ import annotations

import json
from pathlib import Path


class MetricsLogger:
    """Metrics as JSON lines (metrics.jsonl) and TensorBoard scalars (tb/) in a run directory."""

    def __init__(self, out: Path):
        self.file = open(out / "metrics.jsonl", "a")  # noqa: SIM115 (closed in close())
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"))
        except ImportError:
            self.tb = None

    def log(self, step: int, values: dict[str, float]) -> None:
        self.file.write(json.dumps({"step": step, **values}) + "\n")
        self.file.flush()
        if self.tb is not None:
            for key, value in values.items():
                self.tb.add_scalar(key, value, step)

    def close(self) -> None:
        self.file.close()
        if self.tb is not None:
            self.tb.close()
