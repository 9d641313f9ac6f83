"""Run directories: starting a fresh one safely, one trainer at a time in each, files
written atomically (a temporary file, then a rename) so a kill never leaves half a file
behind, and SIGTERM turned into a stop that checkpoints first."""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
from pathlib import Path

from comet.errors import CometError

LOCK = ".lock"  # held by the process that trains in the folder; holds its PID


def hold_run(out: Path):
    """Lock ``out`` for this process (an advisory lock on ``out/.lock``, released when the
    handle is closed or the process ends, however it ends) -> the open handle. Another
    process training there (a second sweep over the same folder, an orphaned worker) is
    refused instead of writing beside it."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    handle = open(out / LOCK, "a+")  # noqa: SIM115  (held until the run ends)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        pid = handle.read().strip() or "?"
        handle.close()
        raise CometError(f"{out} is in use by another process (PID {pid}): stop it first; "
                         f"two trainers in one run directory would overwrite each other") from None
    handle.seek(0)
    handle.truncate()
    handle.write(str(os.getpid()))
    handle.flush()
    return handle


def fresh_run_dir(out: Path, overwrite: bool) -> None:
    """Create ``out`` for a new run; a non-empty one is emptied only with ``overwrite``
    (its lock stays: the caller holds it)."""
    contents = [p for p in out.iterdir() if p.name != LOCK] if out.exists() else []
    if contents and not overwrite:
        raise CometError(f"{out} is not empty: pass --resume to continue that run or "
                         f"--overwrite to start again")
    for p in contents:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, value: dict) -> None:
    write_text_atomic(path, json.dumps(value, indent=2))


class StopOnSigterm:
    """While training, SIGTERM (what a cluster scheduler sends before it kills) only sets
    a flag; the loop then checkpoints and returns. Outside the main thread, where
    handlers cannot be set, SIGTERM keeps its default."""

    def __init__(self):
        self.signalled = False
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGTERM, self._handle)

    def _handle(self, signum, frame) -> None:
        self.signalled = True

    def restore(self) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)
