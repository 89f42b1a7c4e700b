"""What the independent check costs: this tree's checker against another tree's, on the same plans.

Each plan (a JSON written by ``asmwarp plan`` or ``asmwarp bench``; its assembly is the one its
``assembly.source`` names) is checked whole, with every geometry and step cache cleared first,
once by this tree's ``asmwarp.check.check_plan`` in this process and once by the baseline tree's
in a subprocess (``--baseline DIR``: a checkout of the commit to compare with, imported through
``PYTHONPATH``). A row counts only when both verdicts agree; the table gives each plan's two times
and their ratio, and the JSON every row.

Usage: python benchmarks/bench_check.py PLAN.json ... --baseline DIR [--out results.json]
[--timeout SECONDS]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from report import emit, machine_meta, write_doc


def check_one(path: Path) -> dict:
    """Check the plan at ``path`` in this process: verdict, time, deepest penetration, poses."""
    from asmwarp.check import check_plan, clear_caches
    from asmwarp.plan import load_plan_assembly

    plan = json.loads(path.read_text())
    assembly = load_plan_assembly(plan)
    clear_caches()
    t0 = time.perf_counter()
    report = check_plan(plan, assembly)
    return {"valid": report.valid, "time_s": time.perf_counter() - t0, "plan_status": report.plan_status,
            "max_penetration": report.max_penetration, "problems": report.problems[:2]}


def check_baseline(path: Path, tree: Path, timeout: float) -> dict:
    """The same check by the checker of the tree ``tree``, in a subprocess."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    try:
        run = subprocess.run([sys.executable, __file__, "--worker", str(path)], env=env, capture_output=True,
                             text=True, timeout=timeout, cwd=Path(__file__).parent)
    except subprocess.TimeoutExpired:
        return {"valid": None, "time_s": None, "error": f"not done in {timeout:.0f} s"}
    if run.returncode != 0:
        return {"valid": None, "time_s": None, "error": run.stderr.strip().splitlines()[-1:]}
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plans", nargs="+", type=Path)
    ap.add_argument("--baseline", type=Path, help="a checkout of the tree to compare with")
    ap.add_argument("--timeout", type=float, default=3600.0, help="the baseline's limit per plan [s]")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(check_one(args.plans[0])))
        return 0
    if args.baseline is None:
        ap.error("--baseline DIR is required")
    import asmwarp

    results: dict = {"meta": machine_meta("cpu"), "baseline": str(args.baseline),
                     "this_tree": str(Path(asmwarp.__file__).resolve().parent.parent), "rows": []}
    print(f"{'plan':44s} {'status':9s} {'valid':5s} {'this_s':>8s} {'base_s':>8s} {'ratio':>6s}")
    agree = 0
    for path in args.plans:
        mine = check_one(path)
        base = check_baseline(path, args.baseline.resolve(), args.timeout)
        same = base["valid"] == mine["valid"]
        agree += same
        ratio = base["time_s"] / mine["time_s"] if base.get("time_s") and mine["time_s"] > 0 else None
        results["rows"].append({"plan": str(path), "this": mine, "baseline": base, "agree": same, "ratio": ratio})
        name = str(path)[-44:]
        base_s = f"{base['time_s']:8.1f}" if base.get("time_s") is not None else f"{'-':>8s}"
        print(f"{name:44s} {mine['plan_status']:9s} {str(mine['valid']):5s} {mine['time_s']:8.1f} {base_s} "
              f"{(f'{ratio:6.1f}' if ratio else '     -')}{'' if same else '  VERDICTS DIFFER: ' + str(base)}",
              flush=True)
    timed = [r for r in results["rows"] if r["agree"] and r["ratio"]]
    emit(results, "check.plans", len(args.plans))
    emit(results, "check.verdicts_agree", agree)
    if timed:
        this_s = sum(r["this"]["time_s"] for r in timed)
        base_s = sum(r["baseline"]["time_s"] for r in timed)
        emit(results, "check.this_s", this_s)
        emit(results, "check.baseline_s", base_s)
        emit(results, "check.ratio_total", base_s / this_s)
    if args.out:
        write_doc(args.out, results)
    return 0 if agree == len(args.plans) else 1


if __name__ == "__main__":
    sys.exit(main())
