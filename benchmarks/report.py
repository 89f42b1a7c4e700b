"""What every benchmark prints and records: flat ``name value`` lines and the machine it ran on."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def emit(results: dict, name: str, value) -> None:
    """Print one flat ``name value`` line and keep it in ``results`` for the JSON file."""
    results[name] = value
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    print(f"{name} {text}", flush=True)


def plan_digest(plan: dict, lists: tuple[str, ...] = ("disassembly",)) -> str:
    """sha256 of a plan's steps (parts, status, frames, actions) in each of ``lists`` (the plan's
    ``disassembly``, and ``assembly_steps`` where asked): equal digests, equal plans."""
    steps = [s for key in lists for s in plan.get(key) or []]
    text = json.dumps([{k: s[k] for k in ("parts", "status", "frames", "actions")} for s in steps],
                      sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def git_commit() -> dict:
    """The commit measured, whether the tree was dirty, and a fingerprint of the uncommitted diff."""
    out = {"commit": None, "dirty": None, "diff_sha256": None}
    try:
        out["commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                       text=True, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True, check=True).stdout
        out["dirty"] = bool(status.strip())
        if out["dirty"]:
            diff = subprocess.run(["git", "diff", "HEAD"], cwd=ROOT, capture_output=True, check=True).stdout
            out["diff_sha256"] = hashlib.sha256(diff).hexdigest()
    except (OSError, subprocess.CalledProcessError):
        pass
    return out


def cpu_model() -> str:
    """The CPU's model name."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_meta(device: str) -> dict:
    """When, where and with what a benchmark ran: date, device and its name (the GPU's, else the
    CPU model), Warp, Python, core count, platform and the commit measured."""
    import warp as wp

    dev = wp.get_device(device)
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "device": device,
        "device_name": dev.name if dev.is_cuda else cpu_model(),
        "warp_version": wp.config.version,
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "git": git_commit(),
    }


def write_doc(path: str | os.PathLike, doc: dict) -> Path:
    """Write a benchmark's JSON file atomically (``asmwarp.io``); numbers that JSON lacks, such as
    numpy scalars, become floats."""
    from asmwarp.io import atomic_write_bytes

    return atomic_write_bytes(path, (json.dumps(doc, indent=1, default=float) + "\n").encode())


def warm_up(device: str) -> float:
    """Load the Warp modules (SDF build, penetration, rollout) on a tiny scene, outside every timing;
    returns the seconds it took."""
    import time

    from asmwarp.fixtures import peg_in_hole
    from asmwarp.simulation import BatchSim, Scene, WorldSpec

    t0 = time.perf_counter()
    asm = peg_in_hole(peg_radius=0.3, depth=0.5)
    scene = Scene.build(asm, device=device, use_cache=False)
    sim = BatchSim(scene, 1, rotation=True)
    sim.load([WorldSpec(moving=(asm.index("peg"),), force=(0.0, 0.0, 100.0))])
    sim.step()
    return time.perf_counter() - t0
