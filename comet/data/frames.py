"""Random-policy frame datasets in HDF5, written so that an interrupted run stays usable.

Layout of a file (T steps; one row per step, the frame being the observation the action
was taken in):

    frames      (T, H, W, 3) uint8
    actions     (T,) int64 or (T, A) float32
    rewards     (T,) float32
    terminated  (T,) bool      the step ended the episode (contact, goal, ...)
    truncated   (T,) bool      the step hit the time limit
    episode     (T,) int64     episode index, 0-based; boundaries are where it changes
    objects     (T, N, 5) float32   the oracle table, where the env has one
    masks       (T, H, W) uint8     segmentation labels (0 background, i+1 object row i),
                                    where the env gives masks

Attributes: ``task``, ``env_kwargs`` (JSON), ``seed``, ``num_steps`` (rows written so
far), ``complete``, ``comet_version``.

Crash safety: rows are buffered and written in chunks, each chunk as its own file in
``NAME.parts/`` (written under a temporary name, then renamed), and ``NAME`` itself is
then rewritten, again by a rename, as a small index whose datasets are HDF5 virtual
datasets over the parts. A kill, a full disk or a failing write at any moment leaves the
previous index and every part it names whole, so the file holds every completed chunk.
When the collection finishes, the parts are copied into one self-contained ``NAME`` (by
a rename again) and removed; a partial dataset is ``NAME`` with its ``NAME.parts/``
beside it (move them together). Files written before parts existed (one plain file)
read as before.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np

import comet
from comet.errors import CometError, NonFiniteError

CHUNK_STEPS = 1024


def masks_to_labels(masks: np.ndarray) -> np.ndarray:
    """(N+1, H, W) binary masks, background first -> (H, W) uint8 labels."""
    return masks.argmax(axis=0).astype(np.uint8)


class FrameWriter:
    """Appends step rows to an HDF5 dataset in chunks (see the module docstring)."""

    def __init__(self, path: str | Path, attrs: dict, overwrite: bool = False,
                 chunk_steps: int = CHUNK_STEPS):
        self.path = Path(path)
        self.parts_dir = parts_dir(self.path)
        if self.path.is_dir():
            raise CometError(f"{self.path} is a directory")
        if (self.path.exists() or self.parts_dir.exists()) and not overwrite:
            what = self.path if self.path.exists() else self.parts_dir
            raise CometError(f"{what} exists; pass --overwrite to replace it")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CometError(f"cannot create the folder of {self.path}: {e.strerror}") from e
        self.chunk_steps = chunk_steps
        self.attrs = dict(attrs)
        self.num_steps = 0
        self.parts: list[tuple[str, int]] = []  # (file name in parts_dir, rows)
        self.layout: dict[str, tuple[tuple[int, ...], np.dtype]] = {}  # row shape, dtype
        self._buffer: dict[str, list[np.ndarray]] = {}
        if overwrite:
            self.path.unlink(missing_ok=True)
            shutil.rmtree(self.parts_dir, ignore_errors=True)

    @property
    def pending(self) -> int:
        """Rows buffered but not yet written."""
        return len(next(iter(self._buffer.values()), []))

    def append(self, **row: np.ndarray) -> None:
        for key, value in row.items():
            self._buffer.setdefault(key, []).append(np.asarray(value))
        if self.pending >= self.chunk_steps:
            self.flush()

    def flush(self, complete: bool = False) -> None:
        """Writes the buffered rows as a new part and the index over every part; with
        ``complete``, then makes the dataset one self-contained file."""
        rows = {k: np.stack(v) for k, v in self._buffer.items() if v}
        n = self.pending
        try:
            if n:
                name = f"{len(self.parts):06d}.h5"
                self.parts_dir.mkdir(exist_ok=True)
                with atomic(self.parts_dir / name) as tmp, h5py.File(tmp, "w") as f:
                    for key, value in rows.items():
                        f.create_dataset(key, data=value, chunks=True,
                                         compression="lzf" if value.ndim >= 3 else None)
                self.layout = self.layout or {k: (v.shape[1:], v.dtype) for k, v in rows.items()}
                # counted as saved once the index names it
                self._write_index(self.parts + [(name, n)], self.num_steps + n)
                self.parts.append((name, n))
                self.num_steps += n
                self._buffer = {}
            if complete and self.parts:
                if room_for(self.path, sum((self.parts_dir / name).stat().st_size
                                           for name, _ in self.parts)):
                    self._consolidate()
                else:  # a complete dataset as index and parts, not one file
                    self._write_index(self.parts, self.num_steps, complete=True)
                    warnings.warn(f"{self.path} is kept with its {self.parts_dir.name}/: one "
                                  "file of it would exceed the free space or the file-size "
                                  "limit", stacklevel=2)
        except OSError as e:
            if getattr(e, "errno", None) in (errno.ENOSPC, errno.EFBIG) or "No space" in str(e):
                raise CometError(f"disk full while writing {self.path}; "
                                 f"{self.num_steps} steps were saved") from e
            raise CometError(f"could not write {self.path}: {e}") from e

    def _write_attrs(self, f: h5py.File, num_steps: int, complete: bool) -> None:
        for key, value in self.attrs.items():
            f.attrs[key] = value
        f.attrs["num_steps"] = num_steps
        f.attrs["complete"] = complete

    def _write_index(self, parts: list[tuple[str, int]], num_steps: int,
                     complete: bool = False) -> None:
        with atomic(self.path) as tmp, h5py.File(tmp, "w") as f:
            for key, (shape, dtype) in self.layout.items():
                layout = h5py.VirtualLayout(shape=(num_steps, *shape), dtype=dtype)
                start = 0
                for name, rows in parts:
                    source = f"{self.parts_dir.name}/{name}"
                    layout[start:start + rows] = h5py.VirtualSource(source, key,
                                                                    shape=(rows, *shape))
                    start += rows
                f.create_virtual_dataset(key, layout)
            self._write_attrs(f, num_steps, complete)

    def _consolidate(self) -> None:
        with atomic(self.path) as tmp, h5py.File(tmp, "w") as f:
            for key, (shape, dtype) in self.layout.items():
                chunk = (min(self.chunk_steps, 256, self.num_steps), *shape)
                ds = f.create_dataset(key, shape=(self.num_steps, *shape), dtype=dtype,
                                      chunks=chunk, compression="lzf" if shape else None)
                start = 0
                for name, rows in self.parts:
                    with h5py.File(self.parts_dir / name, "r") as part:
                        ds[start:start + rows] = part[key][:]
                    start += rows
            self._write_attrs(f, self.num_steps, complete=True)
        shutil.rmtree(self.parts_dir, ignore_errors=True)


def room_for(path: Path, size: int) -> bool:
    """Whether a file of about ``size`` bytes fits beside ``path``: the free space and this
    process's file-size limit (``ulimit -f``; HDF5 can crash on a write past it)."""
    limit, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    fits_limit = limit == resource.RLIM_INFINITY or 1.1 * size < limit
    return fits_limit and 1.1 * size < shutil.disk_usage(path.parent).free


def parts_dir(path: Path) -> Path:
    return path.with_name(path.name + ".parts")


class atomic:
    """``with atomic(path) as tmp``: write ``tmp``; on success it replaces ``path`` by a
    rename, on any error it is removed and ``path`` stays as it was."""

    def __init__(self, path: Path):
        self.path, self.tmp = path, path.with_name(path.name + ".tmp")

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)


def check_free_space(path: Path, needed_bytes: int) -> None:
    free = shutil.disk_usage(path.parent if path.parent.exists() else Path.cwd()).free
    if needed_bytes > free:
        raise CometError(f"not enough disk space for {path}: about {needed_bytes / 2**20:.0f} MiB "
                         f"needed (uncompressed), {free / 2**20:.0f} MiB free")


def collect(task: str, steps: int, out: str | Path, seed: int = 0, overwrite: bool = False,
            masks: bool = False, env_kwargs: dict | None = None, progress: bool = True,
            chunk_steps: int = CHUNK_STEPS) -> dict:
    """Collect ``steps`` steps of a uniform random policy into ``out``; returns a summary.

    Actions come from the action space seeded with ``seed``; the env is reset with
    ``seed`` once, so the whole file is a function of (task, env_kwargs, seed).
    """
    from tqdm import tqdm

    from comet.envs import make_env, resolve_task

    if steps < 1:
        raise CometError(f"--steps must be >= 1, got {steps}")
    env_id = resolve_task(task)
    env_kwargs = dict(env_kwargs or {})
    if masks:
        env_kwargs["masks"] = True
    out = Path(out)
    env = make_env(env_id, **env_kwargs)
    frame_bytes = int(np.prod(env.observation_space.shape))
    check_free_space(out, steps * frame_bytes * (2 if masks else 1))
    writer = FrameWriter(out, overwrite=overwrite, chunk_steps=chunk_steps, attrs={
        "task": env_id, "env_kwargs": json.dumps(env_kwargs), "seed": seed,
        "comet_version": comet.__version__})
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    episode, successes, episodes = 0, 0, 0
    bar = tqdm(total=steps, desc=f"collect {task}", unit="step", disable=not progress)
    try:
        for i in range(steps):
            action = env.action_space.sample()
            next_obs, reward, terminated, truncated, next_info = env.step(action)
            if not np.isfinite(reward):
                raise NonFiniteError(f"{task} returned a non-finite reward ({reward}) at "
                                     f"step {i + 1} of the collection; that step was not "
                                     "stored")
            row = {"frames": obs, "actions": action, "rewards": np.float32(reward),
                   "terminated": bool(terminated), "truncated": bool(truncated),
                   "episode": np.int64(episode)}
            if "objects" in info:
                row["objects"] = info["objects"]
            if "masks" in info:
                row["masks"] = masks_to_labels(info["masks"])
            writer.append(**row)
            bar.update()
            if terminated or truncated:
                episodes += 1
                successes += bool(next_info.get("is_success", False))
                episode += 1
                obs, info = env.reset()
                bar.set_postfix(episodes=episodes, success=f"{successes / episodes:.2f}",
                                refresh=False)
            else:
                obs, info = next_obs, next_info
        writer.flush(complete=True)
    except BaseException as e:
        # Keep everything collected so far (Ctrl-C included); the file says it is partial.
        if writer.pending and not isinstance(e, CometError):
            writer.flush(complete=False)
        raise
    finally:
        bar.close()
        env.close()
    return {"path": str(out), "steps": writer.num_steps, "episodes": episodes,
            "success_rate": successes / episodes if episodes else float("nan")}


REQUIRED = ("frames", "actions", "rewards", "terminated", "truncated", "episode")


def read_frames(path: str | Path) -> dict[str, np.ndarray]:
    """Load a whole dataset into memory (the rows written so far if it is partial). Files
    are checked before anything is allocated: the datasets it must have, rows for every
    step it claims, and (partial datasets) parts that lie in its own ``NAME.parts/``."""
    path = Path(path)
    if not path.exists():
        if parts_dir(path).is_dir():
            raise CometError(f"{path} holds no completed chunk: its collection stopped before "
                             f"the first {CHUNK_STEPS} steps were written")
        raise CometError(f"{path} does not exist")
    try:
        with h5py.File(path, "r") as f:
            n = _checked_steps(path, f)
            data = {key: f[key][:n] for key in f.keys()}
            data["attrs"] = dict(f.attrs)
    except OSError as e:
        raise CometError(f"{path} is not a readable COMET dataset: {e}") from e
    return data


def _checked_steps(path: Path, f: h5py.File) -> int:
    missing = [k for k in REQUIRED if k not in f]
    if missing:
        raise CometError(f"{path} is not a COMET dataset: it has no {', '.join(missing)}")
    try:
        n = int(f.attrs.get("num_steps", 0))
    except (TypeError, ValueError) as e:
        raise CometError(f"{path}: num_steps is not a number") from e
    for key in f.keys():
        ds = f[key]
        if not isinstance(ds, h5py.Dataset) or not 0 <= n <= len(ds):
            raise CometError(f"{path}: {key} does not hold the {n} steps the file claims")
        if ds.is_virtual:
            own = parts_dir(path).name
            for source in ds.virtual_sources():
                name = Path(source.file_name)
                if name.is_absolute() or name.parent.name != own or ".." in name.parts:
                    raise CometError(f"{path}: {key} reads from {source.file_name}, outside "
                                     f"its own {own}/ (refused)")
                if not (path.parent / name).is_file():
                    raise CometError(f"{path}: its part {name} is missing (a partial dataset "
                                     f"is the file and its {own}/ folder together)")
    frames = f["frames"]
    if frames.dtype != np.uint8 or frames.ndim != 4:
        raise CometError(f"{path}: frames must be (T, H, W, 3) uint8, got {frames.dtype} "
                         f"{frames.shape}")
    return n
