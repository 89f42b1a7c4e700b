"""Whether a change left the CPU plans bit for bit as they were: ``asmwarp plan`` on every
built-in assembly (one process each, so that OMPL's per-process seed is the same), the plan's
status and a digest of every step's frames (``report.plan_digest``), and a comparison with a
reference written before the change.

    python benchmarks/bench_identical.py --write benchmarks/results/identical/reference.json
    python benchmarks/bench_identical.py --compare benchmarks/results/identical/reference.json

Each plan is re-checked by ``asmwarp check``: a plan that claims success and fails it fails the
benchmark (one that did not succeed is compared all the same).
``--compare`` prints, per assembly, whether the digests match and this run's wall time (no ratio
to the reference's: that was another run, on another load), and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asmwarp.fixtures import BUILTIN
from asmwarp.io import atomic_write_json
from asmwarp.status import PLAN_OK_STATUSES

from report import plan_digest

STEP_LISTS = ("disassembly", "assembly_steps")
"""The plan's step lists whose frames are compared: the removals and the assembly paths."""


def plan_one(name: str, seed: int, folder: Path) -> dict:
    """Plan and check ``builtin:name`` on the CPU; its digest, status and wall time [s]."""
    out = folder / f"{name}.json"
    t0 = time.perf_counter()
    # exit 1 is a plan that did not succeed, still written and compared; anything else is a crash
    run = subprocess.run([sys.executable, "-m", "asmwarp.cli", "plan", f"builtin:{name}", "--device", "cpu",
                          "--seed", str(seed), "--quiet", "--out", str(out)])
    wall = time.perf_counter() - t0
    if run.returncode not in (0, 1) or not out.is_file():
        raise RuntimeError(f"asmwarp plan builtin:{name} exited {run.returncode}")
    check = subprocess.run([sys.executable, "-m", "asmwarp.cli", "check", str(out)], capture_output=True, text=True)
    plan = json.loads(out.read_text())
    valid = check.returncode == 0 or plan["status"] not in PLAN_OK_STATUSES
    return {"digest": plan_digest(plan, STEP_LISTS), "status": plan["status"], "valid": valid, "wall_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", type=Path, help="write the reference JSON here")
    mode.add_argument("--compare", type=Path, help="compare with this reference JSON")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: plan_one(name, args.seed, Path(tmp)) for name in sorted(BUILTIN)}
    invalid = [n for n, r in runs.items() if not r["valid"]]
    for n in invalid:
        print(f"{n}: the plan fails asmwarp check")
    if args.write:
        atomic_write_json(args.write, {"seed": args.seed, "plans": runs})
        print(f"wrote {args.write}: {len(runs)} plans")
        return 1 if invalid else 0
    ref = json.loads(args.compare.read_text())["plans"]
    differ = []
    print(f"{'assembly':18s} {'status':10s} same  wall_s")
    for n, r in runs.items():
        if n not in ref:  # a built-in added after the reference was written: nothing to compare it with
            print(f"{n:18s} {r['status']:10s} new   {r['wall_s']:6.1f}")
            continue
        same = (ref[n]["digest"], ref[n]["status"]) == (r["digest"], r["status"])
        print(f"{n:18s} {r['status']:10s} {'yes' if same else 'NO ':4s} {r['wall_s']:6.1f}")
        if not same:
            differ.append(n)
    print("identical" if not differ and not invalid else f"differ: {', '.join(differ)}")
    return 1 if differ or invalid else 0


if __name__ == "__main__":
    raise SystemExit(main())
