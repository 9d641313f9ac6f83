"""A sweep file: tasks x algorithms x seeds, the config layers of each, the budget and
the evaluation schedule. Every run is an ordinary run directory OUT/TASK/ALGO/sSEED.

    budget: 60000            # run.total_env_steps, unless a task says otherwise
    eval_every: 5000         # eval.every (checkpoints at the same steps)
    seeds: [0, 1, 2]
    overrides: [eval.episodes=30]          # for every run
    tasks:
      ObjectGoal: {config: [configs/cpu/object_goal.yaml]}
      ObjectInteraction: {config: [configs/cpu/object_interaction.yaml],
                          budget: 120000, eval_every: 10000}
    algos:
      comet: {overrides: [slots.extractor=runs/ext/extractor.safetensors]}
      comet_oracle: {seeds: [0]}                  # a row on fewer seeds
      sold: {tasks: [ObjectReaching]}             # only where it applies
      unizero: {config: [configs/cpu/unizero.yaml], overrides: [algo=unizero]}

A run's config is TrainConfig's defaults, then the task's files, the algorithm's files,
the sweep's overrides, the task's, the algorithm's, and last its own task, seed, budget
and schedule. Values given beside the file on the command line (``comet sweep FILE
threads=2``) come after the algorithm's overrides; the keys a run's name and schedule
fix are refused there. Paths in config lists are relative to the sweep file. An algorithm named
after one of TrainConfig's algorithms gets ``algo=`` that name unless it sets it.
Runs are ordered seed by seed, so that a complete one-seed comparison exists first;
``select_runs`` keeps those a session has time for (``comet sweep --only``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path

from comet.config import load_config, read_yaml
from comet.errors import CometError
from comet.train.config import ALGOS, TrainConfig

SWEEP_KEYS = {"budget", "eval_every", "seeds", "overrides", "tasks", "algos"}
ENTRY_KEYS = {"config", "overrides", "budget", "eval_every", "seeds", "tasks"}


@dataclass(frozen=True)
class RunSpec:
    task: str
    algo: str  # the sweep's name for it (comet_oracle), not only TrainConfig.algo
    seed: int
    config: TrainConfig = field(compare=False)

    @property
    def name(self) -> str:
        return f"{self.task}/{self.algo}/s{self.seed}"


def _list(value, what: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise CometError(f"{what} must be a list, got {value!r}")
    return value


def _entries(data: dict, key: str) -> dict[str, dict]:
    entries = data.get(key)
    if not isinstance(entries, dict) or not entries:
        raise CometError(f"a sweep needs {key}: a mapping of names to their settings")
    out = {}
    for name, entry in entries.items():
        entry = entry or {}
        if not isinstance(entry, dict) or set(entry) - ENTRY_KEYS:
            raise CometError(f"{key}.{name}: settings must be among {sorted(ENTRY_KEYS)}, "
                             f"got {entry!r}")
        out[str(name)] = entry
    return out


def load_sweep(path: str | Path, overrides: list[str] = ()) -> list[RunSpec]:
    """Every run of the sweep file with ``overrides`` (dotted key=value) over each, each
    config loaded and checked now (a bad value fails before any run starts), seed by
    seed."""
    path = Path(path)
    return sweep_runs(read_yaml(path), path, overrides)


def sweep_from_flags(tasks: list[str], algos: list[str], seeds: list[int],
                     config: list[str], overrides: list[str], budget: int | None = None,
                     eval_every: int | None = None) -> dict:
    """The sweep file that the command-line flags describe: every task with the same
    config files, every algorithm by name."""
    return {"tasks": {t: {"config": list(config)} for t in tasks},
            "algos": {a: {} for a in algos}, "seeds": list(seeds),
            "overrides": list(overrides), "budget": budget, "eval_every": eval_every}


# what a run's name (TASK/ALGO/sSEED), budget and schedule set
RUN_KEYS = {"env.task", "seed", "run.total_env_steps", "eval.every", "run.checkpoint_every"}


def sweep_runs(data: dict, path: Path, extra: list[str] = ()) -> list[RunSpec]:
    """The runs of a sweep mapping, ``extra`` overrides over each algorithm's; ``path``
    names it in errors, and config files are relative to its folder."""
    unknown = set(data) - SWEEP_KEYS
    if unknown:
        raise CometError(f"{path}: unknown sweep keys {sorted(unknown)}; use {sorted(SWEEP_KEYS)}")
    fixed = [o for o in extra if o.split("=", 1)[0].strip() in RUN_KEYS]
    if fixed:
        raise CometError(f"{', '.join(fixed)}: a sweep sets {', '.join(sorted(RUN_KEYS))} of "
                         "each run itself (its tasks, seeds, budget and eval_every)")
    tasks, algos = _entries(data, "tasks"), _entries(data, "algos")
    for algo, a in algos.items():
        unknown = set(_list(a.get("tasks", []), f"algos.{algo}.tasks")) - set(tasks)
        if unknown:
            raise CometError(f"{path}: algos.{algo}.tasks names {sorted(unknown)}, which "
                             f"are not among the sweep's tasks {sorted(tasks)}")
    seeds = _list(data.get("seeds", [0]), "seeds")
    common = _list(data.get("overrides"), "overrides")
    specs = []
    for seed in sorted({s for a in algos.values() for s in _list(a.get("seeds", seeds),
                                                                 "seeds")}):
        for task, t in tasks.items():
            for algo, a in algos.items():
                if seed not in _list(a.get("seeds", seeds), "seeds") \
                        or task not in a.get("tasks", tasks):
                    continue
                files = [path.parent / f for f in _list(t.get("config"), f"tasks.{task}.config")
                         + _list(a.get("config"), f"algos.{algo}.config")]
                budget = a.get("budget", t.get("budget", data.get("budget")))
                every = a.get("eval_every", t.get("eval_every", data.get("eval_every")))
                own = [f"env.task={task}", f"seed={seed}"]
                if budget is not None:
                    own.append(f"run.total_env_steps={budget}")
                if every is not None:
                    own += [f"eval.every={every}", f"run.checkpoint_every={every}"]
                overrides = ([f"algo={algo}"] if algo in ALGOS else []) + common \
                    + _list(t.get("overrides"), f"tasks.{task}.overrides") \
                    + _list(a.get("overrides"), f"algos.{algo}.overrides") + list(extra) + own
                try:
                    config = load_config(TrainConfig, files, overrides)
                except CometError as e:
                    raise CometError(f"{path}, run {task}/{algo}/s{seed}: {e}") from e
                specs.append(RunSpec(task, algo, int(seed), config))
    return specs


def select_runs(specs: list[RunSpec], patterns: list[str]) -> list[RunSpec]:
    """The runs whose TASK/ALGO/sSEED name matches one of the shell patterns
    (``ObjectComparison/*/s0``), in the sweep's order. A pattern that matches no run
    is an error: a typo would otherwise run nothing and report success."""
    for pattern in patterns:
        if not any(fnmatchcase(s.name, pattern) for s in specs):
            raise CometError(f"--only {pattern!r} matches none of the sweep's runs "
                             f"(names are TASK/ALGO/sSEED, e.g. {specs[0].name})")
    return [s for s in specs if any(fnmatchcase(s.name, p) for p in patterns)]
