"""Reading run directories for reports: what each run is (algorithm, task, seed,
budget), its evaluations, how far it got and whether it finished or failed.

A run is a directory with config.yaml and metrics.jsonl (``comet train``, and every
algorithm that keeps the same layout); in a sweep's layout it is named by the sweep's
algorithm name (``comet_oracle``), elsewhere by its config's algo. ``FAILED`` in it
(written by a sweep whose run raised) holds the error. metrics.jsonl is read as
logged: where a resumed run logged again from an earlier step, the rows past that step
from before the resume are dropped, so every curve is monotone in steps.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from comet.config import load_config
from comet.errors import CometError
from comet.report.scores import Curve, task_name

FAILED = "FAILED"


@dataclass
class Run:
    path: Path
    algo: str
    task: str  # the score table's name (comet/ObjectGoal-v0 -> ObjectGoal)
    seed: int
    budget: int  # run.total_env_steps
    evals: dict[str, Curve]  # "success_rate", "return", ... -> its curve
    env_steps: int  # the newest logged step (or checkpoint), whichever is larger
    config_text: str
    wall_minutes: float | None = None
    error: str | None = None
    notes: list[str] = field(default_factory=list)  # what the reader had to skip

    @property
    def status(self) -> str:
        if self.error is not None:
            return "failed"
        return "finished" if self.env_steps >= self.budget else "incomplete"


def read_metrics(path: Path) -> tuple[list[dict], list[str]]:
    """The rows of a metrics.jsonl, rewound where the steps go back; and notes on what
    was skipped (a torn last line from a kill, rows rewound)."""
    rows: list[dict] = []
    notes: list[str] = []
    lines = path.read_text().splitlines() if path.is_file() else []
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
            step = int(row["step"])
        except (ValueError, KeyError, TypeError):
            notes.append(f"{path.name} line {n} is not a metrics row (skipped)")
            continue
        if rows and step < rows[-1]["step"]:
            kept = [r for r in rows if r["step"] < step]
            notes.append(f"{path.name}: logged again from step {step} (a resume); "
                         f"{len(rows) - len(kept)} later rows from before it dropped")
            rows = kept
        rows.append(row)
    return rows, notes


def eval_curves(rows: list[dict]) -> dict[str, Curve]:
    """Each eval/ metric's curve; of two evaluations at one step, the later one."""
    by_key: dict[str, dict[int, float]] = {}
    for row in rows:
        for key, value in row.items():
            if key.startswith("eval/") and isinstance(value, (int, float)):
                by_key.setdefault(key[5:], {})[int(row["step"])] = float(value)
    return {k: Curve(np.array(sorted(v), float), np.array([v[s] for s in sorted(v)]))
            for k, v in by_key.items()}


def read_run(path: str | Path) -> Run:
    from comet.train.config import TrainConfig

    path = Path(path)
    if not (path / "config.yaml").is_file():
        raise CometError(f"{path} is not a run directory (config.yaml is missing)")
    config = load_config(TrainConfig, path / "config.yaml")
    rows, notes = read_metrics(path / "metrics.jsonl")
    env_steps = max([int(r["step"]) for r in rows], default=0)
    latest = path / "latest.json"
    if latest.is_file():
        try:
            env_steps = max(env_steps, int(json.loads(latest.read_text())["counters"]
                                           ["env_steps"]))
        except (ValueError, KeyError, TypeError):
            notes.append("latest.json is unreadable")
    wall = None
    if (path / "summary.json").is_file():
        try:
            wall = float(json.loads((path / "summary.json").read_text())["wall_minutes"])
        except (ValueError, KeyError, TypeError):
            notes.append("summary.json is unreadable")
    error = None
    if (path / FAILED).is_file():
        error = (path / FAILED).read_text().strip() or "failed"
    return Run(path, run_label(path, config), task_name(config.env.task), config.seed,
               config.run.total_env_steps, eval_curves(rows), env_steps,
               (path / "config.yaml").read_text(), wall, error, notes)


def run_label(path: Path, config) -> str:
    """The algorithm's name in reports: in a sweep's layout (OUT/TASK/NAME/sSEED) the
    sweep's NAME, so that rows of one algorithm (comet, comet_oracle) stay apart;
    elsewhere the config's algo."""
    in_sweep = (path.name == f"s{config.seed}"
                and path.parent.parent.name == Path(config.env.task).name)
    return path.parent.name if in_sweep else config.algo


def find_runs(roots: list[str | Path]) -> list[Run]:
    """Every run directory at or under the given paths, in path order."""
    found = []
    for root in map(Path, roots):
        if not root.exists():
            raise CometError(f"{root} does not exist")
        candidates = [root] if (root / "config.yaml").is_file() else []
        candidates += sorted(p.parent for p in root.rglob("config.yaml") if p.parent != root)
        found += [read_run(p) for p in candidates]
    if not found:
        raise CometError("no run directories (with config.yaml) under "
                         + ", ".join(map(str, roots)))
    return found
