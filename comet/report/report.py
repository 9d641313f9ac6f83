"""``comet report``: run directories -> per-task curves, the mean normalized score over all
tasks present and over the continuous-control subset, each algorithm's normalized
score per task at tau = 0.25, 0.5 and 1 (Markdown and CSV), and one self-contained HTML
page holding all of it, each run's config and wall time one click away."""

from __future__ import annotations

import csv
import html
import os
from collections import defaultdict
from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np

from comet.errors import CometError
from comet.report.archive import keep_runs
from comet.report.figures import curve_figure, line_styles, score_figure
from comet.report.html import figure
from comet.report.html import head as page_head
from comet.report.runs import Run, find_runs
from comet.report.scores import (
    PAPER_TASKS,
    Cell,
    Curve,
    Difference,
    TaskScore,
    mean_normalized_score,
    paired_difference,
    score_cell,
    seed_band,
    seed_means,
    task_scores,
)

TAUS = (0.25, 0.5, 1.0)
METRIC_LABELS = {"success_rate": "success rate", "return": "cumulative reward"}


def _cell_text(cell: Cell) -> str:
    if cell.mean is None:
        return f"missing (0 of {cell.total} seeds)"
    # one seed has no spread to show: a "± 0.000" would read as a measured one
    text = f"{cell.mean:.3f}" if cell.present == 1 else f"{cell.mean:.3f} ± {cell.std:.3f}"
    return text if cell.complete else f"{text} ({cell.present} of {cell.total} seeds)"


def _difference_text(d: Difference) -> str:
    if d.mean is None:
        return "no seed in common"
    seeds = f"seed{'s' * (len(d.seeds) > 1)} {', '.join(map(str, d.seeds))}"
    mean = round(d.mean, 3) + 0.0  # a rounding error's -1e-17 reads "+0.000", not "-0.000"
    return f"{mean:+.3f} ({seeds})" if d.se is None else f"{mean:+.3f} ± {d.se:.3f} ({seeds})"


class Report:
    """What the runs say, grouped: (algo, task) -> seed -> Run."""

    def __init__(self, runs: list[Run], smoothing: float = 0.5, versus: str | None = None):
        self.runs, self.smoothing, self.versus = runs, smoothing, versus
        self.groups: dict[tuple[str, str], dict[int, Run]] = defaultdict(dict)
        self.notes: list[str] = []
        for run in runs:
            key = (run.algo, run.task)
            if run.seed in self.groups[key]:
                self.notes.append(f"{run.path}: a second run of {run.algo} on {run.task} "
                                  f"with seed {run.seed} (kept the first, "
                                  f"{self.groups[key][run.seed].path})")
                continue
            self.groups[key][run.seed] = run
            self.notes += [f"{run.path}: {n}" for n in run.notes]
        self.algos = sorted({a for a, _ in self.groups})
        # an algorithm's seeds on any task: a task that lacks one of them is incomplete
        self.algo_seeds = {a: sorted({s for (b, _), g in self.groups.items() if b == a
                                      for s in g}) for a in self.algos}
        self.tasks = sorted({t for _, t in self.groups})
        budgets = {}
        for task in self.tasks:
            seen = sorted({r.budget for (_, t), g in self.groups.items() if t == task
                           for r in g.values()})
            budgets[task] = seen[-1]
            if len(seen) > 1:
                self.notes.append(f"{task}: runs have different budgets {seen}; tau is "
                                  f"measured against the largest")
        self.scored = [t for t in self.tasks if t in PAPER_TASKS]
        for task in sorted(set(self.tasks) - set(self.scored)):
            self.notes.append(f"{task}: not in the score table (curves only)")
        self.table: dict[str, TaskScore] = task_scores({t: budgets[t] for t in self.scored})
        self.budgets = budgets
        if versus is not None and versus not in self.algos:
            raise CometError(f"--versus {versus!r} is none of the reported algorithms "
                             f"({', '.join(self.algos)})")

    def metric(self, task: str) -> str:
        return self.table[task].metric if task in self.table else "success_rate"

    def curves(self, algo: str, task: str) -> dict[int, Curve]:
        metric = self.metric(task)
        return {seed: run.evals[metric] for seed, run in self.groups[(algo, task)].items()
                if metric in run.evals}

    def seeds(self, algo: str, task: str) -> dict[int, Curve]:
        """Every seed of the algorithm, an empty curve where its run on this task logged
        no evaluation or has not started (a sweep in progress runs seed by seed)."""
        empty = Curve(np.array([]), np.array([]))
        have = self.curves(algo, task)
        return {seed: have.get(seed, empty) for seed in self.algo_seeds[algo]}

    def cell(self, algo: str, task: str, tau: float) -> Cell:
        if (algo, task) not in self.groups:
            return Cell(None, None, 0, 0)
        return score_cell(self.seeds(algo, task), self.table[task], tau)

    def mean_score(self, algo: str, tasks: list[str], tau: float) -> tuple[Cell, list[str]]:
        missing = [t for t in tasks if (algo, t) not in self.groups]
        runs = {t: self.seeds(algo, t) for t in tasks if (algo, t) in self.groups}
        cell, gaps = mean_normalized_score(runs, self.table, tau) if runs else (
            Cell(None, None, 0, 0), [])
        if missing:
            return Cell(None, None, 0, cell.total), sorted(set(gaps) | set(missing))
        return cell, gaps

    def difference(self, algo: str, other: str, tasks: list[str], tau: float) -> Difference:
        """algo's mean normalized score over ``tasks`` minus other's, paired by seed."""
        def means(a):
            if any((a, t) not in self.groups for t in tasks):
                return {}
            return seed_means({t: self.seeds(a, t) for t in tasks}, self.table, tau)[0]
        return paired_difference(means(algo), means(other))

    def subsets(self) -> list[tuple[str, list[str]]]:
        out = [("all tasks", self.scored)] if self.scored else []
        continuous = [t for t in self.scored if self.table[t].continuous]
        if continuous and continuous != self.scored:
            out.append(("continuous control", continuous))
        return out

    def run_notes(self, algo: str, task: str) -> str:
        parts = []
        for seed, run in sorted(self.groups[(algo, task)].items()):
            if run.status == "failed":
                parts.append(f"seed {seed} failed")
            elif run.status == "incomplete":
                parts.append(f"seed {seed} stopped at {run.env_steps}")
        absent = [s for s in self.algo_seeds[algo] if s not in self.groups[(algo, task)]]
        if absent:
            parts.append(f"seed{'s' * (len(absent) > 1)} {', '.join(map(str, absent))} "
                         f"not run yet")
        return ", ".join(parts)


def select_algos(runs: list[Run], patterns: list[str]) -> list[Run]:
    """The runs whose algorithm matches one of the shell patterns; a pattern that
    matches none is an error (a typo would silently drop a row of the comparison)."""
    names = sorted({r.algo for r in runs})
    for pattern in patterns:
        if not any(fnmatchcase(n, pattern) for n in names):
            raise CometError(f"--algos {pattern!r} matches none of the runs' algorithms "
                             f"({', '.join(names)})")
    return [r for r in runs if any(fnmatchcase(r.algo, p) for p in patterns)]


def write_report(roots: list[str | Path], out: str | Path, smoothing: float = 0.5,
                 progress: bool = True, keep: str | Path | None = None,
                 algos: list[str] | None = None, versus: str | None = None) -> Path:
    """Writes OUT/report.html, OUT/scores.md, OUT/scores.csv and OUT/figures/; returns
    the HTML's path. ``keep``: also copy each run's record there (comet.report.archive),
    every run found; ``algos``: report only the algorithms whose names (a sweep's
    ``comet_oracle``, ...) match one of these shell patterns; ``versus``: an algorithm
    whose mean normalized score the tables also give minus each other algorithm's."""
    out = Path(out)
    runs = find_runs(roots)
    if keep is not None:
        keep_runs([r.path for r in runs], roots, keep)
    if algos:
        runs = select_algos(runs, algos)
    report = Report(runs, smoothing, versus)
    styles = line_styles(report.algos)  # one line per algorithm across the figures
    figures = out / "figures"
    images: list[tuple[str, Path]] = []
    steps = report.tasks + [name for name, _ in report.subsets()]
    bar = _progress(len(steps), "report", progress)
    for task in report.tasks:
        bands, notes = {}, {}
        for algo in report.algos:
            if (algo, task) not in report.groups:
                continue
            bands[algo] = seed_band(list(report.curves(algo, task).values()), smoothing,
                                    total=len(report.algo_seeds[algo]))
            if report.run_notes(algo, task):
                notes[algo] = report.run_notes(algo, task)
        label = METRIC_LABELS.get(report.metric(task), report.metric(task))
        png, _ = curve_figure(f"{task} (smoothing {smoothing})", label, bands, notes,
                              figures / f"curve_{task}", styles)
        images.append((f"{task}: {label}", png))
        bar.update(1)
    for name, tasks in report.subsets():
        taus = _tau_grid(report, tasks)
        bar.update(1)
        if not len(taus):  # no run of these tasks evaluated yet: the tables say so
            continue
        scores = {}
        for algo in report.algos:
            cells = [report.mean_score(algo, tasks, tau)[0] for tau in taus]
            scores[algo] = (np.array([np.nan if c.mean is None else c.mean for c in cells]),
                            np.array([np.nan if c.std is None else c.std for c in cells]),
                            np.array([c.present for c in cells]),
                            max(c.total for c in cells))
        png, _ = score_figure(f"mean normalized score, {name} ({len(tasks)})", taus, scores,
                              figures / f"score_{name.replace(' ', '_')}", styles)
        images.append((f"mean normalized score, {name}: {', '.join(tasks)}", png))
    bar.close()
    markdown = _markdown_tables(report)
    (out / "scores.md").write_text(markdown)
    _write_csv(report, out / "scores.csv")
    page = out / "report.html"
    page.write_text(_html(report, images, out))
    return page


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="figure", disable=not enabled)


def _tau_grid(report: Report, tasks: list[str]) -> np.ndarray:
    """Every normalized step at which some run of these tasks was evaluated."""
    taus = set()
    for algo, task in report.groups:
        if task in tasks:
            for curve in report.curves(algo, task).values():
                taus.update(np.round(curve.steps / report.table[task].budget, 6).tolist())
    return np.array(sorted(t for t in taus if 0 < t <= 1))


INTRO = ("S(m, e; tau) = F / N_e at t = tau * T_e, mean ± std over seeds (SPEC §8; N_e and "
         "T_e below); a cell of one seed has no ±. A cell names the seeds it lacks, counted "
         "against the seeds its algorithm has on any task.")
VERSUS = ("The difference tables pair two algorithms' mean scores by seed, over the seeds "
          "both have on every task: the mean difference ± its standard error (the sample "
          "std / sqrt(seeds)); one seed has no ±.")


def _intro(report: Report) -> str:
    return INTRO if report.versus is None else f"{INTRO} {VERSUS}"


def _tables(report: Report) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows): the normalization table, then one per tau."""
    out = [("normalization", ["task", "metric", "N_e", "T_e"],
            [[t, report.table[t].metric, f"{report.table[t].normalizer:g}",
              str(report.table[t].budget)] for t in report.scored])]
    for tau in TAUS:
        head = ["algorithm", *report.scored, *(f"mean, {n}" for n, _ in report.subsets())]
        rows = []
        for algo in report.algos:
            row = [algo] + [_cell_text(report.cell(algo, t, tau)) if (algo, t) in report.groups
                            else "no runs" for t in report.scored]
            for _, tasks in report.subsets():
                cell, gaps = report.mean_score(algo, tasks, tau)
                row.append(_cell_text(cell) + (f"; missing on {', '.join(gaps)}" if gaps else ""))
            rows.append(row)
        out.append((f"tau = {tau:g}", head, rows))
    if report.versus is not None:
        for name, tasks in report.subsets():
            rows = [[other] + [_difference_text(report.difference(report.versus, other, tasks,
                                                                  tau)) for tau in TAUS]
                    for other in report.algos if other != report.versus]
            out.append((f"{report.versus} minus each algorithm, mean over {name}",
                        ["algorithm", *(f"tau = {tau:g}" for tau in TAUS)], rows))
    return out


def _markdown_tables(report: Report) -> str:
    lines = ["# Normalized scores", "", _intro(report)]
    for title, head, rows in _tables(report):
        lines += ["", f"## {title}", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    if report.notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in report.notes]
    return "\n".join(lines) + "\n"


def _write_csv(report: Report, path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algorithm", "task", "tau", "mean", "std", "seeds_present", "seeds_total"])
        for tau in TAUS:
            for algo in report.algos:
                for task in report.scored:
                    c = report.cell(algo, task, tau)
                    w.writerow([algo, task, tau, "" if c.mean is None else f"{c.mean:.6f}",
                                "" if c.std is None else f"{c.std:.6f}", c.present, c.total])
                for name, tasks in report.subsets():
                    c, _ = report.mean_score(algo, tasks, tau)
                    w.writerow([algo, f"mean ({name})", tau,
                                "" if c.mean is None else f"{c.mean:.6f}",
                                "" if c.std is None else f"{c.std:.6f}", c.present, c.total])


def _html(report: Report, images: list[tuple[str, Path]], out: Path) -> str:
    e = html.escape
    parts = [page_head("COMET report"), "<h1>COMET report</h1>"]
    n = len(report.runs)
    parts.append(f"<p>{n} run{'s' * (n != 1)}: {', '.join(map(e, report.algos))} on "
                 f"{', '.join(map(e, report.tasks))}.</p>")
    parts += [figure(title, png) for title, png in images]
    parts.append(f"<h2>Normalized scores</h2><p>{e(_intro(report))}</p>")
    for title, head, rows in _tables(report):
        parts.append(f"<h3>{e(title)}</h3><table><tr>"
                     + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>"
                     + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>"
                               for r in rows) + "</table>")
    if report.notes:
        parts.append("<h3>Notes</h3><ul>" + "".join(f"<li>{e(x)}</li>" for x in report.notes)
                     + "</ul>")
    parts.append("<h2>Runs</h2><table><tr><th>run</th><th>algorithm</th><th>task</th>"
                 "<th>seed</th><th>status</th><th>env steps</th><th>wall min</th>"
                 "<th>config</th></tr>")
    for run in report.runs:
        wall = "" if run.wall_minutes is None else f"{run.wall_minutes:.1f}"
        status = run.status + (f": {e(run.error)}" if run.error else "")
        viz = run.path / "viz" / "viz.html"  # comet viz's default place, linked relatively
        link = os.path.relpath(viz.resolve(), out.resolve())
        name = e(str(run.path)) + (f" (<a href='{e(link)}'>viz</a>)" if viz.is_file() else "")
        parts.append(f"<tr><td>{name}</td><td>{e(run.algo)}</td>"
                     f"<td>{e(run.task)}</td><td>{run.seed}</td><td>{status}</td>"
                     f"<td>{run.env_steps} / {run.budget}</td><td>{wall}</td>"
                     f"<td><details><summary>config.yaml</summary><pre>{e(run.config_text)}"
                     f"</pre></details></td></tr>")
    parts.append("</table></body></html>")
    return "\n".join(parts)
