"""The mean normalized score against a hand-computed example, smoothing and the seed
band against direct loops."""

import re

import numpy as np
import pytest

from comet.report.scores import (
    PAPER_TASKS,
    Curve,
    TaskScore,
    mean_normalized_score,
    score_cell,
    seed_band,
    smooth,
    task_name,
    task_scores,
)


def curve(steps, values):
    return Curve(np.array(steps, float), np.array(values, float))


# Two algorithms, two tasks (one success-rate, one reward-normalised by 104.6), with
# evaluations at different steps and a seed of A that stopped early on Block Lifting.
TASKS = task_scores({"ObjectGoal": 100, "BlockLifting": 200})
RUNS = {
    "A": {"ObjectGoal": {0: curve([25, 50, 75, 100], [0.2, 0.4, 0.6, 0.8]),
                         1: curve([24, 52, 76, 100], [0.0, 0.2, 0.4, 0.6])},
          "BlockLifting": {0: curve([50, 100, 150, 200], [10.46, 20.92, 52.3, 104.6]),
                           1: curve([50, 100], [0.0, 52.3])}},
    "B": {"ObjectGoal": {0: curve([50, 100], [0.5, 1.0])},
          "BlockLifting": {0: curve([40, 90, 140, 190], [5.23, 10.46, 31.38, 83.68])}},
}


def test_the_table_is_the_papers_appendix():
    assert {k: (v.metric, v.normalizer, v.budget) for k, v in PAPER_TASKS.items()} == {
        "ObjectGoal": ("success_rate", 1.0, 500_000),
        "ObjectInteraction": ("success_rate", 1.0, 2_000_000),
        "ObjectComparison": ("success_rate", 1.0, 500_000),
        "PropertyComparison": ("success_rate", 1.0, 500_000),
        "ObjectReaching": ("success_rate", 1.0, 500_000),
        "BlockLifting": ("return", 104.6, 500_000),
        "CubePushing": ("success_rate", 1.0, 500_000),
        "DefendTheLine": ("return", 33.6, 1_000_000)}
    assert {k for k, v in PAPER_TASKS.items() if v.continuous} == {
        "ObjectReaching", "BlockLifting", "CubePushing"}
    assert task_name("comet/ObjectGoal-v0") == task_name("ObjectGoal") == "ObjectGoal"
    assert TASKS["ObjectGoal"].budget == 100 and TASKS["DefendTheLine"].budget == 1_000_000
    with pytest.raises(ValueError, match="no normalization"):
        task_scores({"CartPole-v1": 10})


def test_normalized_score_by_hand():
    a, b = RUNS["A"], RUNS["B"]
    # tau 0.25: Object Goal at step 25 (A's seed 1 evaluated at 24: nearest, 1 step off),
    # Block Lifting at step 50 (10.46 / 104.6 = 0.1 and 0)
    cell = score_cell(a["ObjectGoal"], TASKS["ObjectGoal"], 0.25)
    assert (cell.mean, cell.std, cell.present) == (pytest.approx(0.1), pytest.approx(0.1), 2)
    assert score_cell(a["BlockLifting"], TASKS["BlockLifting"], 0.25).mean == pytest.approx(0.05)
    s, gaps = mean_normalized_score(a, TASKS, 0.25)
    # per seed: (0.2 + 0.1) / 2 = 0.15 and (0 + 0) / 2 = 0
    assert (s.mean, s.std, s.present, s.total, gaps) == (
        pytest.approx(0.075), pytest.approx(0.075), 2, 2, [])
    # tau 1: A's seed 1 has no Block Lifting evaluation near step 200 (its last is 100)
    cell = score_cell(a["BlockLifting"], TASKS["BlockLifting"], 1.0)
    assert (cell.mean, cell.present, cell.total, cell.complete) == (1.0, 1, 2, False)
    s, gaps = mean_normalized_score(a, TASKS, 1.0)
    assert (s.mean, s.present, gaps) == (pytest.approx(0.9), 1, ["BlockLifting"])
    # B evaluates every 50 on Object Goal: nothing within half an interval of step 25
    # (its step 50 is not read as 25), so B has no score at tau 0.25
    assert score_cell(b["ObjectGoal"], TASKS["ObjectGoal"], 0.25).mean is None
    s, gaps = mean_normalized_score(b, TASKS, 0.25)
    assert s.mean is None and gaps == ["ObjectGoal"]
    # tau 0.5: Object Goal at 50 (0.5), Block Lifting at 100, nearest 90 (10.46 -> 0.1)
    s, _ = mean_normalized_score(b, TASKS, 0.5)
    assert s.mean == pytest.approx((0.5 + 0.1) / 2) and s.std == 0.0
    s, _ = mean_normalized_score(b, TASKS, 1.0)  # 1.0 and 83.68 / 104.6 = 0.8 (at 190)
    assert s.mean == pytest.approx(0.9)


def test_smoothing_and_the_seed_band_against_direct_loops():
    rng = np.random.default_rng(0)
    x = rng.random(9)
    for w in (0.0, 0.5, 0.9):
        expect, prev = [], None
        for v in x:
            prev = v if prev is None else w * prev + (1 - w) * v
            expect.append(prev)
        assert np.allclose(smooth(x, w), expect)
    with pytest.raises(ValueError):
        smooth(x, 1.0)
    a = curve([10, 20, 30, 40], [0.0, 1.0, 0.0, 1.0])
    b = curve([10, 20, 30], [1.0, 1.0, 1.0])  # a seed that stopped early
    band = seed_band([a, b], weight=0.5)
    sa, sb = smooth(a.values), smooth(b.values)
    assert band.steps.tolist() == [10, 20, 30, 40] and band.total == 2
    assert band.seeds.tolist() == [2, 2, 2, 1]
    for i in range(3):
        assert band.mean[i] == pytest.approx((sa[i] + sb[i]) / 2)
        assert band.std[i] == pytest.approx(np.std([sa[i], sb[i]]))
    assert band.mean[3] == pytest.approx(sa[3]) and band.std[3] == 0


def test_curves_refuse_what_they_cannot_mean():
    with pytest.raises(ValueError):
        curve([10, 5], [0, 1])
    with pytest.raises(ValueError):
        curve([10, 20], [0])
    assert curve([], []).at(10) is None
    assert isinstance(TASKS["BlockLifting"], TaskScore)


def make_run(root, algo, task, seed, evals, budget, extra_rows=(), failed=None, name=None):
    """A run directory as `comet train` leaves it: config.yaml, metrics.jsonl with
    eval/ rows at the given steps, and latest.json at the last of them; in a sweep's
    layout, under ``name`` (default: algo)."""
    import json

    from omegaconf import OmegaConf

    from comet.config import load_config
    from comet.train.config import TrainConfig

    path = root / f"{task}/{name or algo}/s{seed}"
    path.mkdir(parents=True)
    config = load_config(TrainConfig, overrides=[
        f"algo={algo}", f"env.task={task}", f"seed={seed}", f"run.total_env_steps={budget}"])
    (path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(config)))
    metric = "return" if task == "BlockLifting" else "success_rate"
    rows = [{"step": s, "collect_steps_per_s": 10.0} for s in range(10, budget + 1, 10)]
    rows += [{"step": s, f"eval/{metric}": v, "eval/episodes": 30} for s, v in evals]
    rows = sorted(rows, key=lambda r: r["step"]) + list(extra_rows)
    if rows and evals:
        rows = [r for r in rows if r["step"] <= max(s for s, _ in evals)] + list(extra_rows)
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    last = max([s for s, _ in evals], default=0)
    (path / "latest.json").write_text(json.dumps({"counters": {"env_steps": last}}))
    if failed:
        (path / "FAILED").write_text(failed)
    return path


def test_report_on_synthetic_runs_gives_the_table_and_marks_the_gaps(tmp_path):
    import csv

    from PIL import Image

    from comet.cli import main

    root = tmp_path / "sweep"
    for seed, final in ((0, 0.8), (1, 0.6)):
        make_run(root, "comet", "ObjectGoal", seed, [(25, 0.2), (50, 0.4), (75, 0.6),
                                                     (100, final)], 100)
    # unizero's seed 1 missed its evaluation at 50 (the others are there)
    make_run(root, "unizero", "ObjectGoal", 0, [(25, 0.1), (50, 0.3), (75, 0.3), (100, 0.5)],
             100)
    make_run(root, "unizero", "ObjectGoal", 1, [(25, 0.1), (75, 0.5), (100, 0.5)], 100)
    make_run(root, "comet", "BlockLifting", 0, [(100, 52.3), (200, 104.6)], 200)
    # a second row of the same algo under the sweep's own name (oracle slots, say)
    make_run(root, "comet", "ObjectGoal", 0, [(25, 0.9), (50, 0.9), (75, 0.9), (100, 0.9)],
             100, name="comet_oracle")
    # a run that failed at 100 steps, and one whose log was resumed from step 100
    make_run(root, "comet", "BlockLifting", 1, [(100, 20.92)], 200, failed="boom at step 130")
    make_run(root, "unizero", "BlockLifting", 0, [(100, 10.46), (200, 20.92)], 200,
             extra_rows=[{"step": 100, "eval/return": 0.0}, {"step": 150},
                         {"step": 200, "eval/return": 31.38}])
    out = tmp_path / "report"
    assert main(["report", str(root), "--out", str(out), "--quiet"]) == 0
    table = {(r["algorithm"], r["task"], float(r["tau"])): r
             for r in csv.DictReader(open(out / "scores.csv"))}

    def value(algo, task, tau):
        r = table[(algo, task, tau)]
        return (None if r["mean"] == "" else float(r["mean"]), int(r["seeds_present"]),
                int(r["seeds_total"]))

    assert value("comet", "ObjectGoal", 1.0) == (pytest.approx(0.7), 2, 2)
    assert value("comet_oracle", "ObjectGoal", 1.0) == (pytest.approx(0.9), 1, 1)
    assert value("comet", "ObjectGoal", 0.5) == (pytest.approx(0.4), 2, 2)
    assert value("unizero", "ObjectGoal", 0.5) == (pytest.approx(0.3), 1, 2)  # the gap
    assert value("comet", "BlockLifting", 0.5) == (pytest.approx(0.35), 2, 2)
    assert value("comet", "BlockLifting", 1.0) == (pytest.approx(1.0), 1, 2)  # seed 1 failed
    # the resumed log: the rows from before the resume past step 100 are dropped; unizero
    # has seed 1 on Object Goal and none on Block Lifting, so that cell lacks a seed
    assert value("unizero", "BlockLifting", 0.5) == (pytest.approx(0.0), 1, 2)
    assert value("unizero", "BlockLifting", 1.0) == (pytest.approx(0.3), 1, 2)
    # mean over both tasks, per seed: comet seed 0 at tau 1: (0.8 + 1.0) / 2; seed 1
    # lacks Block Lifting there
    assert value("comet", "mean (all tasks)", 1.0) == (pytest.approx(0.9), 1, 2)
    # unizero's Block Lifting run was evaluated at 100 and 200 only: nothing at 50
    assert value("unizero", "mean (all tasks)", 0.25) == (None, 0, 2)
    assert value("unizero", "mean (all tasks)", 0.5) == (pytest.approx((0.3 + 0.0) / 2), 1, 2)
    md = (out / "scores.md").read_text()
    # one seed has no ± (a std of 0.000 would read as measured); two seeds have theirs
    assert "| 0.300 (1 of 2 seeds) |" in md and "± 0.000 (1 of 2" not in md
    assert "| 0.700 ± 0.100 |" in md and "missing on BlockLifting" in md
    assert "logged again from step 100" in md  # the rewind is reported, not hidden
    page = (out / "report.html").read_text()
    assert "boom at step 130" in page and page.count("<details>") == 8  # one per run
    # unizero on Block Lifting: its figure's legend says which seed is absent
    assert "seed 1 not run yet" in (out / "figures" / "curve_BlockLifting.svg").read_text()
    assert not re.search(r"(src|href)=['\"](https?:|//|file:)", page)  # nothing fetched
    images = re.findall(r"src='data:image/png;base64,([^']+)'", page)
    assert len(images) == 4  # two tasks' curves, the mean score over both and over the
    # continuous-control subset (Block Lifting)
    import base64
    import io

    for data in images:
        img = Image.open(io.BytesIO(base64.b64decode(data))).convert("L")
        assert np.asarray(img).std() > 5  # not blank
    for name in ("curve_ObjectGoal", "curve_BlockLifting", "score_all_tasks",
                 "score_continuous_control"):
        assert (out / "figures" / f"{name}.png").is_file()
        assert (out / "figures" / f"{name}.svg").read_text().lstrip().startswith("<?xml")


def test_a_report_of_runs_stopped_before_their_first_evaluation(tmp_path):
    """Runs in progress with no evaluation yet: the page, a curve figure that says so and
    tables of missing cells; no score figure (there is no point to draw)."""
    from comet.cli import main

    root = tmp_path / "sweep"
    make_run(root, "comet", "ObjectGoal", 0, [], 100)
    out = tmp_path / "report"
    assert main(["report", str(root), "--out", str(out), "--quiet"]) == 0
    assert (out / "figures" / "curve_ObjectGoal.svg").read_text().count("no evaluations") == 1
    assert not list((out / "figures").glob("score_*"))
    assert "missing (0 of 1 seeds)" in (out / "scores.md").read_text()


def test_every_algorithm_keeps_one_distinct_line_style_across_figures(monkeypatch):
    """A report's dozen algorithms: matplotlib's ten colours alone repeat, so styles come
    from the report's whole list, and a task's figure draws each algorithm in its own."""
    from matplotlib.colors import to_hex

    from comet.report import figures
    from comet.report.scores import Band

    names = [f"algo{i:02d}" for i in range(40)]
    styles = figures.line_styles(names)
    assert len({(s["color"], s["linestyle"]) for s in styles.values()}) == 40
    assert figures.line_styles(names[:13]) == {n: styles[n] for n in names[:13]}
    # the random policy is the grey reference and takes no learner's colour
    with_random = figures.line_styles(names[:5] + ["random"] + names[5:13])
    assert with_random == {**{n: styles[n] for n in names[:13]},
                           "random": {"color": "0.55", "linestyle": ":"}}
    drawn = []
    monkeypatch.setattr(figures, "save", lambda fig, base: drawn.append(fig))
    steps = np.array([1.0, 2.0])
    band = Band(steps, np.array([0.1, 0.2]), np.zeros(2), np.array([1, 1]), 1)
    # a task that has only two of the algorithms draws them as every figure does
    figures.curve_figure("t", "y", {"algo11": band, "algo01": band}, {}, None, styles)
    figures.score_figure("s", steps, {"algo11": (steps, steps * 0, np.array([1, 1]), 1)},
                         None, styles)
    for fig in drawn:
        for line in fig.axes[0].get_lines():
            algo = line.get_label().split(" ")[0]
            assert to_hex(line.get_color()) == to_hex(styles[algo]["color"])
            assert line.get_linestyle() == styles[algo]["linestyle"]


def test_kept_run_records_give_the_same_report_and_the_sweep_skips_finished_ones(tmp_path):
    import json
    import shutil

    from comet.report.report import write_report
    from comet.sweep.runner import run_state

    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, "comet", "ObjectGoal", seed, [(50, 0.2 + seed / 10), (100, 0.5)], 100)
    make_run(root, "comet", "ObjectGoal", 0, [(50, 0.9), (100, 0.9)], 100, name="comet_oracle")
    make_run(root, "unizero", "ObjectGoal", 0, [(50, 0.1)], 100, failed="boom")
    finished = root / "ObjectGoal/comet/s0"
    (finished / "summary.json").write_text(json.dumps({"wall_minutes": 3.0}))
    (finished / "latest.json").write_text(json.dumps({"counters": {"env_steps": 100}}))
    (finished / "checkpoints").mkdir()
    (finished / "checkpoints/step-0000000100.pt").write_bytes(b"x" * 10_000)  # weights
    kept = tmp_path / "kept"
    write_report([root], tmp_path / "a", keep=kept, progress=False)
    write_report([kept], tmp_path / "b", progress=False)
    assert (tmp_path / "a/scores.csv").read_text() == (tmp_path / "b/scores.csv").read_text()
    assert (tmp_path / "a/scores.md").read_text() == (tmp_path / "b/scores.md").read_text()
    copy = kept / "ObjectGoal/comet/s0"
    assert not (copy / "checkpoints").exists()
    assert all("eval/" in line for line in (copy / "metrics.jsonl").read_text().splitlines())
    assert (kept / "ObjectGoal/unizero/s0/FAILED").read_text() == "boom"
    assert run_state(copy, 100) == ("finished", 100)
    # kept again from the copies themselves: nothing changes
    write_report([kept], tmp_path / "c", keep=kept, progress=False)
    assert (tmp_path / "c/scores.csv").read_text() == (tmp_path / "a/scores.csv").read_text()
    # a run restarted from scratch never shortens its record; a longer one replaces it
    record = (copy / "metrics.jsonl").read_text()
    shutil.rmtree(finished)
    make_run(root, "comet", "ObjectGoal", 0, [(50, 0.3)], 100)
    with pytest.warns(UserWarning, match="reaches only 50"):
        write_report([root], tmp_path / "d", keep=kept, progress=False)
    assert (copy / "metrics.jsonl").read_text() == record
    assert (copy / "summary.json").is_file()  # still the finished run's
    shutil.rmtree(finished)
    make_run(root, "comet", "ObjectGoal", 0, [(50, 0.3), (100, 0.4), (150, 0.6)], 150)
    write_report([root], tmp_path / "e", keep=kept, progress=False)
    assert [json.loads(x)["step"] for x in (copy / "metrics.jsonl").read_text().splitlines()
            ] == [50, 100, 150]


def test_algos_reports_only_the_matching_algorithms_and_rejects_a_pattern_matching_none(
        tmp_path, capsys):
    from comet.cli import main

    root = tmp_path / "sweep"
    for name in ("comet", "comet_oracle", "comet_tuned", "random"):
        make_run(root, "comet", "ObjectGoal", 0, [(50, 0.2), (100, 0.4)], 100, name=name)
    out = tmp_path / "report"
    assert main(["report", str(root), "--out", str(out), "--quiet", "--algos", "comet",
                 "--algos", "r*"]) == 0
    rows = {line.split(" | ")[0] for line in (out / "scores.md").read_text().splitlines()
            if line.startswith("| ")}
    assert {"| comet", "| random"} <= rows
    assert not rows & {"| comet_oracle", "| comet_tuned"}
    assert "comet_oracle" not in (out / "report.html").read_text()
    assert main(["report", str(root), "--out", str(out), "--algos", "unizero"]) == 2
    assert "--algos 'unizero' matches none" in capsys.readouterr().err


def test_versus_pairs_the_mean_scores_by_seed_with_their_standard_error(tmp_path, capsys):
    from comet.cli import main
    from comet.report.report import _difference_text
    from comet.report.scores import Difference

    root = tmp_path / "sweep"
    finals = {  # algo -> task -> seed -> success at tau 0.25, 0.5, 1 (budget 100)
        "comet": {"ObjectGoal": {0: (0.2, 0.4, 0.8), 1: (0.0, 0.2, 0.6), 2: (0.1, 0.3, 0.5)},
                  "PropertyComparison": {0: (0.1, 0.1, 0.3), 1: (0.3, 0.3, 0.3),
                                         2: (0.0, 0.2, 0.4)}},
        # seed 2 only on Object Goal: no two-task mean, so nothing to pair with comet's
        "unizero": {"ObjectGoal": {0: (0.1, 0.1, 0.2), 1: (0.1, 0.3, 0.3), 2: (0.5, 0.5, 0.5)},
                    "PropertyComparison": {0: (0.0, 0.2, 0.2), 1: (0.1, 0.1, 0.1)}},
        "random": {"ObjectGoal": {0: (0.2, 0.2, 0.2)}, "PropertyComparison": {0: (0.3,) * 3}},
    }
    for algo, tasks in finals.items():
        for task, seeds in tasks.items():
            for seed, values in seeds.items():
                make_run(root, algo, task, seed, list(zip((25, 50, 100), values, strict=True)),
                         100)
    out = tmp_path / "report"
    assert main(["report", str(root), "--out", str(out), "--quiet", "--versus", "comet"]) == 0
    md = (out / "scores.md").read_text()
    # tau 0.25: comet's two-task means on seeds 0, 1 are 0.15 and 0.15, unizero's 0.05
    # and 0.10: differences 0.10 and 0.05, mean 0.075, sample std 0.0354, se 0.025;
    # tau 0.5 the same; tau 1: 0.55 - 0.20 and 0.45 - 0.20, so 0.30 ± 0.05; random has
    # seed 0 alone, so no ±
    assert ("| unizero | +0.075 ± 0.025 (seeds 0, 1) | +0.075 ± 0.025 (seeds 0, 1) "
            "| +0.300 ± 0.050 (seeds 0, 1) |") in md
    assert "| random | -0.100 (seed 0) | +0.000 (seed 0) | +0.300 (seed 0) |" in md
    assert "## comet minus each algorithm, mean over all tasks" in md
    assert "| comet | " not in md.split("minus each algorithm")[1]  # not against itself
    assert "comet minus each algorithm" in (out / "report.html").read_text()
    assert _difference_text(Difference(0.3 - 0.2 - 0.1, None, (0,))) == "+0.000 (seed 0)"
    plain = tmp_path / "plain"
    assert main(["report", str(root), "--out", str(plain), "--quiet"]) == 0
    assert "minus each algorithm" not in (plain / "scores.md").read_text()
    assert main(["report", str(root), "--out", str(plain), "--versus", "cmet"]) == 2
    assert "--versus 'cmet' is none of the reported algorithms" in capsys.readouterr().err


def test_report_refuses_what_holds_no_runs(tmp_path, capsys):
    from comet.cli import main

    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no run directories" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "nope"), "--out", str(tmp_path / "r")]) == 2


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def chromium():
    """Debian's chromium (the Makefile's test set-up installs it); CI must have it."""
    import os
    import shutil

    path = shutil.which("chromium")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: `make test` installs it (apt-get)")
        pytest.skip("chromium is not installed (make test installs it)")
    return path


def loaded_images(page, tmp_path) -> tuple[int, int]:
    """(images, broken ones) of a page after load in headless Chromium: a copy of the
    page with a script that counts them into the body's attributes."""
    import subprocess

    probe = tmp_path / "probe.html"
    probe.write_text(page.read_text().replace(
        "</body>", "<script>addEventListener('load', () => {const i = [...document.images];"
        "document.body.dataset.images = i.length; document.body.dataset.broken = "
        "i.filter(x => !x.complete || x.naturalWidth === 0).length;});</script></body>"))
    dom = subprocess.run([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'u1'}",
                          "--dump-dom", probe.as_uri()], capture_output=True, text=True,
                         timeout=120).stdout
    found = re.search(r'data-images="(\d+)" data-broken="(\d+)"', dom)
    assert found, dom[:300]
    return int(found[1]), int(found[2])


def test_the_html_report_renders_in_headless_chromium(tmp_path):
    """Every figure decodes in a real browser (no broken image) and the page is not
    blank; a script added to a copy of the page counts the images after load."""
    import subprocess

    from PIL import Image

    from comet.cli import main

    browser = chromium()
    root = tmp_path / "runs"
    make_run(root, "comet", "ObjectGoal", 0, [(25, 0.2), (50, 0.4), (75, 0.6), (100, 0.8)], 100)
    make_run(root, "unizero", "ObjectGoal", 0, [(50, 0.3), (100, 0.5)], 100)
    assert main(["report", str(root), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert loaded_images(tmp_path / "r" / "report.html", tmp_path) == (2, 0)
    shot = tmp_path / "shot.png"
    subprocess.run([browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'u2'}",
                    f"--screenshot={shot}", "--window-size=1000,1400",
                    (tmp_path / "r" / "report.html").as_uri()], capture_output=True,
                   timeout=120, check=True)
    pixels = np.asarray(Image.open(shot).convert("L"), float)
    assert pixels.std() > 10 and (pixels < 128).mean() > 0.005  # text and figures drawn
