"""What the strict check costs, and what the planner's dead zone does to it.

For each built-in fixture given (default: the randomly rotated peg in a hole and washer on a
shaft, whose surfaces lie askew to the SDF grids) and each ``SimConfig.dead_zone_fraction``
given (default 0, the default now, and 0.5, the old one), one BFS plan on the CPU, seed 0: the
plan's wall time (which includes the planner's own strict re-check of its candidates), the
candidates it refused, and a fresh strict check (``asmwarp.check.check_plan`` with the geometry
and step caches cleared first, so that it is timed whole): its verdict, time, poses checked and
the deepest true penetration along the path in simulation units. A row counts only when the
plan succeeded and its check is valid; any other row is printed as such.

Usage: python benchmarks/bench_strict.py [--dead-zones 0,0.5] [--out results.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from report import emit, machine_meta, warm_up, write_doc

FIXTURES = {"rotated_peg": ("peg_in_hole", "peg"), "rotated_washer": ("washer_on_shaft", "washer")}
"""Name -> (fixture maker, moving part); each is turned by ``fixtures.rotated`` with seed 7."""
ROTATION_SEED = 7
"""The random rotation of the fixtures (tests/test_plan.py's)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dead-zones", default="0,0.5", help="SimConfig.dead_zone_fraction values")
    parser.add_argument("--max-time", type=float, default=120.0, help="path budget [s]")
    parser.add_argument("--out", default=None, help="JSON file to write")
    args = parser.parse_args()

    from asmwarp import check, fixtures
    from asmwarp.config import PlanConfig, SearchConfig, SimConfig
    from asmwarp.disassembly import plan_part_removal, removal_plan
    from asmwarp.simulation import Scene

    results: dict = {}
    warm_up("cpu")
    for name, (maker, part) in FIXTURES.items():
        for dz in (float(x) for x in args.dead_zones.split(",")):
            asm = fixtures.rotated(getattr(fixtures, maker)(), np.random.default_rng(ROTATION_SEED))
            sim = SimConfig(dead_zone_fraction=dz)
            config = PlanConfig(sim=sim, search=SearchConfig(max_time=args.max_time))
            scene = Scene.build(asm, sim=sim, device="cpu")
            t0 = time.perf_counter()
            result = plan_part_removal(asm, part, rng=np.random.default_rng(0), device="cpu", scene=scene, config=config)
            plan_s = time.perf_counter() - t0
            plan = removal_plan(asm, [result], planner="bfs", config=config, seed=0, device="cpu", time_s=plan_s,
                                scene=scene)
            check.clear_caches()
            t0 = time.perf_counter()
            rep = check.check_plan(plan, asm)
            check_s = time.perf_counter() - t0
            key = f"{name}.dz{dz:g}"
            emit(results, f"{key}.status", result.status.value)
            emit(results, f"{key}.valid", bool(rep.valid))
            emit(results, f"{key}.counted", bool(result.success and rep.valid))
            emit(results, f"{key}.plan_s", plan_s)
            emit(results, f"{key}.rejected", result.rejected)
            emit(results, f"{key}.frames", len(result.frames))
            emit(results, f"{key}.check_s", check_s)
            emit(results, f"{key}.poses_checked", sum(s.poses_checked for s in rep.steps))
            emit(results, f"{key}.true_penetration_sim", rep.max_penetration / rep.units_per_sim_unit)
    if args.out:
        doc = {"benchmark": "bench_strict", "machine": machine_meta("cpu"), "argv": vars(args), "results": results}
        print(f"wrote {write_doc(args.out, doc)}")


if __name__ == "__main__":
    main()
