"""The sweep loop, whatever runs the runs: at most ``max_parallel`` at a time, in the
sweep's order; running the same sweep again resumes every unfinished run from its
newest checkpoint and leaves finished ones alone, so a sweep longer than a working day
runs in pieces. On a fresh machine, the kept records of finished runs (``kept``) stand
for them. A run that raises writes its error to FAILED in its directory and the
others go on; a run stopped by SIGTERM has checkpointed and failed in nothing, so it
writes none. A live display: an overall bar of env steps with finished / running /
waiting / failed counts, a line per start, finish and failure, and every
``status_seconds`` each running run's env steps, speed and last evaluation. SIGTERM
(a scheduler's, or ``kill``) stops the sweep: each running run is stopped the same way,
so it checkpoints where it is, and the next invocation resumes it there.

A backend starts a run (``start(config, directory, resume) -> handle``), says whether
it has ended (``poll(handle) -> None`` while running, else the error or "" when it
succeeded) and stops one (``stop(handle)``): comet/sweep/local.py (worker processes)
and comet/sweep/ray_backend.py (Ray tasks)."""

from __future__ import annotations

import json
import sys
import time
import traceback
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from comet.errors import CometError
from comet.report.archive import keep_runs
from comet.report.runs import FAILED
from comet.rundir import StopOnSigterm
from comet.sweep.spec import RunSpec


class Backend(Protocol):
    def start(self, config, directory: Path, resume: bool): ...

    def poll(self, handle) -> str | None: ...

    def stop(self, handle) -> None: ...


def run_state(directory: Path, budget: int) -> tuple[str, int]:
    """("finished" | "resume" | "fresh", env steps of its newest checkpoint)."""
    latest = directory / "latest.json"
    if not latest.is_file():
        return "fresh", 0
    try:
        steps = int(json.loads(latest.read_text())["counters"]["env_steps"])
    except (ValueError, KeyError, TypeError):
        return "resume", 0  # train() reports the damage
    done = steps >= budget and (directory / "summary.json").is_file()
    return ("finished" if done else "resume"), steps


def kept_record(record: Path, spec: RunSpec) -> tuple[bool, str]:
    """Whether a run's kept record (``comet report --keep-runs``, which outlives the
    machine that trained it) stands for the run: finished at its budget with the same
    config; if not, why not ("" when there is no record)."""
    from comet.config import load_config
    from comet.train.config import TrainConfig
    from comet.train.run import learning_changes

    budget = spec.config.run.total_env_steps
    state, steps = run_state(record, budget)
    if state == "fresh":
        return False, ""
    if state == "resume":
        return False, f"its kept record {record} reaches only {steps} of {budget} env steps"
    try:
        changes = learning_changes(load_config(TrainConfig, record / "config.yaml"), spec.config)
    except (CometError, OSError) as e:
        return False, f"the config of its kept record {record} does not load: {e}"
    if changes:
        return False, (f"its kept record {record} was trained with another config: "
                       + "; ".join(changes))
    return True, ""


@dataclass
class PlannedRun:
    """Where a sweep's run stands before the sweep runs it."""

    spec: RunSpec
    state: str  # "finished", "kept" (its kept record stands for it), "resume" or "fresh"
    steps: int  # env steps of its newest checkpoint (its kept record's, where that stands)
    failed: str = ""  # the FAILED its last try left (it is tried again)
    note: str = ""  # why a kept record does not stand for it


def plan_sweep(specs: list[RunSpec], out: str | Path,
               kept: str | Path | None = None) -> list[PlannedRun]:
    """Each run's state in ``out`` (and, for a run with nothing there, in the kept
    records): what ``run_sweep`` skips, resumes and starts, and ``comet sweep --list``
    shows."""
    plan = []
    for spec in specs:
        directory, budget = Path(out) / spec.name, spec.config.run.total_env_steps
        state, steps = run_state(directory, budget)
        stands, note = (kept_record(Path(kept) / spec.name, spec)
                        if state == "fresh" and kept is not None else (False, ""))
        failed = directory / FAILED
        plan.append(PlannedRun(spec, "kept" if stands else state,
                               budget if stands else steps,
                               failed.read_text().strip() if failed.is_file() else "", note))
    return plan


class RunStopped(CometError):
    """A run stopped by a signal after checkpointing: not finished, not failed."""


def train_one(config, directory: str | Path, resume: bool) -> None:
    """One run, wherever a backend runs it; an error is written to FAILED, then raised;
    a stop by SIGTERM raises RunStopped and leaves no FAILED."""
    from comet.train.run import train, write_config

    directory = Path(directory)
    try:
        summary = train(config, directory, resume=resume, overwrite=not resume, progress=False)
    except BaseException as e:
        directory.mkdir(parents=True, exist_ok=True)
        if not (directory / "config.yaml").is_file():  # a failed start: the report shows it
            write_config(directory, config)
        last = traceback.extract_tb(e.__traceback__)[-1:] if e.__traceback__ else []
        where = f" ({last[0].filename}:{last[0].lineno})" if last else ""
        (directory / FAILED).write_text(f"{type(e).__name__}: {e}{where}\n")
        raise
    if summary.get("stopped_by"):
        raise RunStopped(f"stopped by {summary['stopped_by']} at {summary['env_steps']} "
                         f"env steps (checkpointed; the next sweep resumes it)")


def tail_metrics(directory: Path) -> tuple[int, float | None]:
    """The newest logged step and evaluation success of a running run (from the end of
    its metrics.jsonl, without reading the whole file)."""
    path = directory / "metrics.jsonl"
    if not path.is_file():
        return 0, None
    with open(path, "rb") as f:
        f.seek(0, 2)
        f.seek(max(0, f.tell() - 8192))
        lines = f.read().decode(errors="replace").splitlines()
    step, success = 0, None
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        step = int(row.get("step", step))
        success = row.get("eval/success_rate", success)
    return step, success


@dataclass
class SweepResult:
    finished: list[str] = field(default_factory=list)  # this invocation
    skipped: list[str] = field(default_factory=list)  # finished before it
    kept: list[str] = field(default_factory=list)  # finished in the kept records
    failed: dict[str, str] = field(default_factory=dict)  # name -> error
    stopped: bool = False  # by SIGTERM, its running runs checkpointed


def run_sweep(specs: list[RunSpec], out: str | Path, backend: Backend, max_parallel: int = 1,
              progress: bool = True, poll_seconds: float = 0.5,
              status_seconds: float = 60.0, kept: str | Path | None = None) -> SweepResult:
    """``kept``: a folder of kept records (TASK/ALGO/sSEED); a run with nothing in ``out``
    whose record there stands for it (``kept_record``) is not run again, and each run's
    record is kept there as it finishes, fails or stops, and at every status line, so
    what the runs learned outlives a machine whose ``out`` is lost with it."""
    from tqdm import tqdm

    if max_parallel < 1:
        raise ValueError(f"max_parallel must be >= 1, got {max_parallel}")
    out = Path(out)
    result = SweepResult()
    waiting: deque[tuple[RunSpec, bool]] = deque()
    done_steps = 0
    notes = []
    for run in plan_sweep(specs, out, kept):
        name = run.spec.name
        if run.note:
            notes.append(f"{name} runs here: {run.note}")
        if run.state in ("finished", "kept"):
            (result.skipped if run.state == "finished" else result.kept).append(name)
            done_steps += run.spec.config.run.total_env_steps
        else:
            waiting.append((run.spec, run.state == "resume"))
    total = sum(s.config.run.total_env_steps for s in specs)
    bar = tqdm(total=total, initial=done_steps, unit="step", desc="sweep", disable=not progress)
    running: dict[str, tuple[object, RunSpec, float, int]] = {}
    last_status = time.time()

    def show(text: str) -> None:  # without the bar, a plain line (a sweep's log file)
        if progress:
            bar.write(text)
        else:
            print(text, flush=True)

    for note in notes:  # shown even when quiet: a run trained again costs hours
        if progress:
            bar.write(note)
        else:
            print(note, file=sys.stderr)

    def keep(names) -> None:
        if kept is None:
            return
        names = [n for n in names if (out / n / "metrics.jsonl").is_file()]
        with warnings.catch_warnings():
            # a run begun again from nothing is shorter than its old record for a while:
            # the old one is kept until it is overtaken
            warnings.simplefilter("ignore")
            keep_runs([out / n for n in names], [out], kept)

    def counts() -> None:
        done = len(result.finished) + len(result.skipped) + len(result.kept)
        bar.set_postfix_str(f"{done} finished, "
                            f"{len(running)} running, {len(waiting)} waiting, "
                            f"{len(result.failed)} failed", refresh=True)

    stop = StopOnSigterm()
    try:
        while (waiting or running) and not stop.signalled:
            while waiting and len(running) < max_parallel:
                spec, resume = waiting.popleft()
                directory = out / spec.name
                (directory / FAILED).unlink(missing_ok=True)
                _, start = run_state(directory, spec.config.run.total_env_steps)
                running[spec.name] = (backend.start(spec.config, directory, resume), spec,
                                      time.time(), start)
                show(f"{'resumed' if resume else 'started'} {spec.name}"
                     + (f" from {start} env steps" if resume else ""))
                counts()
            time.sleep(poll_seconds)
            progressed = done_steps
            for name, (handle, spec, started, _) in list(running.items()):
                error = backend.poll(handle)
                if error is None:
                    progressed += tail_metrics(out / name)[0]
                    continue
                del running[name]
                done_steps += spec.config.run.total_env_steps  # done for this invocation
                if error == "":
                    result.finished.append(name)
                    show(f"finished {name} ({(time.time() - started) / 60:.1f} min)")
                else:
                    failed = out / name / FAILED
                    result.failed[name] = failed.read_text().strip() if failed.is_file() \
                        else error
                    show(f"FAILED {name}: {result.failed[name]}")
                progressed += spec.config.run.total_env_steps
                keep([name])
                counts()
            bar.update(max(0, progressed - bar.n))
            if running and time.time() - last_status >= status_seconds:
                last_status = time.time()
                keep(running)
                for name, (_, spec, started, start) in running.items():
                    steps, success = tail_metrics(out / name)
                    rate = (steps - start) / max(time.time() - started, 1e-9)
                    show(f"  {name}: {steps}/{spec.config.run.total_env_steps} env steps, "
                         f"{rate:.1f} steps/s, last eval "
                         f"{'-' if success is None else f'{success:.2f}'}")
        result.stopped = stop.signalled
    finally:
        # interrupted: each run is stopped as a scheduler would (local workers get
        # SIGTERM and checkpoint before they exit)
        for handle, *_ in running.values():
            backend.stop(handle)
        keep(running)
        stop.restore()
        bar.close()
    if result.stopped:
        show(f"stopped by SIGTERM; {len(running)} running runs checkpointed")
    return result
