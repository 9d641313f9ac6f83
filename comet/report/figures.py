"""The report's figures: per-task evaluation curves (mean over seeds, +-1 std band,
smoothed; the paper's Figures 3 and 4) and the mean normalized score against
normalized steps (Figure 5). Missing data is drawn as missing: steps where only some
seeds were evaluated are hollow markers with the count in the legend, and a gap in the
score is a break in its line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comet.report.scores import Band


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def line_styles(algos: list[str]) -> dict[str, dict]:
    """A colour and line style per algorithm, distinct for up to 40 of them (matplotlib's
    ten colours, then the same colours dashed, dotted, dash-dotted), so that a report's
    figures agree on which line is which; the random policy grey and dotted."""
    colours = [f"C{i}" for i in range(10)]
    dashes = ["-", "--", ":", "-."]
    learners = [a for a in algos if a != "random"]
    styles = {algo: {"color": colours[i % 10], "linestyle": dashes[i // 10 % 4]}
              for i, algo in enumerate(learners)}
    if "random" in algos:  # the reference level (algo=random), grey under the others
        styles["random"] = {"color": "0.55", "linestyle": ":"}
    return styles


def _legend(ax) -> None:
    # beside the axes: a report's dozen algorithms would cover the curves
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def save(fig, base: Path) -> tuple[Path, Path]:
    """``base``.png and ``base``.svg."""
    base.parent.mkdir(parents=True, exist_ok=True)
    png, svg = base.with_suffix(".png"), base.with_suffix(".svg")
    fig.savefig(png, dpi=110, bbox_inches="tight")
    fig.savefig(svg, bbox_inches="tight")
    pyplot().close(fig)
    return png, svg


def curve_figure(title: str, ylabel: str, bands: dict[str, Band], notes: dict[str, str],
                 base: Path, styles: dict[str, dict] | None = None) -> tuple[Path, Path]:
    """One task: each algorithm's band; ``notes`` per algorithm (failed or short runs)
    join its legend entry; ``styles``: ``line_styles`` of the report's algorithms."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    styles = styles or line_styles(list(bands))
    for algo, band in bands.items():
        label = f"{algo} ({band.total} seed{'s' * (band.total != 1)})"
        if algo in notes:
            label += f"; {notes[algo]}"
        if not len(band.steps):
            ax.plot([], [], label=label + "; no evaluations", **styles[algo])
            continue
        (line,) = ax.plot(band.steps, band.mean, marker=".", label=label, **styles[algo])
        ax.fill_between(band.steps, band.mean - band.std, band.mean + band.std,
                        color=line.get_color(), alpha=0.2, linewidth=0)
        short = band.seeds < band.total
        if short.any():
            counts = sorted(set(band.seeds[short].tolist()))
            ax.plot(band.steps[short], band.mean[short], "o", mfc="white",
                    color=line.get_color(),
                    label=f"{algo}: only {'/'.join(map(str, counts))} of {band.total} "
                          f"seeds evaluated here")
    ax.set_title(title)
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    _legend(ax)
    return save(fig, base)


def score_figure(title: str, taus: np.ndarray,
                 scores: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]],
                 base: Path, styles: dict[str, dict] | None = None) -> tuple[Path, Path]:
    """S_hat(m; tau): ``scores`` maps an algorithm to (mean, std, seeds present) over
    ``taus`` and its seeds in all; NaN where the score is missing."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    styles = styles or line_styles(list(scores))
    for algo, (mean, std, present, total) in scores.items():
        gaps = int(np.isnan(mean).sum())
        label = algo + (f" (missing at {gaps} of {len(taus)} points)" if gaps else "")
        (line,) = ax.plot(taus, mean, marker=".", label=label, **styles[algo])
        ax.fill_between(taus, mean - std, mean + std, color=line.get_color(), alpha=0.2,
                        linewidth=0)
        short = (present < total) & ~np.isnan(mean)
        if short.any():
            ax.plot(taus[short], mean[short], "o", mfc="white", color=line.get_color(),
                    label=f"{algo}: fewer than its {total} seeds here")
    ax.set_title(title)
    ax.set_xlabel("normalized steps (tau = t / T_e)")
    ax.set_ylabel("mean normalized score")
    ax.set_xlim(0, 1.02)
    ax.grid(alpha=0.3)
    _legend(ax)
    return save(fig, base)
