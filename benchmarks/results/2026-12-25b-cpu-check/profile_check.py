"""One two-part task on the CPU profiled: its search (with the strict gate's check of each
candidate) under cProfile, then the independent check of its plan with cold and warm caches.

Usage: python profile_check.py ASSEMBLY_FOLDER...
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time

import numpy as np
import warp as wp

from asmwarp.assembly import load_assembly
from asmwarp.check import check_plan, clear_caches
from asmwarp.config import PlanConfig
from asmwarp.disassembly import plan_part_removal, removal_plan
from asmwarp.simulation import Scene

PROFILE_LINES = 25
"""Functions listed, by cumulative time."""


def main() -> None:
    wp.config.log_level = wp.LOG_ERROR
    profile = cProfile.Profile()
    for folder in sys.argv[1:]:
        assembly = load_assembly(folder)
        scene = Scene.build(assembly, device="cpu")
        clear_caches()
        profile.enable()
        step = plan_part_removal(assembly, assembly.part_ids[1], rng=np.random.default_rng(0), scene=scene)
        profile.disable()
        plan = removal_plan(assembly, [step], planner="bfs", config=PlanConfig(), seed=0, device="cpu", time_s=0)
        clear_caches()
        t0 = time.perf_counter()
        report = check_plan(plan, assembly)
        print("check cold", time.perf_counter() - t0, report.valid, step.status, step.rejected_candidates)
        t0 = time.perf_counter()
        check_plan(plan, assembly)
        print("check warm", time.perf_counter() - t0)
    pstats.Stats(profile).sort_stats("cumulative").print_stats(PROFILE_LINES)


if __name__ == "__main__":
    main()
