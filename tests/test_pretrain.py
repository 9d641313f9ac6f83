"""Pretraining runs: logs, checkpoints, exact resume, the CLI and the slot picture."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from comet.cli import main
from comet.data.frames import collect
from comet.errors import CometError
from comet.slots import load_extractor
from comet.slots.pretrain import PretrainOptions, learning_rate_factor, pretrain

OVERRIDES = ["num_slots=4", "slot_dim=16", "image_size=64", "backbone=patches:8",
             "decoder_hidden=[32]", "batch_size=8", "warmup_steps=2"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "objs.h5"
    collect("RandomObjs", 200, path, seed=0, progress=False)
    return path


def options(data, out, steps, **kw):
    return PretrainOptions(data=str(data), out=str(out), steps=steps, log_every=2, eval_every=4,
                           checkpoint_every=4, eval_frames=16, **kw)


def test_run_writes_logs_checkpoints_and_fg_ari(data, tmp_path):
    metrics = pretrain("dinosaur", options(data, tmp_path / "run", 8), overrides=OVERRIDES,
                       progress=False)
    assert 0.0 <= metrics["val/fg_ari"] <= 1.0 and metrics["val/loss"] > 0
    run = tmp_path / "run"
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert any("train/loss" in x for x in lines) and any("val/fg_ari" in x for x in lines)
    assert any((run / "tb").iterdir())
    assert json.loads((run / "latest.json").read_text())["step"] == 8
    assert len(list((run / "checkpoints").glob("*.safetensors"))) == 2  # keep_checkpoints
    assert (run / "extractor.safetensors").is_file()
    scores = {x["step"]: x["val/fg_ari"] for x in lines if "val/fg_ari" in x}
    best = json.loads((run / "best.json").read_text())
    assert best["val/fg_ari"] == max(scores.values()) and scores[best["step"]] == best["val/fg_ari"]
    kept = load_extractor(run / "best.safetensors")
    newest = load_extractor(run)
    same = all(torch.equal(a, b) for a, b in zip(kept.state_dict().values(),
                                                  newest.state_dict().values(), strict=True))
    assert same == (best["step"] == 8)
    with pytest.raises(CometError, match="not empty"):
        pretrain("dinosaur", options(data, run, 8), overrides=OVERRIDES, progress=False)
    with pytest.raises(CometError, match="trains 'dinosaur'"):
        pretrain("slate", options(data, run, 8), resume=True, progress=False)


def test_validation_scores_the_decoder_masks_and_the_attention_apart(data):
    """val/fg_ari is the decoder's masks (it picks best.safetensors), val/fg_ari_attention
    the Slot Attention maps, each against the same held-out rows scored directly."""
    from comet.slots import build_extractor
    from comet.slots.metrics import fg_ari
    from comet.slots.pretrain import FrameData, evaluate

    torch.manual_seed(0)
    # learned initial slots: no draw of the prior, so the direct scores see the same slots
    extractor = build_extractor("dinosaur", overrides=[*OVERRIDES, "init=learned",
                                                       "pixel_masks=true"])
    frame_data = FrameData(str(data), 0.1)
    opts = options(data, "unused", 1)
    metrics = evaluate(extractor, frame_data, opts, 0)
    rows = frame_data.val_rows(opts.eval_frames)
    labels = frame_data.masks[rows]
    with torch.no_grad():
        kinds = extractor.eval().segmentations(frame_data.frames[rows])
    assert metrics["val/fg_ari"] == pytest.approx(fg_ari(labels, kinds["decoder"]))
    assert metrics["val/fg_ari_attention"] == pytest.approx(fg_ari(labels, kinds["attention"]))
    assert metrics["val/fg_ari"] != pytest.approx(metrics["val/fg_ari_attention"])


def test_resume_continues_exactly(data, tmp_path):
    torch.manual_seed(0)
    pretrain("dinosaur", options(data, tmp_path / "straight", 12), overrides=OVERRIDES,
             progress=False)
    pretrain("dinosaur", options(data, tmp_path / "split", 8), overrides=OVERRIDES,
             progress=False)
    pretrain("dinosaur", options(data, tmp_path / "split", 12), resume=True, progress=False)
    a = load_file(str(tmp_path / "straight" / "extractor.safetensors"))
    b = load_file(str(tmp_path / "split" / "extractor.safetensors"))
    assert a.keys() == b.keys()
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


def test_a_median_background_is_fitted_on_the_training_frames_once(tmp_path):
    from comet.data.frames import read_frames

    data = tmp_path / "goal.h5"  # RandomObjs' black background has a zero median
    collect("ObjectGoal", 60, data, seed=0, progress=False)
    run = tmp_path / "run"
    pretrain("dinosaur", options(data, run, 4), overrides=OVERRIDES + ["background=median"],
             progress=False)
    frames = torch.from_numpy(read_frames(data)["frames"][:57])  # the training rows
    reference = np.median(frames.double().numpy() / 255, axis=0).transpose(2, 0, 1)
    fitted = load_extractor(run).backbone.background
    assert np.allclose(fitted.numpy(), reference, atol=1e-6)
    assert fitted.abs().sum() > 0
    pretrain("dinosaur", options(data, run, 8), resume=True, progress=False)
    assert torch.equal(load_extractor(run).backbone.background, fitted)  # not trained


def test_bf16_autocast_trains_float32_weights_close_to_fp32(data, tmp_path):
    runs = {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        metrics = pretrain("dinosaur", options(data, tmp_path / precision, 12,
                                               precision=precision),
                           overrides=OVERRIDES, progress=False)
        runs[precision] = (metrics, load_file(str(tmp_path / precision / "extractor.safetensors")))
    (m32, w32), (m16, w16) = runs["fp32"], runs["bf16"]
    assert all(v.dtype == torch.float32 for v in w16.values())
    assert any(not torch.equal(w32[k], w16[k]) for k in w32)  # autocast was on
    assert m16["val/loss"] == pytest.approx(m32["val/loss"], rel=0.1)
    with pytest.raises(ValueError, match="precision"):
        options(data, tmp_path / "x", 4, precision="fp16")


def test_learning_rate_schedule():
    assert learning_rate_factor(0, 10, 100) == pytest.approx(0.1)
    assert learning_rate_factor(9, 10, 100) == pytest.approx(1.0)
    assert learning_rate_factor(110, 10, 100) == pytest.approx(0.5)


def test_cli_pretrain_and_slots_show(data, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["pretrain", "--extractor", "dinosaur", "--data", str(data), "--out", str(out),
                 "--steps", "4", "--quiet", *OVERRIDES]) == 0
    assert "saved to" in capsys.readouterr().out
    png = tmp_path / "slots.png"
    assert main(["slots", "show", "--checkpoint", str(out), "--task", "ObjectGoal",
                 "--out", str(png), "--frames", "3"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["pretrain", "--extractor", "dinosaur", "--data", str(data), "--out",
                 str(tmp_path / "bad"), "--quiet", "slot_dim=-3"]) == 2
    assert main(["pretrain", "--extractor", "dinosaur", "--data", str(data), "--out",
                 str(tmp_path / "bad2"), "--quiet", "no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err


def test_a_resume_rewinds_the_metrics_and_pruning_keeps_whole_checkpoints(data, tmp_path):
    run = tmp_path / "run"
    pretrain("dinosaur", options(data, run, 8), overrides=OVERRIDES, progress=False)
    with open(run / "metrics.jsonl", "a") as f:  # logged past the checkpoint, then killed
        f.write(json.dumps({"step": 11, "train/loss": 9.0}) + "\n")
    ckpt = run / "checkpoints"
    # weights whose state a kill never wrote: an orphan, newer than the last whole one
    (ckpt / "step-00000010.safetensors").write_bytes((ckpt / "step-00000008.safetensors")
                                                     .read_bytes())
    pretrain("dinosaur", options(data, run, 16), resume=True, progress=False)
    steps = [json.loads(x)["step"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps) and 11 not in steps
    names = sorted(p.name for p in ckpt.iterdir())
    assert names == ["step-00000012.pt", "step-00000012.safetensors", "step-00000016.pt",
                     "step-00000016.safetensors"]  # the orphan is gone, two whole ones kept


def test_a_hostile_pretraining_state_is_refused_without_running_it(data, tmp_path):
    import pickle

    run = tmp_path / "run"
    pretrain("dinosaur", options(data, run, 4), overrides=OVERRIDES, progress=False)
    marker = tmp_path / "ran"

    class Hostile:
        def __reduce__(self):
            import os
            return (os.system, (f"touch {marker}",))

    state = run / "checkpoints" / json.loads((run / "latest.json").read_text())["state"]
    state.write_bytes(pickle.dumps({"optimizer": Hostile()}))
    with pytest.raises(CometError, match="damaged: .*could run code"):
        pretrain("dinosaur", options(data, run, 8), resume=True, progress=False)
    assert not marker.exists()


def test_the_checkpoint_interval_from_the_command_line(data, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["pretrain", "--extractor", "dinosaur", "--data", str(data), "--out", str(run),
                 "--steps", "6", "--checkpoint-every", "3", "--quiet", *OVERRIDES]) == 0
    assert sorted(p.name for p in (run / "checkpoints").glob("*.pt")) == [
        "step-00000003.pt", "step-00000006.pt"]
