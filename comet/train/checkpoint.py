"""Training checkpoints: networks, optimiser, target network, replay buffer, counters and
RNG states. Files are step-stamped and ``latest.json`` is written last, atomically, so a
kill at any moment leaves the previous checkpoint whole. Nothing is unpickled: tensors
load with ``weights_only=True`` and the buffer is a plain ``.npz``."""

from __future__ import annotations

import json
import os
import pickle
import warnings
from pathlib import Path

import numpy as np
import torch

from comet.errors import CometError
from comet.rundir import write_json_atomic
from comet.train.buffer import ReplayBuffer, Segment

# what torch.load and np.load raise on a truncated or foreign file
UNREADABLE = (OSError, KeyError, ValueError, RuntimeError, IndexError, EOFError,
              pickle.UnpicklingError)
FIELDS = ("states", "actions", "rewards", "policies")


def save_buffer(buffer: ReplayBuffer, path: Path) -> None:
    segs = buffer.segments
    arrays = {f"{f}": np.concatenate([getattr(s, f) for s in segs]) for f in FIELDS} if segs else {}
    arrays["lengths"] = np.array([len(s) for s in segs], np.int64)
    arrays["terminated"] = np.array([s.terminated for s in segs], bool)
    arrays["ids"] = np.array(buffer.ids, np.int64)
    arrays["next_id"] = np.array(buffer.next_id)
    arrays["added_at"] = np.array(buffer.added_at, np.int64)
    arrays["added"] = np.array(buffer.added)
    if segs and segs[0].child_actions is not None:
        arrays["child_actions"] = np.concatenate([s.child_actions for s in segs])
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_buffer(path: Path, capacity: int) -> ReplayBuffer:
    buffer = ReplayBuffer(capacity)
    with np.load(path, allow_pickle=False) as data:
        # read each array once: every data[key] access decompresses the whole array again
        # (older files also hold root_values, which nothing reads)
        arrays = {key: data[key] for key in data.files if key != "root_values"}
    lengths = arrays["lengths"]
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    child = arrays.get("child_actions")
    for i in range(len(lengths)):
        a, b = offsets[i], offsets[i + 1]
        sa, sb = a + i, b + i + 1  # a segment has one more state than steps
        buffer.add(Segment(arrays["states"][sa:sb], arrays["actions"][a:b],
                           arrays["rewards"][a:b], arrays["policies"][a:b],
                           bool(arrays["terminated"][i]),
                           None if child is None else child[a:b]))
    buffer.ids = [int(x) for x in arrays["ids"]]
    buffer.next_id = int(arrays["next_id"])
    # buffers saved before segments' ages were kept: ages as add() counted them above,
    # from the oldest stored segment
    if "added_at" in arrays:
        buffer.added_at = [int(x) for x in arrays["added_at"]]
        buffer.added = int(arrays["added"])
    return buffer


def save_checkpoint(out: Path, state: dict, buffer: ReplayBuffer | None, counters: dict,
                    rng: np.random.Generator | None, keep: int = 2,
                    keep_weights: bool = False) -> None:
    """Writes step-N.pt (networks, optimiser, RNG) and step-N.npz (the buffer, for the
    algorithms with one), then latest.json; of older checkpoints the newest ``keep`` stay
    whole, and with ``keep_weights`` the rest keep their .pt."""
    ckpt = out / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    stamp = f"step-{counters['env_steps']:010d}"
    tmp = ckpt / f"{stamp}.pt.tmp"
    # counters and the numpy RNG also inside, so that an older checkpoint can stand in for
    # a damaged newest one (latest.json only describes the newest)
    rng_state = None if rng is None else rng.bit_generator.state
    torch.save({**state, "torch_rng": torch.get_rng_state(), "counters": counters,
                "numpy_rng": rng_state}, tmp)
    os.replace(tmp, ckpt / f"{stamp}.pt")
    if buffer is not None:
        save_buffer(buffer, ckpt / f"{stamp}.npz")
    write_json_atomic(out / "latest.json", {"checkpoint": stamp, "counters": counters,
                                            "numpy_rng": rng_state})
    for old in sorted(ckpt.glob("step-*.pt"))[:-keep]:
        if not keep_weights:
            old.unlink()
        old.with_suffix(".npz").unlink(missing_ok=True)


def load_weights(out: Path, device, step: int | None = None) -> tuple[dict, int]:
    """(network/optimiser state, env steps) of the newest checkpoint, or of the one at
    ``step`` env steps."""
    if step is None:
        state, _, counters, _ = load_checkpoint(out, 1, device, with_buffer=False)
        return state, counters["env_steps"]
    path = out / "checkpoints" / f"step-{step:010d}.pt"
    if not path.is_file():
        have = sorted(int(p.stem.split("-")[1]) for p in (out / "checkpoints").glob("step-*.pt"))
        raise CometError(f"no checkpoint at step {step} in {out}; there are {have} "
                         "(keep_weights=true keeps them all)")
    try:
        return torch.load(path, weights_only=True, map_location=device), step
    except UNREADABLE as e:
        raise CometError(f"checkpoint {path} is damaged: {reason(e)}") from e


def reason(e: Exception) -> str:
    """What was wrong with a file, without torch's advice to load it unsafely."""
    text = str(e)
    if "Weights only load failed" in text:
        return "it holds objects other than tensors (refused: unpickling it could run code)"
    return text.splitlines()[0] if text else type(e).__name__


def _read(out: Path, stamp: str, capacity: int, device, with_buffer: bool):
    state = torch.load(out / "checkpoints" / f"{stamp}.pt", weights_only=True,
                       map_location=device)
    buffer = (load_buffer(out / "checkpoints" / f"{stamp}.npz", capacity)
              if with_buffer else None)
    return state, buffer


def load_checkpoint(out: Path, capacity: int, device, with_buffer: bool = True
                    ) -> tuple[dict, ReplayBuffer | None, dict, dict]:
    """(network/optimiser state, buffer, counters, numpy RNG state) of the newest checkpoint;
    ``with_buffer=False`` skips reading the replay buffer (evaluation needs none). Where
    the newest is damaged, the newest intact older one stands in, with a warning."""
    latest = out / "latest.json"
    if not latest.is_file():
        raise CometError(f"no checkpoint in {out} (latest.json is missing)")
    head = {}
    try:
        head = json.loads(latest.read_text())
        stamp = head["checkpoint"]
        state, buffer = _read(out, stamp, capacity, device, with_buffer)
        return state, buffer, head["counters"], head["numpy_rng"]
    except UNREADABLE as e:
        damage = f"checkpoint in {out} is damaged: {reason(e)}"
        newest = head.get("checkpoint", "") if isinstance(head, dict) else ""
    older = sorted(p.stem for p in (out / "checkpoints").glob("step-*.pt") if p.stem < newest)
    for stamp in reversed(older):
        try:
            state, buffer = _read(out, stamp, capacity, device, with_buffer)
        except UNREADABLE:
            continue
        if "counters" not in state:  # written before checkpoints carried their counters
            break
        warnings.warn(f"{damage}; resuming from the intact {stamp} instead", stacklevel=2)
        return state, buffer, state["counters"], state["numpy_rng"]
    raise CometError(f"{damage} (and no intact older checkpoint can stand in)")
