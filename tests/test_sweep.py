"""comet sweep: a grid of tiny runs in worker processes, resumed run by run after a
kill, a failed run reported without stopping the others."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from test_train import TINY

from comet.errors import CometError
from comet.report.archive import keep_runs
from comet.report.runs import read_run
from comet.sweep.local import LocalBackend
from comet.sweep.runner import kept_record, run_sweep
from comet.sweep.spec import load_sweep, select_runs


def sweep_file(tmp_path, budget=60, tasks=("ObjectGoal", "ObjectComparison"), **more):
    data = {"budget": budget, "eval_every": 30, "seeds": [0],
            "overrides": TINY + ["env.kwargs={max_steps: 20}"],
            "tasks": tasks if isinstance(tasks, dict) else {t: {} for t in tasks},
            "algos": {"comet": {}, "unizero": {}}} | more
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))  # the file's order is the runs'
    return path


def test_a_sweep_file_composes_each_runs_config_seed_by_seed(tmp_path):
    (tmp_path / "goal.yaml").write_text("search: {discount: 0.9}\n")
    path = sweep_file(tmp_path, seeds=[0, 1],
                      tasks={"ObjectGoal": {"config": ["goal.yaml"], "budget": 90},
                             "ObjectComparison": {"eval_every": 15}},
                      algos={"comet": {}, "oracle_row": {"seeds": [0],
                                                         "overrides": ["optim.lr=0.01"]},
                             "goal_only": {"tasks": ["ObjectGoal"],
                                           "overrides": ["algo=comet"]}})
    specs = load_sweep(path)
    assert [s.name for s in specs] == [
        "ObjectGoal/comet/s0", "ObjectGoal/oracle_row/s0", "ObjectGoal/goal_only/s0",
        "ObjectComparison/comet/s0", "ObjectComparison/oracle_row/s0",
        "ObjectGoal/comet/s1", "ObjectGoal/goal_only/s1", "ObjectComparison/comet/s1"]
    goal, row, comp = specs[0].config, specs[1].config, specs[3].config
    assert goal.search.discount == 0.9 and comp.search.discount == 0.997  # the task's file
    assert goal.run.total_env_steps == 90 and comp.run.total_env_steps == 60
    assert (comp.eval.every, comp.run.checkpoint_every, goal.eval.every) == (15, 15, 30)
    assert row.optim.lr == 0.01 and goal.optim.lr == 1e-4 and row.algo == "comet"
    assert specs[5].config.seed == 1 and goal.env.task == "ObjectGoal"
    assert goal.model.embed_dim == 16  # the sweep's overrides
    for bad, message in (({"algos": {"comet": {"budgett": 3}}}, "settings must be"),
                         ({"taks": {}}, "unknown sweep keys"),
                         ({"algos": {"comet": {"tasks": ["ObjectGaol"]}}}, "ObjectGaol"),
                         ({"overrides": ["optim.lr=-1"]}, "ObjectGoal/comet/s0")):
        with pytest.raises(CometError, match=message):
            load_sweep(sweep_file(tmp_path, **bad))


def test_values_beside_a_sweep_file_go_over_every_run_but_not_over_its_name(tmp_path, capsys):
    from comet.cli import main

    path = sweep_file(tmp_path, algos={"comet": {}, "row": {"overrides": ["algo=comet",
                                                                        "optim.lr=0.01"]}})
    specs = load_sweep(path, ["threads=2", "optim.lr=0.02"])
    assert len(specs) == 4
    for spec in specs:  # over the algorithm's own overrides too
        assert (spec.config.threads, spec.config.optim.lr) == (2, 0.02)
    assert specs[0].config.model.embed_dim == 16  # the file's own values stay
    assert [s.config.threads for s in load_sweep(path)] == [1] * 4
    for bad in ("seed=3", "env.task=ObjectGoal", "run.total_env_steps=5"):
        with pytest.raises(CometError, match="a sweep sets"):
            load_sweep(path, [bad])
    # the command line passes them on: refused before any run starts
    assert main(["sweep", str(path), "seed=3", "--out", str(tmp_path / "out")]) == 2
    assert "a sweep sets" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_only_keeps_the_matching_runs_in_the_sweeps_order_and_rejects_a_pattern_matching_none(
        tmp_path):
    specs = load_sweep(sweep_file(tmp_path, seeds=[0, 1]))
    picked = select_runs(specs, ["ObjectComparison/*/s0", "*/unizero/s1"])
    assert [s.name for s in picked] == ["ObjectComparison/comet/s0",
                                        "ObjectComparison/unizero/s0",
                                        "ObjectGoal/unizero/s1", "ObjectComparison/unizero/s1"]
    assert select_runs(specs, ["*"]) == specs
    with pytest.raises(CometError, match="'ObjectGoal/comet' matches none"):
        select_runs(specs, ["ObjectGoal/comet"])  # the seed is part of the name


def test_a_tiny_sweep_runs_every_run_and_reports_a_failed_one(tmp_path):
    out = tmp_path / "out"
    specs = load_sweep(sweep_file(tmp_path, tasks=("ObjectGoal", "ObjectComparison",
                                                   "NoSuchTask")))
    result = run_sweep(specs, out, LocalBackend(), max_parallel=2, progress=False,
                       poll_seconds=0.1)
    assert sorted(result.finished) == sorted(s.name for s in specs if "NoSuch" not in s.name)
    assert set(result.failed) == {"NoSuchTask/comet/s0", "NoSuchTask/unizero/s0"}
    assert "unknown task" in result.failed["NoSuchTask/comet/s0"]
    for name in result.finished:
        run = read_run(out / name)
        assert run.status == "finished" and run.env_steps == 60
        assert run.evals["success_rate"].steps.tolist() == [30, 60]
    assert read_run(out / "NoSuchTask/comet/s0").status == "failed"
    again = run_sweep(specs, out, LocalBackend(), max_parallel=2, progress=False,
                       poll_seconds=0.1)
    assert sorted(again.skipped) == sorted(result.finished) and not again.finished


def test_kept_records_stand_for_the_runs_they_finished_at_the_same_config(tmp_path, capsys):
    """On a fresh machine (an empty sweep folder), a run whose record `comet report
    --keep-runs` kept finished at the sweep's budget and config is not trained again; a
    record of another config, a shorter one or a damaged one does not stand, and the
    sweep says why."""
    def specs(budget=30, **algo):
        return load_sweep(sweep_file(tmp_path, budget=budget, tasks=("ObjectGoal",),
                                     algos={"comet": algo}, seeds=[0, 1]))

    first = tmp_path / "first"
    run_sweep(specs()[:1], first, LocalBackend(), progress=False, poll_seconds=0.1)
    kept = tmp_path / "kept"
    keep_runs([first / "ObjectGoal/comet/s0"], [first], kept)
    record = kept / "ObjectGoal/comet/s0"
    assert not (record / "latest.pt").exists()  # a record, no weights

    fresh = tmp_path / "fresh"
    result = run_sweep(specs(), fresh, LocalBackend(), progress=False, poll_seconds=0.1,
                       kept=kept)
    assert result.kept == ["ObjectGoal/comet/s0"] and result.finished == ["ObjectGoal/comet/s1"]
    assert not (fresh / "ObjectGoal/comet/s0").exists()
    # the run finished here is kept as it finishes, not only by a later report
    assert read_run(kept / "ObjectGoal/comet/s1").status == "finished"
    assert not (kept / "ObjectGoal/comet/s1/latest.pt").exists()

    assert kept_record(record, specs(overrides=["run.checkpoint_every=10"])[0]) == (True, "")
    stands, note = kept_record(record, specs(overrides=["optim.lr=0.01"])[0])
    assert not stands and "another config: optim.lr: 0.0001 -> 0.01" in note
    stands, note = kept_record(record, specs(budget=60)[0])
    assert not stands and "reaches only 30 of 60 env steps" in note
    assert kept_record(kept / "ObjectGoal/comet/s7", specs()[0]) == (False, "")

    (record / "config.yaml").write_text("model: {embed_dim: [\n")
    again = tmp_path / "again"
    capsys.readouterr()
    result = run_sweep(specs()[:1], again, LocalBackend(), progress=False, poll_seconds=0.1,
                       kept=kept)
    assert result.finished == ["ObjectGoal/comet/s0"] and not result.kept
    assert "ObjectGoal/comet/s0 runs here: the config of its kept record" in \
        capsys.readouterr().err


def test_a_running_runs_record_is_kept_at_each_status_line(tmp_path, capsys):
    """Before the run ends (a machine lost mid-run keeps its evaluations so far): while
    the worker still runs, the kept folder already holds its record with the
    evaluations logged by the last status line."""
    kept = tmp_path / "kept"
    record = kept / "ObjectGoal/comet/s0/metrics.jsonl"
    seen = []  # evaluations in the kept record at each poll that found the run running

    class Watching(LocalBackend):
        def poll(self, proc):
            error = super().poll(proc)
            if error is None:
                seen.append(record.read_text().count('"eval/success_rate"')
                            if record.is_file() else 0)
            return error

    specs = load_sweep(sweep_file(tmp_path, budget=150, tasks=("ObjectGoal",),
                                  algos={"comet": {}}))
    result = run_sweep(specs, tmp_path / "out", Watching(), progress=False,
                       poll_seconds=0.1, status_seconds=0.0, kept=kept)
    assert result.finished == ["ObjectGoal/comet/s0"]
    assert max(seen, default=0) >= 1, seen  # kept mid-run, not only at the end
    assert "ObjectGoal/comet/s0: " in capsys.readouterr().out  # the status lines
    assert record.read_text().count('"eval/success_rate"') == 5  # and all of it at the end


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_killed_sweep_resumes_its_unfinished_runs_and_leaves_finished_ones(tmp_path, backend):
    """The sweep's whole process group (its workers, or its local Ray cluster) is killed
    with one run finished and one mid-way."""
    if backend == "ray":
        ray = pytest.importorskip("ray")  # a dev extra: make test installs it
    budget = 150  # each run's; checkpoints and evaluations every 30
    path = sweep_file(tmp_path, budget=budget, tasks=("ObjectGoal",))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "comet.cli", "sweep", str(path), "--out",
                             str(out), "--quiet", "--backend", backend], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    first, second = out / "ObjectGoal/comet/s0", out / "ObjectGoal/unizero/s0"
    deadline, killed_at = time.time() + 240, None
    try:
        while time.time() < deadline and proc.poll() is None:
            if (first / "summary.json").is_file() and (second / "latest.json").is_file():
                steps = json.loads((second / "latest.json").read_text())["counters"]
                if 0 < steps["env_steps"] < budget:
                    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers
                    killed_at = steps["env_steps"]
                    break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert killed_at is not None, proc.stderr.read().decode()[-2000:]
    assert not (second / "summary.json").exists()
    untouched = {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()}
    if backend == "ray":
        from comet.sweep.ray_backend import RayBackend

        runner = RayBackend(num_cpus=2)
    else:
        runner = LocalBackend()
    try:
        result = run_sweep(load_sweep(path), out, runner, progress=False, poll_seconds=0.1)
    finally:
        if backend == "ray":
            ray.shutdown()
    assert result.skipped == ["ObjectGoal/comet/s0"] and result.finished == [
        "ObjectGoal/unizero/s0"]
    assert {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()} == untouched
    summary = json.loads((second / "summary.json").read_text())
    # resumed from its newest checkpoint, not restarted (the kill may have come just
    # after a newer checkpoint than the one read)
    assert summary["env_steps"] == budget
    assert summary["session_env_steps"] <= budget - killed_at
    run = read_run(second)
    assert run.evals["success_rate"].steps.tolist() == list(range(30, budget + 1, 30))


def test_a_sigterm_stops_the_sweep_with_its_running_run_checkpointed_where_it_is(tmp_path):
    """Between periodic checkpoints (only at 0 and the end here), SIGTERM to the sweep's
    own process: its worker checkpoints the steps it has, and a rerun resumes there."""
    path = sweep_file(tmp_path, budget=3000, tasks=("ObjectGoal",), eval_every=3000,
                      algos={"comet": {}})
    out, run = tmp_path / "out", tmp_path / "out/ObjectGoal/comet/s0"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    kept = tmp_path / "kept"
    proc = subprocess.Popen([sys.executable, "-m", "comet.cli", "sweep", str(path), "--out",
                             str(out), "--kept", str(kept), "--quiet"], env=env,
                            start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline, logged = time.time() + 240, 0
    try:
        while time.time() < deadline and proc.poll() is None and logged < 90:
            metrics = run / "metrics.jsonl"
            if metrics.is_file():
                rows = [json.loads(x) for x in metrics.read_text().splitlines() if x]
                logged = max([r.get("step", 0) for r in rows] + [0])
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)  # the sweep alone, not its process group
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    stderr = proc.stderr.read().decode()
    assert logged >= 90 and code == 1 and "stopped by SIGTERM" in stderr, stderr[-2000:]
    steps = json.loads((run / "latest.json").read_text())["counters"]["env_steps"]
    assert logged <= steps < 3000  # checkpointed at the stop, past what had been logged
    assert not (run / "summary.json").exists()
    assert not (run / "FAILED").exists()  # stopped, not failed
    record = kept / "ObjectGoal/comet/s0"  # kept at the stop, so it outlives `out`
    assert json.loads((record / "latest.json").read_text())["counters"]["env_steps"] == steps
    assert (record / "metrics.jsonl").read_text() == "".join(
        line + "\n" for line in (run / "metrics.jsonl").read_text().splitlines()
        if '"eval/' in line)
    specs = load_sweep(sweep_file(tmp_path, budget=steps + 30, tasks=("ObjectGoal",),
                                  eval_every=3000, algos={"comet": {}}))
    result = run_sweep(specs, out, LocalBackend(), progress=False, poll_seconds=0.1)
    assert result.finished == ["ObjectGoal/comet/s0"]
    assert json.loads((run / "summary.json").read_text())["session_env_steps"] == 30


def test_the_same_sweep_as_flags(tmp_path, capsys):
    from comet.cli import main

    out = tmp_path / "out"
    args = ["sweep", "--tasks", "ObjectGoal", "--algos", "comet", "--seeds", "3", "--budget",
            "30", "--eval-every", "30", "--out", str(out), "--quiet", *TINY,
            "env.kwargs={max_steps: 20}"]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()  # quiet: no bar, the events as lines
    assert lines[0] == "started ObjectGoal/comet/s3"
    assert lines[1].startswith("finished ObjectGoal/comet/s3 (")
    assert "1 runs finished now" in lines[2]
    run = read_run(out / "ObjectGoal/comet/s3")
    assert (run.seed, run.env_steps, run.status) == (3, 30, "finished")
    fresh = tmp_path / "fresh"  # the finished run as a kept record
    assert main([str(fresh) if a == str(out) else a for a in args] + ["--kept", str(out)]) == 0
    assert f"0 runs finished now, 0 finished before, 1 finished in {out}" in \
        capsys.readouterr().out and not fresh.exists()
    # --list runs nothing: each run's state, and what is left
    both = [*args[:4], "comet,unizero", *args[5:]]
    assert main(both + ["--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["ObjectGoal/comet/s3", "finished", "30/30"]
    assert lines[1].split() == ["ObjectGoal/unizero/s3", "fresh", "0/30"]
    assert lines[2] == ("2 runs: 1 finished, 0 kept records, 0 to resume, 1 to start; "
                        "30 of 60 env steps done (30 left)")
    assert main([str(fresh) if a == str(out) else a for a in both]
                + ["--kept", str(out), "--list"]) == 0
    assert capsys.readouterr().out.splitlines()[0].split()[:2] == ["ObjectGoal/comet/s3", "kept"]
    assert not (out / "ObjectGoal/unizero/s3").exists() and not fresh.exists()
    assert main(args + ["--only", "ObjectGoal/unizero/*"]) == 2  # no such run
    assert "matches none" in capsys.readouterr().err
    assert main(["sweep", "--tasks", "ObjectGoal", "--out", str(out)]) == 2  # no --algos
    assert main(args[:1] + ["--tasks", "NoSuchTask"] + args[3:]) == 1  # a failed run
    assert "unknown task" in capsys.readouterr().err
    assert main(args[:1] + ["--tasks", "NoSuchTask"] + args[3:] + ["--list"]) == 0
    listed = capsys.readouterr().out.splitlines()[0]
    assert listed.startswith("NoSuchTask/comet/s3") and "its last try failed" in listed


def test_the_same_sweep_on_a_local_ray_cluster_finishes_resumes_and_reports_failures(tmp_path):
    ray = pytest.importorskip("ray")  # a dev extra: make test installs it
    from comet.sweep.ray_backend import RayBackend

    out = tmp_path / "out"
    short = load_sweep(sweep_file(tmp_path, budget=30, tasks=("ObjectGoal", "ObjectComparison",
                                                              "NoSuchTask")))
    try:
        backend = RayBackend(num_cpus=2)
        result = run_sweep(short, out, backend, max_parallel=2, progress=False,
                           poll_seconds=0.1)
        assert len(result.finished) == 4 and set(result.failed) == {
            "NoSuchTask/comet/s0", "NoSuchTask/unizero/s0"}
        assert "unknown task" in result.failed["NoSuchTask/comet/s0"]
        # a longer budget: every finished run resumes from its checkpoint at 30
        longer = [s for s in load_sweep(sweep_file(tmp_path, budget=60, tasks=(
            "ObjectGoal", "ObjectComparison")))]
        result = run_sweep(longer, out, backend, max_parallel=2, progress=False,
                           poll_seconds=0.1)
        assert sorted(result.finished) == sorted(s.name for s in longer)
        for spec in longer:
            summary = json.loads((out / spec.name / "summary.json").read_text())
            assert (summary["env_steps"], summary["session_env_steps"]) == (60, 30)
            assert read_run(out / spec.name).evals["success_rate"].steps.tolist() == [30, 60]
        again = run_sweep(longer, out, backend, progress=False, poll_seconds=0.1)
        assert not again.finished and len(again.skipped) == 4
    finally:
        ray.shutdown()


def test_every_shipped_sweep_file_loads():
    files = sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.yaml"))
    assert {"2d_cpu.yaml", "2d_cpu_ocdreamer.yaml"} <= {f.name for f in files}
    for path in files:
        runs = load_sweep(path)
        assert runs and len({r.name for r in runs}) == len(runs), path
    dreamer = load_sweep(files[[f.name for f in files].index("2d_cpu_ocdreamer.yaml")])
    # the check comes first: Object Goal with oracle slots
    assert (dreamer[0].task, dreamer[0].config.algo, dreamer[0].config.slots.extractor) == (
        "ObjectGoal", "ocdreamer", "oracle")
