"""The ``comet`` command line."""

from __future__ import annotations

import argparse
import math
import sys

from comet.errors import CometError


def _collect(args: argparse.Namespace) -> None:
    from comet.data.frames import collect

    env_kwargs = {}
    if args.render_size is not None:
        env_kwargs["render_size"] = args.render_size
    summary = collect(args.task, args.steps, args.out, seed=args.seed, overwrite=args.overwrite,
                      masks=args.masks, env_kwargs=env_kwargs, progress=not args.quiet)
    print(f"wrote {summary['steps']} steps ({summary['episodes']} finished episodes, "
          f"random-policy success rate {summary['success_rate']:.3f}) to {summary['path']}")


def _pretrain(args: argparse.Namespace) -> None:
    from comet.config import load_config
    from comet.slots.pretrain import PretrainOptions, pretrain

    options = load_config(PretrainOptions, base={
        "data": args.data, "out": args.out, "steps": args.steps, "device": args.device,
        "max_minutes": args.max_minutes, "threads": args.threads, "seed": args.seed,
        "precision": args.precision}
        | ({"checkpoint_every": args.checkpoint_every} if args.checkpoint_every else {}))
    metrics = pretrain(args.extractor, options, args.config, args.overrides, resume=args.resume,
                       overwrite=args.overwrite, progress=not args.quiet)
    shown = ", ".join(f"{k} {v:.4f}" for k, v in metrics.items())
    print(f"{args.extractor} saved to {args.out}/extractor.safetensors; {shown}")


def _slots_show(args: argparse.Namespace) -> None:
    from comet.slots.show import show_slots

    path = show_slots(args.checkpoint, args.task, args.out, args.frames, args.seed, args.device)
    print(f"wrote {path}")


def _train(args: argparse.Namespace) -> None:
    from comet.config import load_config
    from comet.train.config import TrainConfig
    from comet.train.run import train

    if args.resume:
        # overrides on resume (a longer budget, a time limit) update the run's config
        out = args.resume
        config = (load_config(TrainConfig, f"{out}/config.yaml", args.overrides)
                  if args.overrides else None)
    else:
        flags = [f"{k}={v}" for k, v in (("env.task", args.task),
                                          ("slots.extractor", args.extractor),
                                          ("algo", args.algo), ("device", args.device))
                 if v is not None]
        config = load_config(TrainConfig, args.config, flags + args.overrides)
        task = config.env.task.replace("/", "_")
        out = args.out or f"runs/{config.algo}_{task}_s{config.seed}"
    summary = train(config, out, resume=bool(args.resume), overwrite=args.overwrite,
                    progress=not args.quiet)
    if summary.get("stopped_by"):
        print(f"stopped by {summary['stopped_by']} at {summary['env_steps']} env steps with a "
              f"checkpoint; continue with: comet train --resume {out}")
        return
    print(f"finished {summary['env_steps']} env steps in {summary['wall_minutes']:.1f} min: "
          f"eval success {summary.get('success_rate', float('nan')):.3f}, "
          f"return {summary.get('return', float('nan')):.3f}")
    if "random_success_rate" in summary:
        print(_beside_random(summary))
    print(f"logs: {out}/metrics.jsonl, TensorBoard: tensorboard --logdir {out}/tb, "
          f"checkpoints: {out}/checkpoints")


def _eval(args: argparse.Namespace) -> None:
    from comet.train.run import evaluate_run

    result = evaluate_run(args.run, args.episodes, args.simulations, args.step,
                          progress=not args.quiet, beside_random=args.beside_random)
    print(", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                    for k, v in result.items()))
    if args.beside_random:
        print(_beside_random(result))


def _beside_random(result: dict) -> str:
    """A greedy evaluation's success beside the random policy's, each with its standard
    error over the episodes; their returns too where a return is not the success (Defend
    The Line's kills, Block Lifting's shaped reward); and the share of each one's episodes
    the time limit ended (a greedy policy stuck at a wall runs out the clock)."""
    n = result["episodes"]

    def rate(p: float) -> str:
        return f"{p:.3f} +- {math.sqrt(p * (1 - p) / n):.3f}"

    line = (f"greedy success {rate(result['success_rate'])} over {n} episodes; a uniform "
            f"random policy on the same episodes: {rate(result['random_success_rate'])}")
    if (result["return"], result["random_return"]) != (result["success_rate"],
                                                       result["random_success_rate"]):
        line += (f"\ngreedy return {result['return']:.3f} +- {result['return_se']:.3f}; the "
                 f"random policy's {result['random_return']:.3f} +- "
                 f"{result['random_return_se']:.3f}")
    if "timeout_rate" in result and "random_timeout_rate" in result:
        line += (f"\nepisodes the time limit ended: greedy {result['timeout_rate']:.0%}, "
                 f"random {result['random_timeout_rate']:.0%}")
    return line


def _sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from comet.sweep.runner import run_sweep
    from comet.sweep.spec import load_sweep, select_runs, sweep_from_flags, sweep_runs

    if args.file is not None and "=" in args.file and not Path(args.file).is_file():
        args.overrides.insert(0, args.file)  # argparse gave the first override as FILE
        args.file = None
    if args.file is not None:
        if args.tasks or args.algos:
            raise CometError("give a sweep file or --tasks/--algos, not both")
        specs = load_sweep(args.file, args.overrides)
    else:
        if not (args.tasks and args.algos):
            raise CometError("a sweep needs a sweep file, or --tasks and --algos")
        data = sweep_from_flags(args.tasks.split(","), args.algos.split(","),
                                [int(s) for s in args.seeds.split(",")], args.config or [],
                                args.overrides, args.budget, args.eval_every)
        specs = sweep_runs(data, Path("flags"))
    if args.only:
        specs = select_runs(specs, args.only)
    if args.list:
        return _list_sweep(specs, args.out, args.kept)
    if args.backend == "ray":
        from comet.sweep.ray_backend import RayBackend

        backend = RayBackend(args.address)
    else:
        if args.address:
            raise CometError("--address is for --backend ray")
        from comet.sweep.local import LocalBackend

        backend = LocalBackend()
    result = run_sweep(specs, args.out, backend, args.max_parallel, progress=not args.quiet,
                       status_seconds=args.status_every, kept=args.kept)
    print(f"sweep {args.out}: {len(result.finished)} runs finished now, "
          f"{len(result.skipped)} finished before, "
          + (f"{len(result.kept)} finished in {args.kept}, " if args.kept else "")
          + f"{len(result.failed)} failed")
    for name, error in result.failed.items():
        print(f"  {name}: {error}", file=sys.stderr)
    if result.stopped:
        print("stopped by SIGTERM: the same command resumes it", file=sys.stderr)
    return 1 if result.failed or result.stopped else 0


def _list_sweep(specs, out: str, kept: str | None) -> int:
    """``comet sweep ... --list``: each run's state and env steps, in the sweep's order,
    and what is left; nothing is run."""
    from comet.sweep.runner import plan_sweep

    plan = plan_sweep(specs, out, kept)
    width = max((len(r.spec.name) for r in plan), default=0)
    for r in plan:
        budget = r.spec.config.run.total_env_steps
        line = f"{r.spec.name:<{width}}  {r.state:<8}  {r.steps}/{budget}"
        if r.failed:
            line += f"  (its last try failed: {r.failed.splitlines()[0]})"
        if r.note:
            line += f"  ({r.note})"
        print(line)
    total = sum(r.spec.config.run.total_env_steps for r in plan)
    done = sum(min(r.steps, r.spec.config.run.total_env_steps) for r in plan)
    counts = {s: sum(r.state == s for r in plan) for s in ("finished", "kept", "resume", "fresh")}
    print(f"{len(plan)} runs: {counts['finished']} finished, {counts['kept']} kept records, "
          f"{counts['resume']} to resume, {counts['fresh']} to start; {done} of {total} env "
          f"steps done ({total - done} left)")
    return 0


def _viz(args: argparse.Namespace) -> None:
    from comet.report.viz import write_viz

    out = args.out or f"{args.run}/viz"
    page = write_viz(args.run, out, args.step, args.episodes, args.horizon, args.seed,
                     progress=not args.quiet)
    print(f"wrote {page}")


def _report(args: argparse.Namespace) -> None:
    from comet.report.report import write_report

    page = write_report(args.runs, args.out, args.smoothing, progress=not args.quiet,
                        keep=args.keep_runs, algos=args.algos, versus=args.versus)
    print(f"wrote {page} (and scores.md, scores.csv, figures/ beside it)")


def _tasks(args: argparse.Namespace) -> None:
    from comet.envs import TASKS, make_env

    for name in TASKS:
        try:
            env = make_env(name)
        except CometError as e:  # a simulator task whose package is not installed
            print(f"{name:20s} comet/{name}-v0  ({e})")
            continue
        print(f"{name:20s} comet/{name}-v0  obs {env.observation_space.shape}  "
              f"actions {env.action_space}")
        env.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="comet", description="COMET: object-centric model-based RL with MCTS.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("collect", help="collect random-policy frames into an HDF5 dataset")
    p.add_argument("--task", required=True, help="task name (ObjectGoal, ...) or gymnasium id")
    p.add_argument("--steps", type=int, required=True, help="environment steps to record")
    p.add_argument("--out", required=True, help="output .h5 file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--masks", action="store_true",
                   help="also store segmentation masks (RandomObjs always has them)")
    p.add_argument("--render-size", type=int, default=None, help="image side (default 64)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)

    p = sub.add_parser("pretrain", help="pretrain a slot extractor on a collected dataset")
    p.add_argument("--extractor", required=True, choices=["slate", "dinosaur", "slotcontrast"])
    p.add_argument("--data", required=True, help="an .h5 file from comet collect")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--config", default=None, help="YAML file of extractor config values")
    p.add_argument("--steps", type=int, default=None, help="default: the config's steps")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this wall time")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16"],
                   help="bf16: bfloat16 autocast (fast on CPUs with AMX/AVX512-BF16 and GPUs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="pretraining steps between checkpoints (default 500)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="extractor config values")
    p.set_defaults(func=_pretrain)

    p = sub.add_parser("slots", help="inspect a slot extractor")
    slots_sub = p.add_subparsers(dest="slots_command", required=True, metavar="SUBCOMMAND")
    s = slots_sub.add_parser("show", help="a PNG of each slot's attention map beside the frame")
    s.add_argument("--checkpoint", required=True, help="run directory or .safetensors file")
    s.add_argument("--task", required=True)
    s.add_argument("--out", default="slots.png")
    s.add_argument("--frames", type=int, default=6)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--device", default="cpu")
    s.set_defaults(func=_slots_show)

    p = sub.add_parser("train", help="train COMET (or a baseline: UniZero, OCRL-PPO) on a task")
    p.add_argument("--task", default=None, help="task name or gymnasium id (image observations)")
    p.add_argument("--extractor", default=None, help="'oracle' or a pretrained extractor path")
    p.add_argument("--algo", default=None,
                   help="comet (default), unizero, ocrl_ppo, ocdreamer, sold, or random (a "
                        "uniform random policy on the same schedule: the level scores are "
                        "read against)")
    p.add_argument("--device", default=None, help="cpu or cuda")
    p.add_argument("--config", action="append", default=None,
                   help="YAML file of TrainConfig values; repeat it to layer files, each "
                        "over the one before (a task's config, then a recipe)")
    p.add_argument("--out", default=None, help="run directory (default runs/ALGO_TASK_sSEED)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="TrainConfig values by dotted key (optim.lr=3e-4, env.num_envs=4)")
    p.set_defaults(func=_train)

    p = sub.add_parser("eval", help="evaluate a training run's newest checkpoint (greedy)")
    p.add_argument("--run", required=True, help="run directory")
    p.add_argument("--step", type=int, default=None,
                   help="the checkpoint at this many env steps (default: the newest)")
    p.add_argument("--episodes", type=int, default=None, help="default: the run's eval.episodes")
    p.add_argument("--simulations", type=int, default=None,
                   help="default: the run's eval.simulations")
    p.add_argument("--beside-random", action="store_true",
                   help="also a uniform random policy on the same episodes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_eval)

    p = sub.add_parser("sweep", help="run (or resume) a grid of tasks x algorithms x seeds")
    p.add_argument("file", nargs="?", default=None, help="a sweep file (comet/sweep/spec.py)")
    p.add_argument("--out", required=True, help="the sweep's folder: OUT/TASK/ALGO/sSEED")
    p.add_argument("--max-parallel", type=int, default=1, help="runs at a time")
    p.add_argument("--backend", default="local", choices=["local", "ray"],
                   help="local worker processes, or Ray tasks (run directories on storage "
                        "every node sees)")
    p.add_argument("--address", default=None, help="--backend ray: the cluster's address")
    p.add_argument("--tasks", default=None, help="without a file: comma-separated tasks")
    p.add_argument("--algos", default=None, help="without a file: comma-separated algorithms")
    p.add_argument("--seeds", default="0", help="without a file: comma-separated seeds")
    p.add_argument("--budget", type=int, default=None, help="without a file: env steps")
    p.add_argument("--eval-every", type=int, default=None, help="without a file")
    p.add_argument("--config", action="append", default=None,
                   help="without a file: YAML files of every run (repeat to layer)")
    p.add_argument("--status-every", type=float, default=60.0,
                   help="seconds between the running runs' status lines")
    p.add_argument("--only", action="append", default=None, metavar="PATTERN",
                   help="run only the runs whose TASK/ALGO/sSEED matches this shell pattern "
                        "(repeat for more); the others are left as they are")
    p.add_argument("--kept", default=None, metavar="DIR",
                   help="records kept by 'comet report --keep-runs DIR': a run not in OUT "
                        "that finished there with the same config is not run again")
    p.add_argument("--list", action="store_true",
                   help="run nothing: list each run's state (finished, kept, resume, fresh) "
                        "and env steps, and what is left")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar: the runs' starts, ends and status lines print as "
                        "plain lines (for a log file)")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="TrainConfig values of every run; with a file, over its own "
                        "and right after it (comet sweep FILE threads=2 --out OUT)")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("report", help="curves, normalized scores and an HTML page of runs")
    p.add_argument("runs", nargs="+", metavar="DIR", help="run directories or folders of them")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--smoothing", type=float, default=0.5,
                   help="exponential smoothing of the curves (the paper's 0.5)")
    p.add_argument("--keep-runs", default=None, metavar="DIR",
                   help="also copy each run's record (config, evaluations, summary; no "
                        "weights) to DIR, from which the same report can be made again")
    p.add_argument("--algos", action="append", default=None, metavar="PATTERN",
                   help="report only the algorithms whose names match this shell pattern "
                        "(a sweep's names: comet, comet_oracle, 'ocrl_ppo*'); repeatable. "
                        "--keep-runs still keeps every run found")
    p.add_argument("--versus", default=None, metavar="ALGO",
                   help="also tabulate ALGO's mean normalized score minus each other "
                        "algorithm's, paired by seed, with its standard error")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_report)

    p = sub.add_parser("viz", help="slot maps, causality scores and imagined rollouts of a run")
    p.add_argument("--run", required=True, help="a COMET run directory")
    p.add_argument("--step", type=int, default=None, help="default: the newest checkpoint")
    p.add_argument("--episodes", type=int, default=2, help="greedy episodes to draw")
    p.add_argument("--horizon", type=int, default=5, help="imagined steps per rollout")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="default: RUN/viz (the report links it)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_viz)

    p = sub.add_parser("tasks", help="list the registered COMET tasks")
    p.set_defaults(func=_tasks)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
    except CometError as e:
        print(f"comet {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"comet {args.command}: interrupted", file=sys.stderr)
        return 130
    return code or 0


if __name__ == "__main__":
    sys.exit(main())
