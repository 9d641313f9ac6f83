"""Run directories: starting a fresh one safely, one trainer at a time in each, and
files written atomically (a temporary file, then a rename) so a kill never leaves half a
file behind."""

from __future__ import annotations

import json
import os
import shutil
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
    """Create ``out`` for a new run; a non-empty one is replaced only with ``overwrite``."""
    if out.exists() and any(p.name != LOCK for p in out.iterdir()):
        if not overwrite:
            raise CometError(f"{out} is not empty: pass --resume to continue that run or "
                             f"--overwrite to start again")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, value: dict) -> None:
    write_text_atomic(path, json.dumps(value, indent=2))
