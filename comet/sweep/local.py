"""Runs a sweep on this machine: each run in its own worker process (standard library
``multiprocessing``, spawned), at most ``max_parallel`` at a time, each with its own torch
threads (its config's ``threads``). Running the same sweep again resumes every
unfinished run from its newest checkpoint and leaves finished ones alone, so a sweep
longer than a working day runs in pieces. A run that raises writes its error to FAILED
in its directory and the others go on.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from comet.report.runs import FAILED
from comet.sweep.spec import RunSpec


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


def _work(config, directory: str, resume: bool) -> None:
    """One run, in its own process."""
    from comet.train.run import train

    directory = Path(directory)
    try:
        train(config, directory, resume=resume, overwrite=not resume, progress=False)
    except BaseException as e:
        directory.mkdir(parents=True, exist_ok=True)
        last = traceback.extract_tb(e.__traceback__)[-1:] if e.__traceback__ else []
        where = f" ({last[0].filename}:{last[0].lineno})" if last else ""
        (directory / FAILED).write_text(f"{type(e).__name__}: {e}{where}\n")
        raise SystemExit(1) from e


def _tail_step(directory: Path) -> tuple[int, float | None]:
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
    failed: dict[str, str] = field(default_factory=dict)  # name -> error


def run_local(specs: list[RunSpec], out: str | Path, max_parallel: int = 1,
              progress: bool = True, poll_seconds: float = 0.5,
              status_seconds: float = 60.0) -> SweepResult:
    from tqdm import tqdm

    if max_parallel < 1:
        raise ValueError(f"max_parallel must be >= 1, got {max_parallel}")
    out = Path(out)
    result = SweepResult()
    waiting: deque[tuple[RunSpec, bool]] = deque()
    done_steps = 0
    for spec in specs:
        state, steps = run_state(out / spec.name, spec.config.run.total_env_steps)
        if state == "finished":
            result.skipped.append(spec.name)
            done_steps += spec.config.run.total_env_steps
        else:
            waiting.append((spec, state == "resume"))
    total = sum(s.config.run.total_env_steps for s in specs)
    bar = tqdm(total=total, initial=done_steps, unit="step", desc="sweep", disable=not progress)
    ctx = mp.get_context("spawn")
    running: dict[str, tuple[mp.Process, RunSpec, float, int]] = {}
    last_status = time.time()

    def show(text: str) -> None:
        if progress:
            bar.write(text)

    def postfix() -> None:
        bar.set_postfix_str(f"{len(result.finished) + len(result.skipped)} finished, "
                            f"{len(running)} running, {len(waiting)} waiting, "
                            f"{len(result.failed)} failed", refresh=True)

    try:
        while waiting or running:
            while waiting and len(running) < max_parallel:
                spec, resume = waiting.popleft()
                directory = out / spec.name
                (directory / FAILED).unlink(missing_ok=True)
                _, start = run_state(directory, spec.config.run.total_env_steps)
                proc = ctx.Process(target=_work, args=(spec.config, str(directory), resume),
                                   name=spec.name, daemon=False)
                proc.start()
                running[spec.name] = (proc, spec, time.time(), start)
                show(f"{'resumed' if resume else 'started'} {spec.name}"
                     + (f" from {start} env steps" if resume else ""))
                postfix()
            time.sleep(poll_seconds)
            progressed = done_steps
            for name, (proc, spec, started, _start) in list(running.items()):
                steps, _ = _tail_step(out / name)
                if proc.is_alive():
                    progressed += steps
                    continue
                proc.join()
                del running[name]
                budget = spec.config.run.total_env_steps
                if proc.exitcode == 0:
                    result.finished.append(name)
                    done_steps += budget
                    show(f"finished {name} ({(time.time() - started) / 60:.1f} min)")
                else:
                    error_file = out / name / FAILED
                    error = error_file.read_text().strip() if error_file.is_file() else \
                        f"exit code {proc.exitcode}"
                    result.failed[name] = error
                    done_steps += budget  # counted as done: it will not run again now
                    show(f"FAILED {name}: {error}")
                progressed += budget
                postfix()
            bar.update(max(0, progressed - bar.n))
            if running and time.time() - last_status >= status_seconds:
                last_status = time.time()
                for name, (_, spec, started, start) in running.items():
                    steps, success = _tail_step(out / name)
                    rate = (steps - start) / max(time.time() - started, 1e-9)
                    show(f"  {name}: {steps}/{spec.config.run.total_env_steps} env steps, "
                         f"{rate:.1f} steps/s, last eval "
                         f"{'-' if success is None else f'{success:.2f}'}")
    finally:
        for proc, *_ in running.values():  # interrupted: each keeps its last checkpoint
            proc.terminate()
        for proc, *_ in running.values():
            proc.join()
        bar.close()
    return result
