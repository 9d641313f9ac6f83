"""Run directories: starting a fresh one safely, and files written atomically (a
temporary file, then a rename) so a kill never leaves half a file behind."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from comet.errors import CometError


def fresh_run_dir(out: Path, overwrite: bool) -> None:
    """Create ``out`` for a new run; a non-empty one is replaced only with ``overwrite``."""
    if out.exists() and any(out.iterdir()):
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
