"""The renderer against a direct reference: supersampled winding-number rasterisation."""

import numpy as np
import pytest

from comet.envs import sprites
from comet.envs.sprites import SHAPE_PATHS, SHAPES, SUPERSAMPLE


def shoelace(v):
    x, y = v[:, 0], v[:, 1]
    return 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def winding_inside(points, vertices):
    """Winding number != 0 (a different rule from the renderer's even-odd test)."""
    wn = np.zeros(len(points), dtype=int)
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        cross = (b[0] - a[0]) * (points[:, 1] - a[1]) - (points[:, 0] - a[0]) * (b[1] - a[1])
        up = (a[1] <= points[:, 1]) & (b[1] > points[:, 1]) & (cross > 0)
        down = (a[1] > points[:, 1]) & (b[1] <= points[:, 1]) & (cross < 0)
        wn += up.astype(int) - down.astype(int)
    return wn != 0


def reference_coverage(shape, scale, x, y, size):
    """Coverage of each pixel: the fraction of its SUPERSAMPLE^2 sample points inside,
    with the centre snapped to the canvas grid as the renderer does, in float64."""
    canvas = size * SUPERSAMPLE
    cx, cy = round(x * canvas) / canvas, 1 - round((1 - y) * canvas) / canvas
    vertices = SHAPE_PATHS[shape] * scale + (cx, cy)
    s = (np.arange(canvas) + 0.5) / canvas
    px, py = np.meshgrid(s, 1 - s)  # image row 0 is y = 1
    inside = winding_inside(np.stack([px.ravel(), py.ravel()], 1), vertices)
    inside = inside.reshape(canvas, canvas).astype(np.float64)
    return inside.reshape(size, SUPERSAMPLE, size, SUPERSAMPLE).mean(axis=(1, 3))


@pytest.mark.parametrize("shape", SHAPES)
def test_shapes_have_unit_area(shape):
    assert shoelace(SHAPE_PATHS[shape]) == pytest.approx(1.0)


def test_shape_orientation():
    # square is axis aligned, the triangle's apex points up, star_4 points along the axes
    sq = SHAPE_PATHS["square"]
    assert np.allclose(np.abs(sq[:, 0]), np.abs(sq[:, 1]))
    tri = SHAPE_PATHS["triangle"]
    assert np.argmax(tri[:, 1]) == 0 and np.isclose(tri[0, 0], 0)
    star = SHAPE_PATHS["star_4"]
    tips = star[1::2]
    assert np.allclose(np.sort(np.abs(tips).max(axis=1)), np.abs(tips).max())
    assert np.allclose(np.linalg.norm(tips, axis=1), 2 * np.linalg.norm(star[0]))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("scale,x,y", [(0.15, 0.5, 0.5), (0.22, 0.3137, 0.7021),
                                       (0.15, 0.9, 0.05)])
def test_coverage_matches_reference(shape, scale, x, y):
    size = 32
    ours = sprites.coverage_map(shape, scale, x, y, size)
    ref = reference_coverage(shape, scale, x, y, size)
    assert np.abs(ours - ref).max() < 1e-6
    if 0.2 < x < 0.8:  # fully inside the frame: coverage integrates to the area
        assert ours.sum() / size**2 == pytest.approx(scale**2, rel=0.03)


def test_render_size_scales_geometry():
    a = sprites.coverage_map("circle", 0.15, 0.5, 0.5, 64).sum() / 64**2
    b = sprites.coverage_map("circle", 0.15, 0.5, 0.5, 128).sum() / 128**2
    assert a == pytest.approx(b, rel=0.01)


def test_draw_blends_colour_and_is_antialiased():
    img = np.zeros((64, 64, 3), np.float32)
    sprites.draw(img, sprites.COLOURS.index("green"), "circle", 0.15, 0.5, 0.5)
    cov = sprites.coverage_map("circle", 0.15, 0.5, 0.5, 64)
    assert np.allclose(img, cov[..., None] * sprites.RGB[1])
    edge = (cov > 0) & (cov < 1)
    assert edge.sum() > 10  # partial coverage along the outline


def test_segmentation_masks_follow_painters_order():
    # two overlapping squares: the later one owns the overlap
    a, b = ("square", 0.15, 0.45, 0.5), ("square", 0.15, 0.5, 0.5)
    m = sprites.segmentation_masks([a, b], 64)
    assert m.shape == (3, 64, 64) and m.dtype == bool
    assert (m.sum(axis=0) == 1).all()
    cb = sprites.coverage_map(*b, 64)
    assert m[2][cb == 1].all()
    ca = sprites.coverage_map(*a, 64)
    assert m[1][(ca == 1) & (cb == 0)].all()
    assert m[0][(ca == 0) & (cb == 0)].all()


def test_segmentation_labels_match_naive_argmax(rng):
    for _ in range(20):
        scene = [(SHAPES[rng.integers(4)], float(rng.choice([0.15, 0.22])),
                  *rng.uniform(0.1, 0.9, size=2)) for _ in range(6)]
        visible = np.zeros((7, 48, 48))
        remaining = np.ones((48, 48))
        for i in range(5, -1, -1):  # front to back
            cov = reference_coverage(*scene[i], 48)
            visible[i + 1] = cov * remaining
            remaining = remaining * (1 - cov)
        visible[0] = remaining
        labels = sprites.segmentation_labels(scene, 48)
        chosen = np.take_along_axis(visible, labels[None].astype(int), 0)[0]
        # the chosen label is (one of) the most visible, ties resolved like argmax
        assert np.allclose(chosen, visible.max(axis=0), atol=1e-6)
        agree = labels == visible.argmax(axis=0)
        assert agree.mean() > 0.995
