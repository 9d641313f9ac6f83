"""Does our UniZero learn as LightZero 0.2.0's does? CartPole-v1 at the same settings
(configs/cpu/unizero_cartpole_lightzero.yaml; LightZero's side:
benchmarks/lightzero_cartpole.py), three seeds each, the mean greedy return at 5k, 10k
and 20k env steps with the seeds' spread. Target (issue 24): each of our means within
the spread of LightZero's seeds (their min to max), or the gap stated.

    python benchmarks/unizero_fidelity.py --peer-venv PEER [--seeds 0 1 2] [--out DIR]

Runs are kept in OUT/ours/sN (ordinary run directories) and OUT/lightzero/sN; a run
already finished is read, not rerun, and an interrupted one of ours resumes, so the
check can be spread over several sessions. Each finished run's evaluations are also
written to KEEP (``--keep``, default docs/results/unizero_fidelity: ours as a run
record without weights, LightZero's as sN.json), so that they outlive the machine; a
run found there is not rerun. ``--report-only`` prints what is there.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from lightzero_cartpole import last_env_step

from comet.config import load_config
from comet.report.archive import keep_runs
from comet.train.config import TrainConfig
from comet.train.run import train

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/cpu/unizero_cartpole_lightzero.yaml"
POINTS = (5000, 10000, 20000)


def _evals(run: Path) -> dict[int, float]:
    """Evaluation returns by env step in a run directory or record (empty if none)."""
    path = run / "metrics.jsonl"
    rows = [json.loads(x) for x in path.read_text().splitlines()] if path.is_file() else []
    return {r["step"]: r["eval/return"] for r in rows if "eval/return" in r}


def ours(out: Path, keep: Path, seed: int, steps: int, episodes: int) -> dict[int, float]:
    """Evaluation returns by env step of our run (trained here unless finished, here or
    in the kept records)."""
    if (keep / "ours" / f"s{seed}" / "summary.json").is_file():
        return _evals(keep / "ours" / f"s{seed}")
    run = out / "ours" / f"s{seed}"
    if not (run / "summary.json").is_file():
        resume = (run / "latest.json").is_file()
        config = load_config(TrainConfig, CONFIG, [
            f"seed={seed}", f"run.total_env_steps={steps}", "eval.every=5000",
            "run.checkpoint_every=5000", f"eval.episodes={episodes}"])
        if "stopped_by" in train(config, run, resume=resume, overwrite=not resume,
                                 progress=False):
            sys.exit(f"{run}: stopped by SIGTERM; the same command resumes it")
    keep_runs([run], [out], keep)
    return _evals(run)


def lightzero(out: Path, keep: Path, seed: int, steps: int, episodes: int,
              peer: Path | None) -> dict[int, float]:
    """Evaluation returns by env step of LightZero's run (run in its venv unless one
    reached ``steps`` before, here or in the kept records)."""
    kept = keep / "lightzero" / f"s{seed}.json"
    if kept.is_file():
        found = {int(k): v for k, v in json.loads(kept.read_text()).items()}
        if found and max(found) >= steps:
            return found
    base = out / "lightzero" / f"s{seed}"
    found = _lightzero_evals(base)
    if (not found or max(found) < steps) and peer is not None:
        command = [str(peer / "bin/python"), str(ROOT / "benchmarks/lightzero_cartpole.py"),
                   "--seed", str(seed), "--steps", str(steps), "--eval-episodes",
                   str(episodes), "--out", str(base)]
        if last_env_step(base) >= steps:  # trained, but before its final evaluation
            command.append("--final-eval-only")
        else:  # an unfinished run restarts: it cannot resume
            for old in glob.glob(f"{base}*"):
                shutil.rmtree(old)
            base.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(command, check=True, cwd=ROOT, env=os.environ | {"OMP_NUM_THREADS": "1"})
        found = _lightzero_evals(base)
    if found and max(found) >= steps:
        kept.parent.mkdir(parents=True, exist_ok=True)
        kept.write_text(json.dumps({str(k): v for k, v in sorted(found.items())}, indent=1))
    return found


def _lightzero_evals(base: Path) -> dict[int, float]:
    """LightZero's periodic evaluations by env step, and its final one
    (``final_eval.json``, benchmarks/lightzero_cartpole.py)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = {}
    for path in glob.glob(f"{base}*/log/serial/events*"):
        events = EventAccumulator(path)
        events.Reload()
        if "evaluator_step/reward_mean" in events.Tags()["scalars"]:
            values |= {e.step: e.value for e in events.Scalars("evaluator_step/reward_mean")}
    final = base / "final_eval.json"
    if final.is_file():
        record = json.loads(final.read_text())
        values[record["env_step"]] = record["return"]
    return values


def at(evals: dict[int, float], step: int) -> float:
    """The evaluation nearest ``step`` (LightZero evaluates by learner iterations, so its
    env steps fall near, not on, the points), within 20% of it."""
    if not evals:
        return float("nan")
    nearest = min(evals, key=lambda s: abs(s - step))
    return evals[nearest] if abs(nearest - step) <= 0.2 * step else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer-venv", type=Path, default=None)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=max(POINTS))
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    parser.add_argument("--out", type=Path, default=ROOT / "runs/unizero_fidelity")
    parser.add_argument("--keep", type=Path, default=ROOT / "docs/results/unizero_fidelity")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    results = {"ours": {}, "lightzero": {}}
    for seed in args.seeds:
        if args.report_only:
            results["ours"][seed] = (_evals(args.keep / "ours" / f"s{seed}")
                                     or _evals(args.out / "ours" / f"s{seed}"))
            results["lightzero"][seed] = lightzero(args.out, args.keep, seed, args.steps,
                                                   args.episodes, None)
            continue
        results["lightzero"][seed] = lightzero(args.out, args.keep, seed, args.steps,
                                               args.episodes, args.peer_venv)
        results["ours"][seed] = ours(args.out, args.keep, seed, args.steps, args.episodes)
    print(f"UniZero on CartPole-v1, greedy return ({args.episodes} episodes), seeds {args.seeds}")
    print("| env steps | ours: mean (min-max) | LightZero: mean (min-max) | ours within "
          "LightZero's spread |\n|---|---|---|---|")
    for point in POINTS:
        a = np.array([at(results["ours"][s], point) for s in args.seeds])
        b = np.array([at(results["lightzero"][s], point) for s in args.seeds])
        if np.isnan(a).all() or np.isnan(b).all():
            print(f"| {point} | {np.nanmean(a) if not np.isnan(a).all() else '-'} | "
                  f"{np.nanmean(b) if not np.isnan(b).all() else '-'} | - |")
            continue
        within = np.nanmin(b) <= np.nanmean(a) <= np.nanmax(b)
        print(f"| {point} | {np.nanmean(a):.1f} ({np.nanmin(a):.0f}-{np.nanmax(a):.0f}) | "
              f"{np.nanmean(b):.1f} ({np.nanmin(b):.0f}-{np.nanmax(b):.0f}) | "
              f"{'yes' if within else 'no'} |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
