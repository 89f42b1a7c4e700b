"""Files: atomic writes, and where the plan file's JSON schema lies (``SCHEMA_FILE``; the plan
itself: ``asmwarp.plan``).

Every write goes to a temporary file in the destination folder, is flushed, then renamed over
the destination, so a reader never sees a half-written file and a killed run leaves none.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

FILE_MODE = 0o644
"""Mode of every file written (mkstemp's own 0600 would hide plans from other users)."""
TEMP_SUFFIX = ".tmp"
"""Suffix of ``atomic_write_bytes``'s temporary file, '.NAME.RANDOM.tmp' beside its target."""
SCHEMA_FILE = Path(__file__).with_name("schemas") / "plan.schema.json"
"""The plan file's JSON schema (``asmwarp.plan.PLAN_SCHEMA``), described in the README."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
            os.fchmod(fh.fileno(), FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def _json_default(obj: Any):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically. numpy values are converted."""
    text = json.dumps(obj, indent=1, default=_json_default, allow_nan=False)
    return atomic_write_bytes(path, (text + "\n").encode())
