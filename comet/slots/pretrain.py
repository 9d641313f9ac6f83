"""Pretraining a slot extractor on a dataset from ``comet collect``.

A run directory holds everything:

    run.json                 extractor name and config, data file, options
    checkpoints/step-N.*     weights (.safetensors) and optimiser/RNG state (.pt)
    latest.json              which checkpoint is newest (written last, atomically)
    extractor.safetensors    the newest weights, ready for ``load_extractor``
    best.safetensors         with masked data: the weights of the best validation FG-ARI
    best.json                its step and score (model selection on the validation split)
    metrics.jsonl, tb/       training and validation metrics (JSON lines, TensorBoard)

A run killed at any point resumes from its newest checkpoint (``resume=True``) and
loses at most ``checkpoint_every`` steps.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from comet.config import check_positive
from comet.data.frames import read_frames
from comet.errors import CometError, torch_device, torch_threads
from comet.metrics import MetricsLogger
from comet.rundir import fresh_run_dir, write_json_atomic
from comet.slots.checkpoint import EXPORT_NAME, load_extractor, save_extractor
from comet.slots.extractor import SlotExtractor, to_images
from comet.slots.metrics import fg_ari
from comet.slots.registry import build_extractor
from comet.train.checkpoint import UNREADABLE, reason

PREPARE_FRAMES = 4096  # frames an extractor's fixed statistics are taken from


@dataclass
class PretrainOptions:
    data: str
    out: str
    steps: int | None = None  # default: the extractor config's
    val_fraction: float = 0.05
    log_every: int = 50
    eval_every: int = 500
    eval_frames: int = 256
    checkpoint_every: int = 500
    keep_checkpoints: int = 2
    max_minutes: float | None = None  # stop (with a checkpoint) after this wall time
    seed: int = 0
    device: str = "cpu"
    threads: int | None = None
    # "bf16": the forward pass under bfloat16 autocast (2x faster steps on CPUs with AMX,
    # slower where bfloat16 is emulated; the CPU 2D config learns less per step with it)
    precision: str = "fp32"

    def __post_init__(self):
        check_positive(self, "log_every", "eval_every", "eval_frames", "checkpoint_every",
                       "keep_checkpoints")
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be fp32 or bf16, got {self.precision!r}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")


class FrameData:
    """Frames (and label masks) in memory, split into training rows and the last
    ``val_fraction`` as held-out rows; clips never cross an episode boundary."""

    def __init__(self, path: str, val_fraction: float, clip_length: int = 1):
        data = read_frames(path)
        self.frames = torch.from_numpy(data["frames"])
        self.masks = torch.from_numpy(data["masks"]) if "masks" in data else None
        n = len(self.frames)
        if n < 2 * clip_length + 1:
            raise CometError(f"{path} holds {n} frames, too few to train on")
        split = int(n * (1 - val_fraction))
        episode = data["episode"]
        t = clip_length
        same = episode[: n - t + 1] == episode[t - 1:] if t > 1 else np.ones(n, bool)
        starts = np.flatnonzero(same)
        self.split = split  # frames before it are training frames
        self.train_starts = starts[starts + t <= split]
        self.val_starts = starts[starts >= split]
        self.clip_length = t
        if len(self.train_starts) == 0 or len(self.val_starts) == 0:
            raise CometError(f"{path} has no {t}-frame clips on one side of the split")

    def batch(self, rng: np.random.Generator, size: int, val: bool = False) -> torch.Tensor:
        starts = self.val_starts if val else self.train_starts
        idx = rng.choice(starts, size=size)
        if self.clip_length == 1:
            return self.frames[idx]
        return self.frames[idx[:, None] + np.arange(self.clip_length)]

    def sample(self, count: int) -> torch.Tensor:
        """Up to ``count`` training frames, evenly spaced: a strided view, no copy."""
        return self.frames[:self.split:-(-self.split // count)]

    def val_rows(self, count: int) -> np.ndarray:
        return self.val_starts[:count]


def learning_rate_factor(step: int, warmup: int, half_life: int) -> float:
    """Linear warm-up, then exponential decay with the given half-life."""
    warm = min(1.0, (step + 1) / max(warmup, 1))
    return warm * 0.5 ** (max(0, step - warmup) / half_life)


def _images(batch: torch.Tensor, size: int, device) -> torch.Tensor:
    batch = batch.to(device)
    if batch.dim() == 5:  # clips (B, T, H, W, 3)
        b, t = batch.shape[:2]
        return to_images(batch.flatten(0, 1), size).view(b, t, 3, size, size)
    return to_images(batch, size)


def save_checkpoint(out: Path, extractor, optimizer, step: int, rng: np.random.Generator,
                    keep: int) -> None:
    ckpt = out / "checkpoints"
    ckpt.mkdir(exist_ok=True)
    weights, state = ckpt / f"step-{step:08d}.safetensors", ckpt / f"step-{step:08d}.pt"
    save_extractor(extractor, weights, step)
    tmp = state.with_name(state.name + ".tmp")
    torch.save({"optimizer": optimizer.state_dict(), "step": step,
                "torch_rng": torch.get_rng_state()}, tmp)
    os.replace(tmp, state)
    write_json_atomic(out / "latest.json", {"step": step, "weights": weights.name,
                                            "state": state.name,
                                            "numpy_rng": rng.bit_generator.state})
    shutil.copyfile(weights, out / (EXPORT_NAME + ".tmp"))
    os.replace(out / (EXPORT_NAME + ".tmp"), out / EXPORT_NAME)
    # only whole checkpoints count as kept: weights whose state a kill never wrote (an
    # orphan) would otherwise push out an older whole one
    weights_files = sorted(ckpt.glob("step-*.safetensors"))
    whole = [p for p in weights_files if p.with_suffix(".pt").is_file()]
    for path in weights_files:
        if path not in whole[-keep:]:
            path.unlink()
            path.with_suffix(".pt").unlink(missing_ok=True)


def keep_if_best(out: Path, extractor, metrics: dict[str, float], step: int) -> None:
    """Keep the weights of the best validation FG-ARI so far (training can pass its peak;
    the validation split is never trained on, so choosing by it is fair model selection)."""
    score = metrics.get("val/fg_ari")
    record = out / "best.json"
    if score is None or (record.is_file() and
                         json.loads(record.read_text())["val/fg_ari"] >= score):
        return
    save_extractor(extractor, out / "best.safetensors.tmp", step)
    os.replace(out / "best.safetensors.tmp", out / "best.safetensors")
    write_json_atomic(record, {"step": step, "val/fg_ari": score})


def evaluate(extractor: SlotExtractor, data: FrameData, options: PretrainOptions, step: int
             ) -> dict[str, float]:
    rng = np.random.default_rng(options.seed + 1)  # the same held-out batches every time
    extractor.eval()
    size = extractor.config.image_size
    batch_size = getattr(extractor.config, "batch_size", 32)
    with torch.no_grad():
        batch = _images(data.batch(rng, batch_size, val=True), size, options.device)
        out = {f"val/{k}": float(v) for k, v in extractor.loss(batch, step).items()}
        if data.masks is not None:
            rows = data.val_rows(options.eval_frames)
            scores: dict[str, float] = {}
            for chunk in np.array_split(rows, max(1, len(rows) // 64)):
                labels = data.masks[chunk].to(options.device)
                for kind, masks in extractor.segmentations(
                        data.frames[chunk].to(options.device)).items():
                    scores[kind] = scores.get(kind, 0.0) + fg_ari(labels, masks) * len(chunk)
            # val/fg_ari: the extractor's own segmentation (the decoder's masks where it
            # has them), which picks best.safetensors
            out["val/fg_ari"] = scores.get("decoder", scores["attention"]) / len(rows)
            if "decoder" in scores:
                out["val/fg_ari_attention"] = scores["attention"] / len(rows)
    extractor.train()
    return out


def pretrain(name: str, options: PretrainOptions, config_file: str | None = None,
             overrides: list[str] = (), resume: bool = False, overwrite: bool = False,
             progress: bool = True) -> dict[str, float]:
    """Train (or resume) an extractor; returns the last validation metrics."""
    from tqdm import tqdm

    out = Path(options.out)
    torch_device(options.device)
    if options.threads:
        torch_threads(options.threads)
    latest = out / "latest.json"
    if resume:
        if not latest.is_file():
            raise CometError(f"nothing to resume in {out} (no latest.json)")
        run = json.loads((out / "run.json").read_text())
        if run["name"] != name:
            raise CometError(f"{out} trains {run['name']!r}, not {name!r}")
        head = json.loads(latest.read_text())
        extractor = load_extractor(out / "checkpoints" / head["weights"], options.device,
                                   frozen=False)
    else:
        fresh_run_dir(out, overwrite)
        torch.manual_seed(options.seed)
        extractor = build_extractor(name, config_file, overrides).to(options.device)
        write_json_atomic(out / "run.json", {"name": name, "config": asdict(extractor.config),
                                       "options": asdict(options)})
    config = extractor.config
    total = options.steps or config.steps
    data = FrameData(options.data, options.val_fraction, getattr(config, "clip_length", 1))
    if not resume:  # a resumed extractor has its statistics in its weights
        extractor.prepare(data.sample(PREPARE_FRAMES))
    groups = (extractor.param_groups() if hasattr(extractor, "param_groups")
              else [{"params": [p for p in extractor.parameters() if p.requires_grad],
                     "lr_scale": 1.0}])
    optimizer = torch.optim.Adam([{"params": g["params"]} for g in groups], lr=config.lr)
    scales = [g["lr_scale"] for g in groups]
    rng = np.random.default_rng(options.seed)
    start = 0
    if resume:
        path = out / "checkpoints" / head["state"]
        try:
            state = torch.load(path, weights_only=True, map_location=options.device)
        except UNREADABLE as e:
            raise CometError(f"pretraining state {path} is damaged: {reason(e)}") from e
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = head["numpy_rng"]
        start = state["step"]
    logger = MetricsLogger(out, start if resume else None)
    extractor.train()
    started = time.time()
    metrics: dict[str, float] = {}
    bar = tqdm(range(start, total), desc=f"pretrain {name}", disable=not progress,
               initial=start, total=total)
    step = start
    try:
        for step in bar:
            factor = learning_rate_factor(step, config.warmup_steps, config.half_life)
            for group, scale in zip(optimizer.param_groups, scales, strict=True):
                group["lr"] = config.lr * scale * factor
            batch = _images(data.batch(rng, config.batch_size), config.image_size,
                            options.device)
            with torch.autocast(torch.device(options.device).type, dtype=torch.bfloat16,
                                enabled=options.precision == "bf16"):
                losses = extractor.loss(batch, step)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(extractor.parameters(), config.grad_clip)
            optimizer.step()
            if not math.isfinite(losses["loss"].item()):
                raise CometError(f"loss became {losses['loss'].item()} at step {step}")
            done = step + 1
            if done % options.log_every == 0:
                logger.log(done, {f"train/{k}": v.item() for k, v in losses.items()}
                           | {"lr": config.lr * factor})
                bar.set_postfix(loss=f"{losses['loss'].item():.4f}", refresh=False)
            if done % options.eval_every == 0 or done == total:
                metrics = evaluate(extractor, data, options, done)
                logger.log(done, metrics)
                keep_if_best(out, extractor, metrics, done)
            out_of_time = (options.max_minutes is not None
                           and time.time() - started > 60 * options.max_minutes)
            if done % options.checkpoint_every == 0 or done == total or out_of_time:
                save_checkpoint(out, extractor, optimizer, done, rng, options.keep_checkpoints)
            if out_of_time:
                break
    finally:
        bar.close()
        logger.close()
    if not metrics:
        metrics = evaluate(extractor, data, options, step + 1)
    return metrics
