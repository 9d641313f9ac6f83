"""The paper's mean normalized score (SPEC §8; the paper's Eq. 1 and appendix table):

    S(m, e; tau) = F(m, e; tau * T_e) / N_e,      S_hat(m; tau) = mean over e of S(m, e; tau)

F is the evaluation metric (success rate, or cumulative reward for Block Lifting and
Defend The Line), N_e the task's normalization value and T_e its budget. F at a step is
the evaluation nearest to it within half the run's evaluation interval, never
interpolated; where a run has none there, the value is missing and says so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class TaskScore:
    metric: str  # the evaluation metric's key in metrics.jsonl, after "eval/"
    normalizer: float  # N_e: the paper's max over methods and steps
    budget: int  # T_e in env steps
    continuous: bool  # in the paper's continuous-control subset (Figure 5, right)


# The paper's appendix table, in one place.
PAPER_TASKS: dict[str, TaskScore] = {
    "ObjectGoal": TaskScore("success_rate", 1.0, 500_000, False),
    "ObjectInteraction": TaskScore("success_rate", 1.0, 2_000_000, False),
    "ObjectComparison": TaskScore("success_rate", 1.0, 500_000, False),
    "PropertyComparison": TaskScore("success_rate", 1.0, 500_000, False),
    "ObjectReaching": TaskScore("success_rate", 1.0, 500_000, True),
    "BlockLifting": TaskScore("return", 104.6, 500_000, True),
    "CubePushing": TaskScore("success_rate", 1.0, 500_000, True),
    "DefendTheLine": TaskScore("return", 33.6, 1_000_000, False),
}


def task_name(task: str) -> str:
    """A run's env.task (``comet/ObjectGoal-v0`` or ``ObjectGoal``) -> the table's key."""
    name = task.split("/")[-1]
    return name[:-3] if name.endswith("-v0") else name


def task_scores(budgets: Mapping[str, int] | None = None) -> dict[str, TaskScore]:
    """The paper's table with the budgets a comparison actually ran (CPU-scale sweeps
    run shorter than the paper)."""
    budgets = budgets or {}
    unknown = set(budgets) - set(PAPER_TASKS)
    if unknown:
        raise ValueError(f"no normalization for tasks {sorted(unknown)}; known: "
                         f"{', '.join(PAPER_TASKS)}")
    return {k: replace(v, budget=int(budgets.get(k, v.budget))) for k, v in PAPER_TASKS.items()}


@dataclass(frozen=True)
class Curve:
    """One run's evaluations: env steps (ascending) and the metric there."""

    steps: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        if len(self.steps) != len(self.values) or np.any(np.diff(self.steps) <= 0):
            raise ValueError("a curve needs as many values as steps, the steps ascending")

    @property
    def interval(self) -> float:
        """The run's evaluation interval (the median gap; its only step if it has one)."""
        if len(self.steps) > 1:
            return float(np.median(np.diff(self.steps)))
        return float(self.steps[0]) if len(self.steps) else 0.0

    def at(self, step: float) -> float | None:
        """The evaluation nearest ``step``, closer than half an interval to it, else None."""
        if not len(self.steps):
            return None
        i = int(np.argmin(np.abs(self.steps - step)))
        if not abs(self.steps[i] - step) < self.interval / 2:
            return None
        return float(self.values[i])


def smooth(values: Sequence[float], weight: float = 0.5) -> np.ndarray:
    """Exponential smoothing: s_0 = x_0, s_i = weight s_{i-1} + (1 - weight) x_i."""
    if not 0 <= weight < 1:
        raise ValueError(f"smoothing weight must be in [0, 1), got {weight}")
    x = np.asarray(values, np.float64)
    out = np.empty_like(x)
    for i, v in enumerate(x):
        out[i] = v if i == 0 else weight * out[i - 1] + (1 - weight) * v
    return out


@dataclass(frozen=True)
class Band:
    """Mean and std over seeds at each step where at least one seed has a value;
    ``seeds`` counts them per step, of ``total``."""

    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    seeds: np.ndarray
    total: int


def seed_band(curves: Sequence[Curve], weight: float = 0.5, total: int | None = None) -> Band:
    """Each seed's curve smoothed, then mean and (population) std over the seeds that
    were evaluated at each step; a step some seeds lack is kept with fewer seeds.
    ``total``: the seeds there should be (default: the curves given)."""
    smoothed = [dict(zip(c.steps.tolist(), smooth(c.values, weight), strict=True))
                for c in curves]
    steps = sorted({s for c in smoothed for s in c})
    mean, std, count = [], [], []
    for s in steps:
        x = np.array([c[s] for c in smoothed if s in c])
        mean.append(x.mean())
        std.append(x.std())
        count.append(len(x))
    return Band(np.array(steps), np.array(mean), np.array(std), np.array(count),
                len(curves) if total is None else total)


@dataclass(frozen=True)
class Cell:
    """S(m, e; tau) over seeds: mean and std of the seeds that have a value, and which
    seeds lack one."""

    mean: float | None
    std: float | None
    present: int
    total: int

    @property
    def complete(self) -> bool:
        return self.total > 0 and self.present == self.total


def normalized(curves: Mapping[int, Curve], task: TaskScore, tau: float) -> dict[int, float]:
    """S(m, e; tau) of each seed that has an evaluation at tau * T_e."""
    out = {}
    for seed, curve in curves.items():
        value = curve.at(tau * task.budget)
        if value is not None:
            out[seed] = value / task.normalizer
    return out


def score_cell(curves: Mapping[int, Curve], task: TaskScore, tau: float) -> Cell:
    per_seed = normalized(curves, task, tau)
    if not per_seed:
        return Cell(None, None, 0, len(curves))
    x = np.array(list(per_seed.values()))
    return Cell(float(x.mean()), float(x.std()), len(x), len(curves))


def seed_means(runs: Mapping[str, Mapping[int, Curve]], tasks: Mapping[str, TaskScore],
               tau: float) -> tuple[dict[int, float], list[str]]:
    """Per seed, the mean over the tasks in ``runs`` (task -> seed -> curve) of S; a seed
    counts only where every task has it. Returns those means and the tasks that lacked
    a value for some seed (the reason a seed is missing)."""
    per_task = {e: normalized(curves, tasks[e], tau) for e, curves in runs.items()}
    seeds = sorted({s for curves in runs.values() for s in curves})
    gaps = sorted(e for e, got in per_task.items() if set(got) != set(runs[e]) or
                  set(runs[e]) != set(seeds))
    return ({s: float(np.mean([per_task[e][s] for e in runs])) for s in seeds
             if all(s in got for got in per_task.values())}, gaps)


def mean_normalized_score(runs: Mapping[str, Mapping[int, Curve]], tasks: Mapping[str, TaskScore],
                          tau: float) -> tuple[Cell, list[str]]:
    """S_hat(m; tau) of one algorithm over the tasks in ``runs`` (task -> seed -> curve):
    the mean and std over seeds of ``seed_means``, and the tasks that lacked a value for
    some seed."""
    means, gaps = seed_means(runs, tasks, tau)
    total = len({s for curves in runs.values() for s in curves})
    if not means:
        return Cell(None, None, 0, total), gaps
    x = np.array(list(means.values()))
    return Cell(float(x.mean()), float(x.std()), len(x), total), gaps


@dataclass(frozen=True)
class Difference:
    """One algorithm's per-seed score minus another's, paired by seed over the seeds
    both have: the mean difference, its standard error (the sample std over those
    seeds / sqrt(n); None for one seed) and which seeds."""

    mean: float | None
    se: float | None
    seeds: tuple[int, ...]


def paired_difference(a: Mapping[int, float], b: Mapping[int, float]) -> Difference:
    seeds = tuple(sorted(set(a) & set(b)))
    if not seeds:
        return Difference(None, None, ())
    d = np.array([a[s] - b[s] for s in seeds])
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else None
    return Difference(float(d.mean()), se, seeds)
