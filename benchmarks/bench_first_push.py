"""Why a search is exhausted at once: every first push of every part of an assembly, measured.

For each assembly folder given, each part as the moving one against all the others, and each of
the 12 actions (6 forces, 6 torques), one planning step from the assembled state on the CPU: the
step's progress along its action as a fraction of free flight (the BFS stall test ends a first
push below ``SearchConfig.stall_ratio``), the saved states a planner keeps (the impact cut), and
the deepest excess of a point over its limit. Also how many contact points overlap another part
at rest, and how deep (the per-point limits hold each of them there), and each part's grid: how
many times its cells were halved, its error where other parts' contacts read it
(``asmwarp.sdf.grid_error``) and its nodes. With ``--paper-cells`` as well, everything again
with the paper's cells for every part (``SdfConfig.max_error`` = inf), under keys prefixed
``paper.``. Not a timing: it checks nothing and times nothing.

Usage: python benchmarks/bench_first_push.py FOLDER [FOLDER ...] [--allow-open] [--paper-cells]
[--out results.json]
"""

from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import numpy as np

from report import emit, machine_meta, write_doc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", help="assembly folders")
    parser.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight")
    parser.add_argument("--paper-cells", action="store_true",
                        help="also measure with the paper's cells for every part (no refinement)")
    parser.add_argument("--out", default=None, help="JSON file to write")
    args = parser.parse_args()

    from asmwarp.actions import action_set
    from asmwarp.assembly import load_assembly
    from asmwarp.config import SdfConfig, SearchConfig, SimConfig
    from asmwarp.search import IDENTITY_QUAT, RemovalProblem
    from asmwarp.simulation import BatchSim, Scene

    results: dict = {}
    search = SearchConfig()
    variants = [("", SdfConfig())] + ([("paper.", SdfConfig(max_error=math.inf))] if args.paper_cells else [])
    for (prefix, sdf), folder in itertools.product(variants, args.folders):
        name = prefix + Path(folder).name
        asm = load_assembly(folder, allow_open=args.allow_open)
        scene = Scene.build(asm, sim=SimConfig(), sdf=sdf, device="cpu")
        for b in scene.bodies:
            emit(results, f"{name}.{b.id}.grid_refined", b.sdf_fit.refine)
            emit(results, f"{name}.{b.id}.grid_error", b.sdf_fit.error)
            emit(results, f"{name}.{b.id}.grid_nodes", int(b.sdf.values.size))
        rest = scene.model.point_rest_depth.numpy()
        skin = scene.sim.contact_skin
        emit(results, f"{name}.points", int(len(rest)))
        emit(results, f"{name}.points_overlapping_at_rest", int(np.sum(rest > skin)))
        emit(results, f"{name}.deepest_rest_overlap", float(max(rest.max() - skin, 0.0)))
        actions = action_set(search, rotation=True)
        for part in range(scene.nparts):
            problem = RemovalProblem(scene, (part,), (), search, rotation=True)
            sim = BatchSim(scene, len(actions), rotation=True)
            sim.load([problem.spec(np.zeros(3), IDENTITY_QUAT, a) for a in actions])
            step = sim.step()
            moved = [problem.progress(a, np.zeros(3), IDENTITY_QUAT, step.pos[k], step.rot[k] / np.linalg.norm(step.rot[k]))
                     for k, a in enumerate(actions)]
            key = f"{name}.{scene.part_ids[part]}"
            emit(results, f"{key}.best_progress", float(max(moved)))
            emit(results, f"{key}.first_pushes_past_stall", int(sum(m >= search.stall_ratio for m in moved)))
            emit(results, f"{key}.kept_states_min", int(min(step.kept_states(k, problem.overshoot_limit)
                                                        for k in range(len(actions)))))
            emit(results, f"{key}.deepest_excess", float(step.traj_excess.max()))
    if args.out:
        doc = {"benchmark": "bench_first_push", "machine": machine_meta("cpu"), "argv": vars(args), "results": results}
        print(f"wrote {write_doc(args.out, doc)}")


if __name__ == "__main__":
    main()
