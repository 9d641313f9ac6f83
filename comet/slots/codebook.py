"""A frozen k-means codebook of slot vectors: each slot's nearest centroid as a one-hot
code. A pretrained extractor puts an object's colour and shape in a 64-dim vector that a
small world model must learn to decode from a sparse reward; the code turns "which kind
of object is this" into one feature, as oracle slots have it (benchmarks/RESULTS.md)."""

from __future__ import annotations

import torch


def kmeans(x: torch.Tensor, k: int, iterations: int = 50, seed: int = 0) -> torch.Tensor:
    """Centroids (k, D) of points x (N, D): k-means++ seeding, then Lloyd's iterations.
    Emptied clusters are re-seeded at the points farthest from their centroids."""
    if x.dim() != 2:
        raise ValueError(f"kmeans takes points (N, D), got shape {tuple(x.shape)}")
    if not 1 <= k <= len(x):
        raise ValueError(f"k must be in [1, {len(x)}] for {len(x)} points, got {k}")
    x = x.double()
    gen = torch.Generator().manual_seed(seed)
    centroids = x[torch.randint(len(x), (1,), generator=gen)]
    for _ in range(k - 1):
        d2 = torch.cdist(x, centroids).min(1).values.pow(2)
        if d2.sum() == 0:  # fewer distinct points than k: duplicates are harmless
            d2 = torch.ones_like(d2)
        centroids = torch.cat([centroids, x[torch.multinomial(d2, 1, generator=gen)]])
    for _ in range(iterations):
        dist = torch.cdist(x, centroids)
        assign = dist.argmin(1)
        new = torch.zeros_like(centroids).index_add_(0, assign, x)
        counts = torch.bincount(assign, minlength=k)
        empty = torch.nonzero(counts == 0).flatten()
        if len(empty):  # each at another of the points farthest from their centroids
            far = dist.min(1).values.argsort(descending=True)[:len(empty)]
            new[empty], counts[empty] = x[far], 1
        new = new / counts[:, None]
        if torch.equal(new, centroids):
            break
        centroids = new
    return centroids.float()


def one_hot_codes(x: torch.Tensor, centroids: torch.Tensor) -> torch.Tensor:
    """(..., D) vectors -> (..., k) one-hot of the nearest centroid."""
    if x.shape[-1] != centroids.shape[-1]:
        raise ValueError(f"vectors of {x.shape[-1]} dims for a codebook of "
                         f"{centroids.shape[-1]}")
    flat = x.reshape(-1, x.shape[-1]).to(centroids)
    nearest = torch.cdist(flat, centroids).argmin(1)
    codes = torch.nn.functional.one_hot(nearest, len(centroids)).to(x.dtype)
    return codes.reshape(*x.shape[:-1], len(centroids))
