"""Foreground adjusted Rand index (FG-ARI) of predicted slot masks against true
segmentations, over the pixels that are not background."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _pairs(x: torch.Tensor) -> torch.Tensor:
    return x * (x - 1) / 2


def adjusted_rand_index(true: torch.Tensor, pred: torch.Tensor) -> float:
    """ARI of two labelings of the same points (1-D integer tensors). Returns 1 when both
    put every point in one cluster (the index is undefined there)."""
    n = true.numel()
    if n < 2:
        return 1.0
    _, t = torch.unique(true, return_inverse=True)
    _, p = torch.unique(pred, return_inverse=True)
    table = torch.zeros(int(t.max()) + 1, int(p.max()) + 1, dtype=torch.float64)
    table.index_put_((t, p), torch.ones(n, dtype=torch.float64), accumulate=True)
    index = _pairs(table).sum()
    a, b = _pairs(table.sum(1)).sum(), _pairs(table.sum(0)).sum()
    expected = a * b / _pairs(torch.tensor(float(n)))
    maximum = (a + b) / 2
    if maximum == expected:
        return 1.0
    return float((index - expected) / (maximum - expected))


def fg_ari(true_labels: torch.Tensor, masks: torch.Tensor) -> float:
    """Mean FG-ARI over a batch. true_labels (B, H, W), 0 = background; masks (B, K, h, w)
    soft or hard slot masks, resized to (H, W) and turned into labels by argmax."""
    if masks.shape[-2:] != true_labels.shape[-2:]:
        masks = F.interpolate(masks.float(), size=true_labels.shape[-2:], mode="bilinear",
                              align_corners=False)
    pred = masks.argmax(dim=1)
    scores = []
    for t, p in zip(true_labels, pred, strict=True):
        fg = t != 0
        if fg.sum() >= 2:
            scores.append(adjusted_rand_index(t[fg], p[fg]))
    return sum(scores) / len(scores) if scores else float("nan")
