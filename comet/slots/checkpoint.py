"""Extractor weights as one safetensors file whose metadata carries the extractor's name
and config, so a file alone rebuilds it; nothing is unpickled when loading."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

import comet
from comet.errors import CometError
from comet.slots.extractor import SlotExtractor

METADATA_KEY = "comet_extractor"
EXPORT_NAME = "extractor.safetensors"


def save_extractor(extractor: SlotExtractor, path: str | Path, step: int = 0) -> None:
    """Write atomically (a temporary file, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"name": extractor.name, "config": asdict(extractor.config), "step": step,
            "comet_version": comet.__version__}
    state = {k: v.detach().contiguous().cpu() for k, v in extractor.state_dict().items()}
    tmp = path.with_name(path.name + ".tmp")
    save_file(state, str(tmp), metadata={METADATA_KEY: json.dumps(meta)})
    os.replace(tmp, path)


def read_metadata(path: Path) -> dict:
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except Exception as e:  # truncated or foreign files fail in many ways
        raise CometError(f"{path} is not a readable extractor checkpoint: {e}") from e
    if METADATA_KEY not in meta:
        raise CometError(f"{path} is a safetensors file but not a COMET extractor checkpoint")
    try:
        data = json.loads(meta[METADATA_KEY])
    except ValueError as e:
        raise CometError(f"{path}: its extractor metadata is not JSON ({e})") from e
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict) \
            or "name" not in data:
        raise CometError(f"{path}: its extractor metadata lacks a name and a config")
    return data


def resolve(path: str | Path) -> Path:
    """A checkpoint file, or a pretraining run directory (its exported extractor)."""
    path = Path(path)
    if path.is_dir():
        path = path / EXPORT_NAME
    if not path.is_file():
        raise CometError(f"no extractor checkpoint at {path}")
    return path


def check_shapes(path: Path, expected: dict[str, tuple[int, ...]], name: str) -> None:
    """The file's tensors (names and shapes, read from its header) against a model's."""
    try:
        with safe_open(str(path), framework="pt") as f:
            stored = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}
    except Exception as e:
        raise CometError(f"could not read weights from {path}: {e}") from e
    if stored != expected:
        wrong = sorted(set(stored) ^ set(expected)) or sorted(
            k for k in stored if stored[k] != expected[k])
        detail = ", ".join(f"{k}: file {stored.get(k)}, config {expected.get(k)}"
                           for k in wrong[:3])
        raise CometError(f"{path} does not match its {name} config ({len(wrong)} tensors "
                         f"differ; {detail})")


def load_extractor(path: str | Path, device: str | torch.device = "cpu",
                   frozen: bool = True, overrides: list[str] = ()) -> SlotExtractor:
    """``overrides`` change config values that leave the weights as they are (how it
    infers: ``eval_iterations``, ``restarts``); others make the weights not fit."""
    from safetensors.torch import load_file

    from comet.slots.registry import build_extractor

    path = resolve(path)
    meta = read_metadata(path)
    # sizes first, on the meta device (nothing allocated): metadata that asks for a huge
    # model must not allocate it before the file's tensors say it is wrong
    with torch.device("meta"):
        probe = build_extractor(meta["name"], base=meta["config"], overrides=overrides,
                                load_weights=False)
    check_shapes(path, {k: tuple(v.shape) for k, v in probe.state_dict().items()},
                 meta["name"])
    extractor = build_extractor(meta["name"], base=meta["config"], overrides=overrides,
                                load_weights=False)
    try:
        state = load_file(str(path))
        extractor.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise CometError(f"{path} does not match its {meta['name']} config: {e}") from e
    except Exception as e:
        raise CometError(f"could not read weights from {path}: {e}") from e
    extractor.to(device)
    return extractor.freeze() if frozen else extractor
