"""What each slot's mask says about its object, read off the frame: the mean colour under
the mask, the mask's size and its shape as scale-normalised central moments.

A pretrained extractor's slot vector holds colour and shape (a probe with labels reads
target-or-not from it at 0.99), but a world model learning from a sparse reward did not
decode them fast enough from 64 dense dims (docs/decisions.md#appearance). These few features
are the same segmentation's content in the form a small model reads at once: colour as
RGB, shape as moments, no labels involved.

Masks are taken hard (each pixel to its largest slot): a soft mask's faint tails over
other objects would dominate the moments. Each pixel counts by its saliency, its
distance from the frame's median colour (the background where it covers most of the
frame): which slot wins a plain background pixel is arbitrary (FG-ARI ignores them), and
an object slot's share of them would otherwise wash out its colour and its moments.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

COLOUR_DIMS = 3
# (p, q) of the central moments mu_pq / (mu_20 + mu_02)^((p + q) / 2): invariant to the
# object's size and to the saliency of its colour; the fourth order tells a square (mass
# in its corners) from a four-pointed star (mass along its axes), the third a triangle
MOMENTS = ((2, 0), (1, 1), (3, 0), (0, 3), (2, 1), (1, 2), (2, 2), (4, 0), (0, 4))
ORDER = max(max(m) for m in MOMENTS)
GEOMETRY_DIMS = 2 + len(MOMENTS)  # log salient mass, log spread, then the moments
APPEARANCE_DIMS = COLOUR_DIMS + GEOMETRY_DIMS
MIN_MASS = 0.5  # pixels: a slot that owns less is treated as owning this much


def slot_appearance(images: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """images (B, 3, S, S) in [0, 1] and soft masks (B, K, S, S) -> (B, K, 14):
    [mean RGB, log(salient mass / S^2), log(mu_20 + mu_02), the MOMENTS] of each slot's
    hard mask with its pixels weighted by saliency, coordinates in image widths (x
    right, y down). A slot that owns no salient pixel gets zero colour and moments."""
    if images.dim() != 4 or masks.dim() != 4 or images.shape[1] != 3 \
            or images.shape[-2:] != masks.shape[-2:] or len(images) != len(masks):
        raise ValueError(f"images (B, 3, S, S) and masks (B, K, S, S) must agree, got "
                         f"{tuple(images.shape)} and {tuple(masks.shape)}")
    b, k, h, w = masks.shape
    background = images.flatten(2).median(-1).values[..., None, None]  # (B, 3, 1, 1)
    saliency = (images - background).norm(dim=1)  # (B, H, W)
    # max(1).indices, not argmax(1): the same first maximum, 7x faster across the slot dim
    weights = F.one_hot(masks.max(1).indices, k).permute(0, 3, 1, 2).to(images.dtype)
    weights = weights * saliency[:, None]
    mass = weights.sum((-2, -1))  # (B, K) salient pixels
    safe = mass.clamp_min(1e-6)
    colour = torch.einsum("bkhw,bchw->bkc", weights, images) / safe[..., None]
    ys = (torch.arange(h, dtype=images.dtype, device=images.device) + 0.5) / w
    xs = (torch.arange(w, dtype=images.dtype, device=images.device) + 0.5) / w
    dx = xs - ((weights.sum(-2) * xs).sum(-1) / safe)[..., None]  # (B, K, W)
    dy = ys - ((weights.sum(-1) * ys).sum(-1) / safe)[..., None]  # (B, K, H)

    # every sum over pixels of weight * dy^q * dx^p (p, q <= ORDER) in two batched
    # matrix products, rather than an einsum per moment
    powers = torch.arange(ORDER + 1, device=images.device)
    sums = (dy[..., None] ** powers).transpose(-1, -2) @ weights @ (dx[..., None] ** powers)

    def mu(p, q):
        return sums[..., q, p] / safe

    spread = (mu(2, 0) + mu(0, 2)).clamp_min((MIN_MASS / w) ** 2 / 6)
    moments = [mu(p, q) / spread ** ((p + q) / 2) for p, q in MOMENTS]
    log_mass = (mass.clamp_min(MIN_MASS) / (h * w)).log()
    return torch.cat([colour, torch.stack([log_mass, spread.log()] + moments, -1)], -1)


def weighted_quantile(x: torch.Tensor, weights: torch.Tensor, q: float) -> torch.Tensor:
    """Per column of x (N, F): the smallest value with at least a fraction q of the
    weight (N,) at or below it."""
    values, order = x.sort(0)
    cumulative = weights[order].cumsum(0)
    first = (cumulative < q * weights.sum()).sum(0, keepdim=True).clamp_max(len(x) - 1)
    return values.gather(0, first)[0]


def fit_geometry_scale(features: torch.Tensor) -> torch.Tensor:
    """(2, GEOMETRY_DIMS): the centre and spread of each geometry feature over slots
    (N, APPEARANCE_DIMS), each slot weighted by its salient mass (slots that own next to
    nothing, most background slots, have exact zeros for moments). The centre is the
    weighted median; the spread the weighted mean absolute deviation from it, each
    deviation capped at its 95th percentile (the scattered masks of background slots
    have extreme moments). Not the median deviation: a third moment is zero for most
    objects (the symmetric ones), and their pixel noise would become large z-scores."""
    if features.dim() != 2 or features.shape[-1] != APPEARANCE_DIMS:
        raise ValueError(f"features must be (N, {APPEARANCE_DIMS}), got {tuple(features.shape)}")
    geometry = features[:, COLOUR_DIMS:].double()
    weights = geometry[:, 0].exp()  # the salient mass
    median = weighted_quantile(geometry, weights, 0.5)
    deviation = (geometry - median).abs()
    deviation = deviation.minimum(weighted_quantile(deviation, weights, 0.95))
    spread = (weights[:, None] * deviation).sum(0) / weights.sum()
    return torch.stack([median, spread.clamp_min(1e-6)]).float()


def standardise(features: torch.Tensor, geometry_scale: torch.Tensor, clip: float = 3.0
                ) -> torch.Tensor:
    """Colour as it is (in [0, 1]); each geometry feature's robust z-score, clipped to
    +-clip and divided by it, so every feature lies in [-1, 1], on the scale of the slot
    positions (a feature much larger than the position swamped it;
    docs/decisions.md#vector_scale)."""
    median, spread = geometry_scale.to(features)
    z = ((features[..., COLOUR_DIMS:] - median) / spread).clamp(-clip, clip) / clip
    return torch.cat([features[..., :COLOUR_DIMS], z], -1)
