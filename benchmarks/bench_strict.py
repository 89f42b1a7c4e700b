"""What the strict check costs, and what the planner's contact rules do to it.

For each built-in fixture given (default: the randomly rotated peg in a hole and washer on a
shaft, whose surfaces lie askew to the SDF grids, and the twist lock, whose key turns into its
stop) and each variant of ``SimConfig`` given (``--variants``: ``;``-separated lists of
``field=value``; default: the defaults, the old dead zone of half the margin, and contact
points 0.5 apart everywhere with no contact skin), one BFS plan on the CPU, seed 0: the plan's
wall time (which includes the planner's own strict re-check of its candidates), the candidates
it refused, the contact points, and a fresh strict check (``asmwarp.check.check_plan`` with the
geometry and step caches cleared first, so that it is timed whole): its verdict, time, poses
checked and the deepest true penetration along the path in simulation units. A row counts only
when the plan succeeded and its check is valid; any other row is printed as such.

With ``--folders FOLDER:PART ...``, also assembly folders (meshes that are not watertight
accepted), each with its moving part, planned with torques.

Usage: python benchmarks/bench_strict.py [--fixtures rotated_peg,twist_lock] [--folders DIR:PART ...]
[--variants "default;dead_zone_fraction=0"] [--out results.json]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from report import emit, machine_meta, warm_up, write_doc

FIXTURES = {"rotated_peg": ("peg_in_hole", "peg", True, False), "rotated_washer": ("washer_on_shaft", "washer", True, False),
            "twist_lock": ("twist_lock", "key", False, True)}
"""Name -> (fixture maker, moving part, turned by ``fixtures.rotated`` with seed 7, torques)."""
VARIANTS = "default;dead_zone_fraction=0;contact_edge=0.5,contact_skin=0"
"""The default ``--variants``: the defaults, no dead zone (the paper's penalty), and neither the dense contact
band nor the skin."""
ROTATION_SEED = 7
"""The random rotation of the fixtures (tests/test_plan.py's)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fixtures", default=",".join(FIXTURES), help=f"of {', '.join(FIXTURES)}; '' for none")
    parser.add_argument("--folders", nargs="*", default=[], metavar="FOLDER:PART",
                        help="also assembly folders, each with its moving part, planned with torques")
    parser.add_argument("--variants", default=VARIANTS,
                        help="';'-separated SimConfig overrides, each 'default' or field=value[,field=value]")
    parser.add_argument("--max-time", type=float, default=120.0, help="path budget [s]")
    parser.add_argument("--out", default=None, help="JSON file to write")
    args = parser.parse_args()

    from asmwarp import check, fixtures
    from asmwarp.assembly import load_assembly
    from asmwarp.config import PlanConfig, SearchConfig, SimConfig
    from asmwarp.disassembly import plan_part_removal, removal_plan
    from asmwarp.simulation import Scene

    results: dict = {}
    warm_up("cpu")
    cases = []  # (name, assembly maker, moving part, torques)
    for name in filter(None, args.fixtures.split(",")):
        maker, part, turned, rotation = FIXTURES[name]
        make = getattr(fixtures, maker)
        cases.append((name, (lambda m=make, t=turned: fixtures.rotated(m(), np.random.default_rng(ROTATION_SEED))
                             if t else m()), part, rotation))
    for item in args.folders:
        folder, part = item.rsplit(":", 1)
        cases.append((Path(folder).name, lambda f=folder: load_assembly(f, allow_open=True), part, True))
    for name, make, part, rotation in cases:
        for variant in args.variants.split(";"):
            overrides = {} if variant == "default" else {
                k: float(v) for k, v in (item.split("=") for item in variant.split(","))}
            asm = make()
            sim = SimConfig(**overrides)
            config = PlanConfig(sim=sim, search=SearchConfig(max_time=args.max_time))
            scene = Scene.build(asm, sim=sim, device="cpu")
            t0 = time.perf_counter()
            result = plan_part_removal(asm, part, rotation=rotation, rng=np.random.default_rng(0), device="cpu",
                                       scene=scene, config=config)
            plan_s = time.perf_counter() - t0
            plan = removal_plan(asm, [result], planner="bfs", config=config, seed=0, device="cpu", time_s=plan_s,
                                scene=scene)
            check.clear_caches()
            t0 = time.perf_counter()
            rep = check.check_plan(plan, asm)
            check_s = time.perf_counter() - t0
            key = f"{name}.{variant}"
            emit(results, f"{key}.points", int(scene.model.point_pos.shape[0]))
            emit(results, f"{key}.actions", ",".join(a["label"] for a in result.actions))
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
