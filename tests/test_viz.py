"""comet viz on tiny trained runs: every picture is written, and the imagined rollout
comes from the world model (other weights, other pictures; the real frames stay)."""

import re

import numpy as np
import pytest
import torch
from test_report import loaded_images
from test_train import tiny, tiny_extractor

from comet.errors import CometError
from comet.report.viz import play, rollouts, write_viz
from comet.train.checkpoint import load_weights
from comet.train.run import Trainer, train


@pytest.mark.parametrize("slots", ["oracle", "extractor"])
def test_viz_draws_every_picture_and_its_rollouts_come_from_the_model(tmp_path, slots):
    more = [] if slots == "oracle" else [f"slots.extractor={tiny_extractor(tmp_path)}"]
    # residual next slots: a model this short-trained then imagines near the real slots,
    # where a plain one predicts about 0 (a blank oracle frame)
    config = tiny("model.residual_slots=true", *more)
    run = tmp_path / "run"
    train(config, run, progress=False)
    page = write_viz(run, tmp_path / "viz", episodes=1, horizon=3, progress=False)
    for name in ("ep0_slot_maps", "ep0_alphas", "ep0_rollouts"):
        assert (tmp_path / "viz" / f"{name}.png").stat().st_size > 1000
    assert len(re.findall(r"src='data:image/png;base64,", page.read_text())) == 3
    if slots == "oracle":  # the page in a real browser: every picture loads
        assert loaded_images(page, tmp_path) == (3, 0)

    t = Trainer(config, fit_slots=False)
    t.load_state_dict(load_weights(run, "cpu")[0])
    episode = play(t, 1)[0]
    assert len(episode.steps) >= 5 and episode.steps[0].alpha_policy.shape == (6 if slots ==
                                                                              "oracle" else 3,)
    starts, real, imagined = rollouts(t, episode, 3)
    assert starts and real[0].shape == imagined[0].shape == (3, 64, 64, 3)
    assert all(x.std() > 5 for x in imagined)  # something is drawn
    assert all(np.array_equal(a.frame, b) for a, b in zip(episode.steps[1:4], real[0],
                                                          strict=True))
    torch.manual_seed(1)
    with torch.no_grad():  # other dynamics: other imagined frames, the same real ones
        for p in t.net.world_model.next_slot_head.parameters():
            p.add_(0.5 * torch.randn_like(p))
    _, real2, imagined2 = rollouts(t, episode, 3)
    assert all(np.array_equal(a, b) for a, b in zip(real, real2, strict=True))
    assert any(not np.array_equal(a, b) for a, b in zip(imagined, imagined2, strict=True))
    t.close()


def test_viz_refuses_runs_without_object_slots(tmp_path):
    run = tmp_path / "uz"
    train(tiny("algo=unizero", "run.total_env_steps=30", "eval.every=30"), run, progress=False)
    with pytest.raises(CometError, match="a unizero run has none"):
        write_viz(run, tmp_path / "viz", progress=False)
    with pytest.raises(CometError, match="not a training run"):
        write_viz(tmp_path, tmp_path / "viz", progress=False)
