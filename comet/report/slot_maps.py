"""Slot-wise attention maps beside the frame (the paper's figure of slot attention)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def slot_map_grid(frames: np.ndarray, masks: np.ndarray, path: str | Path,
                  titles: list[str] | None = None,
                  labels: list[list[str]] | None = None) -> Path:
    """frames (T, H, W, 3) uint8, masks (T, K, h, w) in [0, 1] -> a PNG with one row per
    frame: the frame, then each slot's mask over the frame, with ``labels[t][k]``
    printed over it (comet viz: the slot's causality scores)."""
    from comet.report.figures import pyplot

    plt = pyplot()

    t, k = masks.shape[:2]
    h, w = frames.shape[1:3]
    fig, axes = plt.subplots(t, k + 1, figsize=(1.6 * (k + 1), 1.6 * t), squeeze=False)
    for row in range(t):
        axes[row, 0].imshow(frames[row])
        if titles:
            axes[row, 0].set_title(titles[row], fontsize=7)
        for slot in range(k):
            m = masks[row, slot]
            m = np.kron(m, np.ones((h // m.shape[0], w // m.shape[1])))  # nearest upsampling
            shown = (frames[row] * (0.15 + 0.85 * m[..., None])).astype(np.uint8)
            axes[row, slot + 1].imshow(shown)
            if row == 0:
                axes[row, slot + 1].set_title(f"slot {slot}", fontsize=7)
            if labels is not None and labels[row][slot]:
                axes[row, slot + 1].text(1, 1, labels[row][slot], color="white", fontsize=6,
                                         va="top", transform=axes[row, slot + 1].transData)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
