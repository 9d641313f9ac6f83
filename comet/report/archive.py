"""A run directory's record without its weights: config.yaml, the evaluation rows of
metrics.jsonl, summary.json, latest.json and FAILED, a few kB a run. A report made from
the copies says what one made from the runs says, and a sweep pointed at them skips the
finished runs (they keep summary.json and latest.json), so results outlive the machine
that trained them (``comet report RUNS --out OUT --keep-runs DIR``). A record is never
replaced by a shorter one (a run restarted from scratch, or resumed from an older
checkpoint): it is kept, with a warning naming both."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

from comet.errors import CometError
from comet.rundir import write_text_atomic

KEPT = ("config.yaml", "summary.json", "latest.json", "FAILED")


def recorded_steps(directory: Path) -> int:
    """The env steps a run or its record reaches: its newest checkpoint's or its last
    evaluation's, whichever is further (0 for none)."""
    steps = 0
    try:
        steps = int(json.loads((directory / "latest.json").read_text())["counters"]["env_steps"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    try:
        lines = (directory / "metrics.jsonl").read_text().splitlines()
    except OSError:
        return steps
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if any(k.startswith("eval/") for k in row):
            steps = max(steps, int(row.get("step", 0)))
    return steps


def keep_runs(paths: list[Path], roots: list[str | Path], dest: str | Path) -> list[Path]:
    """Copies the record of each run in ``paths`` (found under ``roots``) to ``dest``,
    at its path relative to its root; returns the copies' folders."""
    dest = Path(dest).resolve()
    copies = []
    for path in paths:
        root = next((Path(r).resolve() for r in roots
                     if path.resolve().is_relative_to(Path(r).resolve())), None)
        if root is None:
            raise CometError(f"{path} is under none of {roots}")
        target = dest / path.resolve().relative_to(root)
        if target.resolve() == path.resolve():
            continue  # the report was made from the copies themselves
        longer, shorter = recorded_steps(target), recorded_steps(path)
        if longer > shorter:
            warnings.warn(f"kept the record in {target} ({longer} env steps): the run in "
                          f"{path} reaches only {shorter}; delete the record to replace it",
                          stacklevel=2)
            continue
        target.mkdir(parents=True, exist_ok=True)
        for name in KEPT:
            if (path / name).is_file():
                write_text_atomic(target / name, (path / name).read_text())
            else:
                (target / name).unlink(missing_ok=True)
        rows = []
        for line in (path / "metrics.jsonl").read_text().splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue  # a torn last line
            if any(k.startswith("eval/") for k in row):
                rows.append(line + "\n")
        write_text_atomic(target / "metrics.jsonl", "".join(rows))
        copies.append(target)
    return copies
