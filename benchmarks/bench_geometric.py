"""Benchmark of the geometric baselines (paper App. C) on the built-in two-part assemblies.

Run ``python benchmarks/bench_geometric.py --help``.

Cases and planners are declared as data (``CASES``, ``PLANNERS``). Before anything is timed each
case is validated: its scene is built, its assembled state must be valid for the collision
kernel (``kernels/collide.py``), with a penetration equal to the scene's initial one, and not
already disassembled; a failure prints ``VALIDATION FAILED: ...`` and exits with status 2.
Then every planner plans every case once per seed, on one prebuilt scene, and every plan that
reports success is re-checked by the independent checker (``CheckConfig()``, the strict defaults,
exact mesh distances); it counts as a success only when the check is valid.

Timings (wall clock, seconds): ``search_s``, plan_part_removal with the built scene (problem
setup and the planner, so OMPL's random goal draw too); ``check_s``, the check. The hot kernel
is timed apart: ``collide.<case>.states_per_s``, poses checked per second by one launch of
``pose_penetration`` over a straight line of ``KERNEL_STATES`` states out of the assembled state.

OMPL seeds its generator once per process (``asmwarp.ompl_planners.seed_ompl``), so the OMPL
planners' runs depend on what ran before them in the process; T-RRT and MV+T-RRT depend on the
seed only.

Output: flat ``name.metric value`` lines on stdout, a Markdown table, and one JSON file.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from asmwarp.config import CheckConfig

import report
from report import machine_meta, warm_up, write_doc

CASES = [
    # name (asmwarp.fixtures.BUILTIN key), moving part, rotation
    {"name": "peg_in_hole", "part": "peg", "rotation": False},
    {"name": "l_channel", "part": "slider", "rotation": False},
    {"name": "washer_on_shaft", "part": "washer", "rotation": False},
]
PLANNERS = ["rrt", "rrt-connect", "birrt", "trrt", "matevec-trrt"]
KERNEL_STATES = 1000
"""States in the kernel-rate launch [-]."""
KERNEL_REPEATS = 5
"""Timed launches of the kernel-rate measurement; the median is reported [-]."""
INITIAL_TOLERANCE = 1e-6
"""The collider's penetration at the assembled state and the scene's initial penetration agree
to this [unit] (the same points and grids)."""

RESULTS: dict[str, object] = {}


def emit(name: str, value) -> None:
    report.emit(RESULTS, name, value)


def validate(case: dict, asm, scene) -> str | None:
    """Why the case cannot be benchmarked, or None."""
    from asmwarp.config import SearchConfig
    from asmwarp.geometric import Collider
    from asmwarp.search import IDENTITY_QUAT, RemovalProblem

    moving = asm.index(case["part"])
    problem = RemovalProblem(scene, (moving,), (), SearchConfig(), rotation=case["rotation"])
    if problem.separated(np.eye(4)):
        return f"{case['name']}: {case['part']} is already disassembled"
    collider = Collider(problem)
    start = np.zeros((1, 3)), IDENTITY_QUAT[None]
    if collider.valid_prefix(*start) != 1:
        return f"{case['name']}: the assembled state collides"
    pen = collider.penetration(*start)[0]
    initial = scene.initial_penetration[moving]
    fixed = list(problem.fixed)
    if np.max(np.abs(pen[fixed] - np.maximum(initial[fixed], 0.0))) > INITIAL_TOLERANCE:
        return f"{case['name']}: kernel penetration {pen[fixed]} != initial {initial[fixed]}"
    return None


def kernel_rate(case: dict, asm, scene) -> float:
    """Poses per second of one ``pose_penetration`` launch over a line of KERNEL_STATES states."""
    import warp as wp

    from asmwarp.config import SearchConfig
    from asmwarp.geometric import Collider
    from asmwarp.search import RemovalProblem

    problem = RemovalProblem(scene, (asm.index(case["part"]),), (), SearchConfig(), rotation=case["rotation"])
    collider = Collider(problem)
    pos = np.zeros((KERNEL_STATES, 3))
    pos[:, 2] = np.linspace(0.0, 1.0, KERNEL_STATES)
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (KERNEL_STATES, 1))
    collider.penetration(pos, rot)  # loads the module
    times = []
    for _ in range(KERNEL_REPEATS):
        wp.synchronize_device(scene.device)
        t0 = time.perf_counter()
        collider.penetration(pos, rot)
        times.append(time.perf_counter() - t0)
    return KERNEL_STATES / float(np.median(times))


def run(case: dict, asm, scene, planner: str, seed: int, args) -> dict:
    from asmwarp.check import check_plan
    from asmwarp.config import CheckConfig, PlanConfig
    from asmwarp.disassembly import plan_part_removal, removal_plan

    t0 = time.perf_counter()
    result = plan_part_removal(asm, case["part"], rotation=case["rotation"], planner=planner,
                               rng=np.random.default_rng(seed), device=args.device, scene=scene,
                               max_time=args.max_time)
    search_s = time.perf_counter() - t0
    rec = {"case": case["name"], "planner": planner, "seed": seed, "status": result.status.value,
           "search_s": search_s, "depth": result.depth, "frames": len(result.frames),
           "nodes_expanded": result.nodes_expanded, "max_penetration": result.max_penetration,
           "check_valid": None, "check_s": 0.0}
    if result.success:
        plan = removal_plan(asm, [result], planner=planner, config=PlanConfig(), seed=seed, device=args.device,
                            time_s=result.time_s, scene=scene)
        t0 = time.perf_counter()
        rec["check_valid"] = check_plan(plan, asm, CheckConfig()).valid
        rec["check_s"] = time.perf_counter() - t0
    rec["success"] = bool(result.success and rec["check_valid"])
    key = f"{case['name']}.{planner}.seed{seed}"
    for m in ("search_s", "check_s", "depth", "nodes_expanded"):
        emit(f"{key}.{m}", rec[m])
    emit(f"{key}.status", rec["status"])
    emit(f"{key}.success", int(rec["success"]))
    return rec


def markdown_table(records: list[dict]) -> str:
    lines = ["| case | planner | seed | status | search [s] | segments | check |", "|---|---|---|---|---|---|---|"]
    for r in records:
        check = "-" if r["check_valid"] is None else ("valid" if r["check_valid"] else "INVALID")
        lines.append(f"| {r['case']} | {r['planner']} | {r['seed']} | {r['status']} | {r['search_s']:.2f} "
                     f"| {r['depth']} | {check} |")
    return "\n".join(lines)


def write_json(args, records: list[dict], table: str | None, *, partial: bool) -> Path:
    """The JSON file; rewritten after every record (``partial``: true) so a killed run keeps its data."""
    meta = {
        **machine_meta(args.device),
        "partial": partial,
        "argv": sys.argv[1:],
        "max_time": args.max_time,
        "check_config": dataclasses.asdict(CheckConfig()),
        "kernel_states": KERNEL_STATES,
    }
    return write_doc(args.out, {"meta": meta, "metrics": RESULTS, "records": records, "table": table})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-time", type=float, default=60.0, help="search budget per path [s] (default 60)")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--seeds", default="0", help="comma-separated planner seeds (default 0)")
    ap.add_argument("--cases", default=",".join(c["name"] for c in CASES), help="comma-separated case names")
    ap.add_argument("--planners", default=",".join(PLANNERS), help="comma-separated planners")
    ap.add_argument("--out", default="bench_out/bench_geometric.json", help="JSON output file")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    wp.init()
    wp.get_device(args.device)  # fails early on an unknown device

    from asmwarp import fixtures
    from asmwarp.simulation import Scene

    names = args.cases.split(",")
    cases = [c for c in CASES if c["name"] in names]
    planners = args.planners.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    emit("startup_s", warm_up(args.device))
    scenes = {}
    for case in cases:
        asm = fixtures.builtin(case["name"])
        asm.meta["builtin"] = case["name"]
        scene = Scene.build(asm, device=args.device)
        why = validate(case, asm, scene)
        if why:
            print(f"VALIDATION FAILED: {why}", flush=True)
            return 2
        scenes[case["name"]] = (asm, scene)
        emit(f"collide.{case['name']}.states_per_s", kernel_rate(case, asm, scene))
    records = []
    for case in cases:
        asm, scene = scenes[case["name"]]
        for planner in planners:
            for seed in seeds:
                records.append(run(case, asm, scene, planner, seed, args))
                write_json(args, records, None, partial=True)
    table = markdown_table(records)
    print(table)
    path = write_json(args, records, table, partial=False)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
