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

Rows are buffered and appended in chunks; each append opens the file, writes, updates
``num_steps`` and closes it, so a crash or kill between appends leaves a closed,
readable file holding every completed chunk.
"""

from __future__ import annotations

import errno
import json
import shutil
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
    """Appends step rows to an HDF5 file in chunks (see the module docstring)."""

    def __init__(self, path: str | Path, attrs: dict, overwrite: bool = False,
                 chunk_steps: int = CHUNK_STEPS):
        self.path = Path(path)
        if self.path.is_dir():
            raise CometError(f"{self.path} is a directory")
        if self.path.exists() and not overwrite:
            raise CometError(f"{self.path} exists; pass --overwrite to replace it")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CometError(f"cannot create the folder of {self.path}: {e.strerror}") from e
        self.chunk_steps = chunk_steps
        self.attrs = dict(attrs)
        self.num_steps = 0
        self._buffer: dict[str, list[np.ndarray]] = {}
        self._created = False
        if overwrite and self.path.exists():
            self.path.unlink()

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
        rows = {k: np.stack(v) for k, v in self._buffer.items() if v}
        n = self.pending
        try:
            with h5py.File(self.path, "a") as f:
                if not self._created:
                    self._create(f, rows)
                for key, value in rows.items():
                    ds = f[key]
                    ds.resize(self.num_steps + n, axis=0)
                    ds[self.num_steps:] = value
                self.num_steps += n
                f.attrs["num_steps"] = self.num_steps
                f.attrs["complete"] = complete
        except OSError as e:
            if getattr(e, "errno", None) == errno.ENOSPC or "No space" in str(e):
                raise CometError(f"disk full while writing {self.path}; "
                                 f"{self.num_steps} steps were saved") from e
            raise CometError(f"could not write {self.path}: {e}") from e
        self._buffer = {}

    def _create(self, f: h5py.File, rows: dict[str, np.ndarray]) -> None:
        for key, value in rows.items():
            chunk = (min(self.chunk_steps, 256),) + value.shape[1:]
            f.create_dataset(key, shape=(0,) + value.shape[1:], maxshape=(None,) + value.shape[1:],
                             dtype=value.dtype, chunks=chunk,
                             compression="lzf" if value.ndim >= 3 else None)
        for key, value in self.attrs.items():
            f.attrs[key] = value
        self._created = True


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


def read_frames(path: str | Path) -> dict[str, np.ndarray]:
    """Load a whole dataset into memory (the rows written so far if it is partial)."""
    path = Path(path)
    if not path.exists():
        raise CometError(f"{path} does not exist")
    try:
        with h5py.File(path, "r") as f:
            n = int(f.attrs.get("num_steps", 0))
            data = {key: f[key][:n] for key in f.keys()}
            data["attrs"] = dict(f.attrs)
    except OSError as e:
        raise CometError(f"{path} is not a readable COMET dataset: {e}") from e
    return data
