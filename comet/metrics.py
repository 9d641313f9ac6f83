"""Run metrics, written as they come."""

from __future__ import annotations

import json
from pathlib import Path

from comet.rundir import write_text_atomic


def rewind(path: Path, step: int) -> None:
    """Drop the rows of a metrics.jsonl past ``step`` (logged after the checkpoint a run
    resumes from), and a torn last line, so that the log stays monotone in steps."""
    if not path.is_file():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if int(json.loads(line)["step"]) <= step:
                kept.append(line + "\n")
        except (ValueError, KeyError, TypeError):
            continue
    write_text_atomic(path, "".join(kept))


class MetricsLogger:
    """Metrics as JSON lines (metrics.jsonl) and TensorBoard scalars (tb/) in a run
    directory. ``resume_step``: a resumed run's checkpoint step; what both logs hold past
    it is dropped (TensorBoard's purge_step) before logging goes on."""

    def __init__(self, out: Path, resume_step: int | None = None):
        if resume_step is not None:
            rewind(out / "metrics.jsonl", resume_step)
        self.file = open(out / "metrics.jsonl", "a")  # noqa: SIM115 (closed in close())
        try:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_step is None else resume_step + 1
            self.tb = SummaryWriter(str(out / "tb"), purge_step=purge)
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
