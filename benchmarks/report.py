"""What every benchmark prints and records: flat ``name value`` lines and the machine it ran on."""

from __future__ import annotations

import hashlib
import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def emit(results: dict, name: str, value) -> None:
    """Print one flat ``name value`` line and keep it in ``results`` for the JSON file."""
    results[name] = value
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    print(f"{name} {text}", flush=True)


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
