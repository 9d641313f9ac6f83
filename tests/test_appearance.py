"""Slot appearance features (comet/slots/appearance.py): against a naive float64 loop, on
the 2D tasks' true masks (each shape its own signature), and their robust scales."""

import numpy as np
import pytest
import torch

from comet.envs import make_env
from comet.envs.sprites import COLOURS, SHAPES
from comet.slots.appearance import (
    APPEARANCE_DIMS,
    COLOUR_DIMS,
    MOMENTS,
    fit_geometry_scale,
    slot_appearance,
    standardise,
    weighted_quantile,
)


def naive_appearance(image: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """One image (3, S, S) and soft masks (K, S, S), pixel by pixel in float64."""
    k, s, _ = masks.shape
    background = np.median(image.reshape(3, -1), axis=1)
    out = np.zeros((k, APPEARANCE_DIMS))
    owner = masks.argmax(0)
    for slot in range(k):
        pixels = [(i, j, np.linalg.norm(image[:, i, j] - background))
                  for i in range(s) for j in range(s) if owner[i, j] == slot]
        mass = sum(w for _, _, w in pixels)
        if mass > 0:
            out[slot, :3] = sum(w * image[:, i, j] for i, j, w in pixels) / mass
            cx = sum(w * (j + 0.5) / s for i, j, w in pixels) / mass
            cy = sum(w * (i + 0.5) / s for i, j, w in pixels) / mass

            def mu(p, q, cx=cx, cy=cy, pixels=pixels, mass=mass):
                return sum(w * ((j + 0.5) / s - cx) ** p * ((i + 0.5) / s - cy) ** q
                           for i, j, w in pixels) / mass
        else:
            def mu(p, q):
                return 0.0
        spread = max(mu(2, 0) + mu(0, 2), (0.5 / s) ** 2 / 6)
        out[slot, 3] = np.log(max(mass, 0.5) / s ** 2)
        out[slot, 4] = np.log(spread)
        out[slot, 5:] = [mu(p, q) / spread ** ((p + q) / 2) for p, q in MOMENTS]
    return out


def test_appearance_matches_a_naive_loop(rng):
    images = torch.from_numpy(rng.random((2, 3, 12, 12)))
    images[:, :, :6] = 0.2  # a background colour over half of each frame
    masks = torch.from_numpy(rng.random((2, 4, 12, 12)))
    masks[1, 3] = -1.0  # a slot that owns no pixel
    got = slot_appearance(images, masks).numpy()
    for b in range(2):
        assert np.allclose(got[b], naive_appearance(images[b].numpy(), masks[b].numpy()),
                           atol=1e-10)
    assert np.allclose(got[1, 3, :3], 0) and np.allclose(got[1, 3, 5:], 0)
    with pytest.raises(ValueError, match="must agree"):
        slot_appearance(images, masks[..., :8])


def test_each_shape_and_colour_has_its_signature_on_true_masks():
    """On Object Goal's own masks: colour is the sprite's RGB; a triangle's third moment,
    and the fourth moments of squares and four-pointed stars, tell them apart."""
    env = make_env("ObjectGoal", masks=True)
    rows = {}
    for seed in range(40):
        obs, info = env.reset(seed=seed)
        image = torch.from_numpy(obs).permute(2, 0, 1)[None].double() / 255
        masks = torch.from_numpy(info["masks"]).double()[None]  # background first
        features = slot_appearance(image, masks)[0, 1:]
        for (colour, shape), f in zip(info["objects"][:, :2].astype(int), features,
                                      strict=True):
            rows.setdefault((COLOURS[colour], SHAPES[shape]), []).append(f.numpy())
    env.close()
    means = {key: np.mean(v, 0) for key, v in rows.items()}
    rgb = {"blue": (0, 0, 1), "green": (0, 0.5, 0), "yellow": (1, 1, 0), "red": (1, 0, 0)}
    for (colour, _), m in means.items():
        assert np.allclose(m[:COLOUR_DIMS], rgb[colour], atol=0.05)  # blended edges
    moment = {pq: 5 + i for i, pq in enumerate(MOMENTS)}
    for colour in ("blue", "green", "yellow", "red"):
        square, star = means[colour, "square"], means[colour, "star_4"]
        triangle = means[colour, "triangle"]
        assert abs(triangle[moment[0, 3]]) > 0.1 > abs(square[moment[0, 3]])
        assert abs(star[moment[0, 3]]) < 0.02
        assert square[moment[2, 2]] > triangle[moment[2, 2]] + 0.01 > star[moment[2, 2]] + 0.02
    agent = rows["red", "circle"]  # the agent, in every scene
    assert np.std(np.array(agent)[:, 5:], 0).max() < 0.02


def test_weighted_quantile_and_geometry_scale_against_direct_computation(rng):
    x = torch.from_numpy(rng.normal(size=(50, 3)))
    w = torch.from_numpy(rng.random(50))
    for q in (0.05, 0.5, 0.95):
        got = weighted_quantile(x, w, q)
        for col in range(3):
            order = np.argsort(x[:, col].numpy())
            cum = np.cumsum(w.numpy()[order])
            assert got[col] == x[order[np.searchsorted(cum, q * cum[-1])], col]
    features = torch.from_numpy(rng.normal(size=(200, APPEARANCE_DIMS)))
    features[:, 3] = torch.from_numpy(rng.uniform(-6, -3, 200))  # log mass
    features[:10, 5:] = 1e3  # a few background slots' extreme moments
    centre, spread = fit_geometry_scale(features).double()
    g, mass = features[:, 3:], features[:, 3].exp()
    assert torch.allclose(centre, weighted_quantile(g, mass, 0.5).float().double())
    dev = (g - centre).abs()
    dev = dev.minimum(weighted_quantile(dev, mass, 0.95))
    assert torch.allclose(spread, ((mass[:, None] * dev).sum(0) / mass.sum()).float().double())
    assert spread[2:].max() < 5  # the outliers are capped, not averaged in
    z = standardise(features.float(), torch.stack([centre, spread]).float())
    assert torch.equal(z[..., :3], features[..., :3].float())  # colour as it is
    assert z[..., 3:].abs().max() <= 1 and torch.all(z[:10, 5:] == 1)
    with pytest.raises(ValueError, match="features must be"):
        fit_geometry_scale(features[:, :5])
