"""Sprite geometry and a fast anti-aliased renderer for the 2D shape tasks.

Geometry follows the spriteworld conventions the OCRL benchmark uses: every shape's
vertex list is normalised to area 1 and multiplied by the sprite's ``scale``, so a
sprite covers ``scale**2`` of the unit-square arena. The arena's y axis points up, so
row 0 of an image is y = 1.

Rendering is "draw large, then downsample": each sprite is rasterised on a canvas
``SUPERSAMPLE`` times finer than the image and box-filtered down. Because the shapes
and scales are few, the box-filtered coverage of a sprite is precomputed once for every
sub-pixel offset of its centre (``SUPERSAMPLE**2`` tiles); drawing a frame is then a
table look-up and an alpha blend per sprite, which is what makes >2,000 steps/s
possible in pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

COLOURS = ("blue", "green", "yellow", "red")
SHAPES = ("square", "triangle", "star_4", "circle")
RGB = np.array([(0, 0, 255), (0, 128, 0), (255, 255, 0), (255, 0, 0)], dtype=np.float32)

# Canvas pixels per image pixel; 8 at 64x64 (a 512 px canvas, close to OCRL's 640).
SUPERSAMPLE = 8


def polygon(num_sides: int, theta_0: float) -> np.ndarray:
    """Regular polygon with vertices on a circle, normalised to area 1."""
    theta = 2 * np.pi / num_sides
    angles = theta_0 + theta * np.arange(num_sides)
    path = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    area = num_sides * np.sin(theta / 2) * np.cos(theta / 2)
    return path / np.sqrt(area)


def star(num_points: int, point_height: float, theta_0: float) -> np.ndarray:
    """Star whose inner vertices lie on the unit circle and whose points stick out by
    ``point_height`` (relative to that radius), normalised to area 1."""
    theta = 2 * np.pi / num_points
    inner = theta_0 + theta * np.arange(num_points)
    outer = inner + theta / 2
    radius = np.stack([np.ones(num_points), np.full(num_points, 1.0 + point_height)], axis=1)
    angles = np.stack([inner, outer], axis=1)
    path = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=-1).reshape(-1, 2)
    area = (1.0 + point_height) * num_points * np.sin(theta / 2)
    return path / np.sqrt(area)


SHAPE_PATHS = {
    "square": polygon(4, np.pi / 4),
    "triangle": polygon(3, np.pi / 2),
    "star_4": star(4, 1.0, np.pi / 4),
    "circle": polygon(30, 0.0),
}


def points_in_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd rule for many points against one simple polygon. points (P, 2), vertices (V, 2)."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = vertices[:, 0], vertices[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return ((straddles & (x < x_cross)).sum(axis=1) % 2) == 1


@dataclass(frozen=True)
class CoverageTiles:
    """Box-filtered coverage of one sprite for every sub-pixel offset of its centre.

    ``tiles[oy, ox]`` is an (n, n) float32 coverage patch whose top-left image pixel is
    ``floor((c - radius) / ss)`` on each axis, where ``c`` is the sprite centre in canvas
    pixels snapped to an integer and ``o = c mod ss``.
    """

    tiles: np.ndarray  # (ss, ss, n, n)
    radius: int  # half-width of the canvas template, in canvas pixels
    ss: int


@cache
def coverage_tiles(shape: str, scale: float, render_size: int) -> CoverageTiles:
    ss = SUPERSAMPLE
    canvas = render_size * ss
    vertices = SHAPE_PATHS[shape] * scale * canvas
    radius = int(math.ceil(np.abs(vertices).max())) + 1
    # Canvas pixel centres relative to a centre that sits on a canvas-pixel corner.
    offsets = np.arange(-radius, radius) + 0.5
    gx, gy = np.meshgrid(offsets, offsets)
    # Image rows grow downwards while the arena's y grows upwards: flip y here.
    inside = points_in_polygon(np.stack([gx.ravel(), -gy.ravel()], axis=1), vertices)
    template = inside.reshape(2 * radius, 2 * radius).astype(np.float32)
    n = (2 * radius + ss - 1) // ss + 1
    tiles = np.zeros((ss, ss, n, n), dtype=np.float32)
    for oy in range(ss):
        for ox in range(ss):
            pad_y, pad_x = (oy - radius) % ss, (ox - radius) % ss
            padded = np.zeros((n * ss, n * ss), dtype=np.float32)
            padded[pad_y : pad_y + 2 * radius, pad_x : pad_x + 2 * radius] = template
            tiles[oy, ox] = padded.reshape(n, ss, n, ss).mean(axis=(1, 3))
    tiles.setflags(write=False)
    return CoverageTiles(tiles, radius, ss)


def sprite_coverage(shape: str, scale: float, x: float, y: float, render_size: int):
    """Coverage patch of one sprite and where it lands: (patch, row0, col0)."""
    cov = coverage_tiles(shape, float(scale), render_size)
    canvas = render_size * cov.ss
    cx = int(round(x * canvas))
    cy = int(round((1.0 - y) * canvas))
    row0 = (cy - cov.radius) // cov.ss
    col0 = (cx - cov.radius) // cov.ss
    return cov.tiles[cy % cov.ss, cx % cov.ss], row0, col0


def _clip(patch: np.ndarray, row0: int, col0: int, size: int):
    """Crop a patch to the image; returns (patch, image slices) or None when fully outside."""
    n = patch.shape[0]
    r0, c0 = max(row0, 0), max(col0, 0)
    r1, c1 = min(row0 + n, size), min(col0 + n, size)
    if r0 >= r1 or c0 >= c1:
        return None
    return patch[r0 - row0 : r1 - row0, c0 - col0 : c1 - col0], (slice(r0, r1), slice(c0, c1))


def draw(image: np.ndarray, colour: int, shape: str, scale: float, x: float, y: float) -> None:
    """Alpha-blend one sprite into a float32 (H, W, 3) image in place."""
    size = image.shape[0]
    clipped = _clip(*sprite_coverage(shape, scale, x, y, size), size)
    if clipped is None:
        return
    patch, region = clipped
    view = image[region]
    view += (RGB[colour] - view) * patch[..., None]


def coverage_map(shape: str, scale: float, x: float, y: float, size: int) -> np.ndarray:
    """Full-image (H, W) coverage of one sprite."""
    out = np.zeros((size, size), dtype=np.float32)
    clipped = _clip(*sprite_coverage(shape, scale, x, y, size), size)
    if clipped is not None:
        patch, region = clipped
        out[region] = patch
    return out


def to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def segmentation_labels(sprites, size: int) -> np.ndarray:
    """(H, W) uint8 labels, 0 for background and i+1 for sprite i: each pixel goes to
    whatever is most visible there once later sprites have covered earlier ones
    (painter's order; ties go to the background, then to the lower index).

    ``sprites`` is a sequence of (shape, scale, x, y) in drawing order.
    """
    labels = np.zeros((size, size), dtype=np.uint8)
    best = np.zeros((size, size), dtype=np.float32)
    remaining = np.ones((size, size), dtype=np.float32)
    for i in range(len(sprites) - 1, -1, -1):
        clipped = _clip(*sprite_coverage(*sprites[i], size), size)
        if clipped is None:
            continue
        patch, region = clipped
        visible = patch * remaining[region]
        wins = (visible > 0) & (visible >= best[region])
        labels[region][wins] = i + 1
        best[region] = np.maximum(best[region], visible)
        remaining[region] *= 1.0 - patch
    labels[remaining >= best] = 0
    return labels


def segmentation_masks(sprites, size: int) -> np.ndarray:
    """Binary (N+1, H, W) masks, background first, from ``segmentation_labels``."""
    labels = segmentation_labels(sprites, size)
    return labels[None] == np.arange(len(sprites) + 1, dtype=np.uint8)[:, None, None]
