"""Files: atomic writes and the plan file (schema ``asmwarp.plan/1``).

The plan file's schema is ``asmwarp/schemas/plan.schema.json`` and is described in the README.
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

PLAN_SCHEMA = "asmwarp.plan/1"
FILE_MODE = 0o644
TEMP_SUFFIX = ".tmp"
"""Suffix of ``atomic_write_bytes``'s temporary file, '.NAME.RANDOM.tmp' beside its target."""
"""Mode of every file written (mkstemp's own 0600 would hide plans from other users)."""
SCHEMA_FILE = Path(__file__).with_name("schemas") / "plan.schema.json"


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


def read_plan(path: str | os.PathLike) -> dict:
    """Read a plan file and check its schema tag. Raises asmwarp.errors.InputError."""
    from asmwarp.errors import InputError

    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    try:
        plan = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not a readable JSON plan ({exc})") from exc
    if not isinstance(plan, dict) or plan.get("schema") != PLAN_SCHEMA:
        raise InputError(path, f"is not an asmwarp plan (expected schema {PLAN_SCHEMA!r})")
    return plan
