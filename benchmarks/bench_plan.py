"""Benchmark of two-part path planning end to end: scene build (SDFs) + search, cold and warm cache.

Run ``python benchmarks/bench_plan.py --help``; benchmarks/README.md says what every metric means.

Every case is declared as data (``BUILTIN_CASES``, ``DATA_GROUPS``). A case is planned with a
cold SDF cache (``ASMWARP_CACHE_DIR`` pointed at a fresh, empty temporary folder) and then again
with that cache warm; the assembly is re-loaded for every run so that no mesh property cached by
trimesh carries over. Every plan that reports success is re-checked with the independent checker
(``asmwarp.check.check_plan`` with the strict defaults ``CheckConfig()``, exact mesh distances)
and only counts as a success when the check is valid. The search is deterministic, so the warm
run usually returns the cold run's plan frame for frame; when the plans' sha256 digests agree
the cold run's check applies unchanged and is not repeated (``check_reused_from``: "cold").

Timings per run (wall clock, seconds):
  build_s   Scene.build: normalisation, subdivision, mass properties, SDF grids, initial
            penetrations (``scene.timings["build_s"]``);
  sdf_s     the SDF part of it (``scene.timings["sdf_s"]``: grid build, or cache read when warm);
  search_s  plan_part_removal with the built scene: RemovalProblem setup + the planner;
  total_s   build_s + search_s, the end-to-end plan time the issue compares with the official
            code's 13-67 s per two-part case (assembly loading and the check are not in it;
            they are reported as load_s and check_s).
Python start-up, ``import warp`` and loading the compiled kernels happen once per process and
are outside every case (a warm-up scene is built and stepped first; reported as startup_s).

Output: flat ``name.metric value`` lines on stdout, a Markdown table, and one JSON file.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from asmwarp.config import CheckConfig

import report
from report import git_commit, machine_meta, plan_digest, warm_up, write_doc

T_START = time.perf_counter()

DATA_ROOT = Path(os.environ.get("ASMWARP_DATA", "/work/shared/data"))
"""The real assemblies (see /work/shared/data/README.md)."""

OFFICIAL_S = {"peg_in_hole": 33.0, "washer_on_shaft": 13.0, "l_channel": 67.0}
"""The official code's plan time per two-part case [s], as quoted in the issue."""
TARGET_SPEEDUP = 10.0
"""The issue's target: at least this many times faster end to end, warm and cold."""
SEED = 0
"""Planner seed (BK-RRT's samples; BFS uses none)."""
ROTATED_SEED = 7
"""Seed of the random rotation of ``peg_in_hole_rotated``."""

# ------------------------------------------------------------------------------------------------
# cases, declared as data
# ------------------------------------------------------------------------------------------------

BUILTIN_CASES = [
    # name, fixture (asmwarp.fixtures.BUILTIN key), moving part, rotation (12 actions), planners
    {"name": "peg_in_hole", "fixture": "peg_in_hole", "part": "peg", "rotation": False,
     "planners": ["bfs", "bk-rrt"]},
    {"name": "l_channel", "fixture": "l_channel", "part": "slider", "rotation": False,
     "planners": ["bfs", "bk-rrt"]},
    {"name": "washer_on_shaft", "fixture": "washer_on_shaft", "part": "washer", "rotation": False,
     "planners": ["bfs", "bk-rrt"]},
    {"name": "bolt_and_nut", "fixture": "bolt_and_nut", "part": "nut", "rotation": True,
     "planners": ["bfs", "bk-rrt"]},
    # fixtures.rotated(peg_in_hole(), default_rng(ROTATED_SEED)): the hole axis points anywhere,
    # so no single axis force is along it; 6 force actions
    {"name": "peg_in_hole_rotated", "fixture": "peg_in_hole", "rotated_seed": ROTATED_SEED, "part": "peg",
     "rotation": False, "planners": ["bfs", "bk-rrt"]},
]

DATA_GROUPS = [
    # folder under DATA_ROOT, case-name prefix, rotation (12 actions), default moving part,
    # whether it runs by default (else only with --rotational-all)
    {"group": "automate", "folder": "automate", "rotation": False, "default_part": "plug", "default": True},
    {"group": "screw", "folder": "rotational/screw", "rotation": True, "default_part": None, "default": True},
    {"group": "general", "folder": "rotational/general", "rotation": True, "default_part": None, "default": False},
    {"group": "puzzle", "folder": "rotational/puzzle", "rotation": True, "default_part": None, "default": False},
]
DATA_PLANNERS = ["bfs"]


def builtin_assembly(case: dict):
    from asmwarp import fixtures

    asm = fixtures.builtin(case["fixture"])
    if "rotated_seed" in case:
        asm = fixtures.rotated(asm, np.random.default_rng(case["rotated_seed"]))
    asm.meta["builtin"] = case["fixture"]
    return asm


def data_cases(groups: list[dict]) -> list[dict]:
    """One case per two-part assembly folder of the selected groups (sorted by folder name)."""
    out = []
    for g in groups:
        root = DATA_ROOT / g["folder"]
        if not root.is_dir():
            continue
        for folder in sorted(p for p in root.iterdir() if p.is_dir()):
            truth = {}
            if (folder / "truth.json").exists():
                truth = json.loads((folder / "truth.json").read_text())
            first = truth.get("removable_first") or []
            part = first[0] if first else g["default_part"]
            out.append({"name": f"{g['group']}_{folder.name}", "group": g["group"], "path": str(folder),
                        "part": part, "rotation": bool(truth.get("rotation", g["rotation"])),
                        "planners": list(DATA_PLANNERS), "truth": truth})
    return out


# ------------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------------

RESULTS: dict[str, object] = {}
GIT: dict = {}


def emit(name: str, value) -> None:
    report.emit(RESULTS, name, value)






# ------------------------------------------------------------------------------------------------
# one run
# ------------------------------------------------------------------------------------------------


def load_case(case: dict):
    """(assembly, open part ids)."""
    from asmwarp.assembly import load_assembly

    if "path" in case:
        asm = load_assembly(case["path"], allow_open=True)
    else:
        asm = builtin_assembly(case)
    open_parts = [p.id for p in asm.parts if not p.mesh.is_watertight]
    return asm, open_parts


def failure_reason(result, report) -> str:
    """Why a run did not count as a success."""
    if result is None:
        return "no result"
    if not result.success:
        blocking = {k: v for k, v in result.blocking.items() if v}
        free = [k for k, v in result.blocking.items() if not v]
        why = f"{result.status.value} after {result.time_s:.1f} s, {result.nodes_expanded} nodes, depth reached {result.depth_reached}"
        if blocking:
            parts = sorted({p for v in blocking.values() for p in v})
            why += f"; blocked by {', '.join(parts)} in {len(blocking)}/{len(result.blocking)} root pushes"
        if free:
            why += f"; unblocked root pushes: {', '.join(free)}"
        return why
    if report is not None and not report.get("check_valid", True):
        return "check failed: " + "; ".join(report.get("check_problems", [])[:2])
    return ""


def run_case(case: dict, planner: str, cache: str, cache_dir: Path, args, reuse: dict | None = None) -> dict:
    """Plan one case once with the SDF cache in ``cache_dir``, check it, and return the record."""
    from asmwarp.check import check_plan
    from asmwarp.config import CheckConfig, PlanConfig
    from asmwarp.disassembly import plan_part_removal, removal_plan
    from asmwarp.simulation import Scene

    os.environ["ASMWARP_CACHE_DIR"] = str(cache_dir)
    rec: dict = {"case": case["name"], "planner": planner, "cache": cache, "part": case["part"],
                 "rotation": case["rotation"], "actions": 12 if case["rotation"] else 6,
                 "max_time": args.max_time}
    if "path" in case:
        rec["path"] = case["path"]
    result = report = None
    try:
        t0 = time.perf_counter()
        asm, open_parts = load_case(case)
        rec["load_s"] = time.perf_counter() - t0
        rec["parts"] = asm.part_ids
        rec["open_parts"] = open_parts
        if case["part"] not in asm.part_ids:
            raise KeyError(f"moving part {case['part']!r} not in {asm.part_ids}")
        config = PlanConfig()
        t0 = time.perf_counter()
        scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=args.device)
        t1 = time.perf_counter()
        result = plan_part_removal(asm, case["part"], rotation=case["rotation"], planner=planner, config=config,
                                   rng=np.random.default_rng(SEED), device=args.device, scene=scene,
                                   max_time=args.max_time)
        t2 = time.perf_counter()
        plan = removal_plan(asm, [result], planner=planner, config=config, seed=SEED, device=args.device,
                            time_s=t2 - t0, scene=scene)
        rec.update(
            build_s=t1 - t0, sdf_s=float(scene.timings["sdf_s"]), sdf_cache_hits=int(scene.timings["sdf_cache_hits"]),
            search_s=t2 - t1, total_s=t2 - t0, status=result.status.value, depth=result.depth,
            action_labels=[a.get("label", "?") for a in result.actions], nodes_expanded=result.nodes_expanded,
            sim_steps=result.sim_steps, max_penetration=result.max_penetration,
            max_penetration_sim=result.max_penetration * scene.scale, scale=scene.scale,
            contact_points=int(sum(len(b.points) for b in scene.bodies)),
            sdf_nodes=int(sum(b.sdf.values.size for b in scene.bodies)),
            depth_reached=result.depth_reached,
            blocking=result.blocking,
        )
        digest = plan_digest(plan)
        rec["plan_sha256"] = digest
        if result.success:
            if reuse is not None and reuse.get("plan_sha256") == digest and reuse.get("check_valid") is not None:
                # the same plan, frame for frame, as the run before it (the search is
                # deterministic): its check applies unchanged, so it is not repeated
                rec["check_reused_from"] = reuse["cache"]
                for k in ("check_valid", "check_max_penetration", "check_problems"):
                    rec[k] = reuse[k]
            else:
                t3 = time.perf_counter()
                report = check_plan(plan, asm, CheckConfig())
                rec["check_s"] = time.perf_counter() - t3
                rec["check_valid"] = bool(report.valid)
                rec["check_max_penetration"] = float(report.max_penetration)
                rec["check_problems"] = list(report.problems)
        else:
            rec["check_valid"] = None
        rec["success"] = bool(result.success and rec["check_valid"])
        rec["reason"] = "" if rec["success"] else failure_reason(result, rec)
        if args.plans_dir:
            from asmwarp.io import atomic_write_json

            atomic_write_json(Path(args.plans_dir) / f"{case['name']}.{planner}.{cache}.json", plan)
    except Exception as exc:  # one broken case must not end the benchmark
        rec["success"] = False
        rec["status"] = "error"
        rec["reason"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    return rec


def emit_record(rec: dict) -> None:
    key = f"plan.{rec['case']}.{rec['planner']}.{rec['cache']}"
    for m in ("total_s", "build_s", "sdf_s", "search_s", "load_s", "check_s", "nodes_expanded", "sim_steps",
              "depth", "max_penetration", "max_penetration_sim", "sdf_cache_hits"):
        if m in rec:
            emit(f"{key}.{m}", rec[m])
    emit(f"{key}.status", rec.get("status", "error"))
    if rec.get("check_valid") is not None:
        emit(f"{key}.check_valid", int(rec["check_valid"]))
    emit(f"{key}.success", int(rec["success"]))
    base = rec["case"]
    if base in OFFICIAL_S and "total_s" in rec:
        emit(f"{key}.speedup_vs_official", OFFICIAL_S[base] / rec["total_s"])
    if rec.get("reason"):
        print(f"# {key}: {rec['reason']}", flush=True)


# ------------------------------------------------------------------------------------------------
# warm-up and summary
# ------------------------------------------------------------------------------------------------



def fmt(x, digits=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1000 else f"{x:.0f}"
    return str(x)


def compress(labels: list[str]) -> str:
    """'+x,+z' or 'random x14': runs of one label are counted."""
    out: list[list] = []
    for lab in labels:
        if out and out[-1][0] == lab:
            out[-1][1] += 1
        else:
            out.append([lab, 1])
    return ",".join(lab if n == 1 else f"{lab} x{n}" for lab, n in out)


def markdown_table(records: list[dict]) -> str:
    head = ("| case | planner | cache | total [s] | SDF [s] | search [s] | nodes | sim steps | actions | "
            "max pen [sim unit] | check | success | vs official |")
    lines = [head, "|" + "---|" * 13]
    for r in records:
        check = {True: "valid", False: "INVALID", None: "-"}[r.get("check_valid")]
        if r.get("check_reused_from"):
            check += " (=cold)"
        off = OFFICIAL_S.get(r["case"])
        ratio = f"{off / r['total_s']:.1f}x" if off and "total_s" in r else ""
        labels = compress(r.get("action_labels", [])) if r.get("status") in ("success", "already_free") else ""
        lines.append(
            f"| {r['case']} | {r['planner']} | {r['cache']} | {fmt(r.get('total_s'))} | {fmt(r.get('sdf_s'))} | "
            f"{fmt(r.get('search_s'))} | {fmt(r.get('nodes_expanded'))} | {fmt(r.get('sim_steps'))} | {labels} | "
            f"{fmt(r.get('max_penetration_sim'))} | {check} | {'yes' if r['success'] else 'NO'} | {ratio} |"
        )
    return "\n".join(lines)


def summary(records: list[dict]) -> dict:
    out = {}
    for planner in sorted({r["planner"] for r in records}):
        for cache in ("cold", "warm"):
            rs = [r for r in records if r["planner"] == planner and r["cache"] == cache]
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            tot = [r["total_s"] for r in ok]
            key = f"summary.{planner}.{cache}"
            emit(f"{key}.cases", len(rs))
            emit(f"{key}.successes", len(ok))
            if tot:
                emit(f"{key}.total_s_median_success", float(np.median(tot)))
                emit(f"{key}.total_s_max_success", float(np.max(tot)))
            out[key] = {"cases": len(rs), "successes": len(ok)}
    for name, off in OFFICIAL_S.items():
        for cache in ("cold", "warm"):
            r = next((r for r in records if r["case"] == name and r["planner"] == "bfs" and r["cache"] == cache), None)
            if r is not None and "total_s" in r:
                sp = off / r["total_s"]
                emit(f"target.{name}.{cache}.speedup", sp)
                emit(f"target.{name}.{cache}.met", int(r["success"] and sp >= TARGET_SPEEDUP))
    return out


# ------------------------------------------------------------------------------------------------


def write_json(args, records: list[dict], *, partial: bool, summ: dict | None = None, table: str | None = None) -> Path:
    """The JSON file; rewritten after every record (``partial``: true) so a killed run keeps its data."""
    meta = {
        **machine_meta(args.device),
        "partial": partial,
        "git": GIT,
        "argv": sys.argv[1:],
        "max_time": args.max_time,
        "check_config": dataclasses.asdict(CheckConfig()),
        "official_s": OFFICIAL_S,
        "target_speedup": TARGET_SPEEDUP,
        "seed": SEED,
        "rotated_seed": ROTATED_SEED,
        "data_root": str(DATA_ROOT),
    }
    return write_doc(args.out, {"meta": meta, "metrics": RESULTS, "summary": summ, "records": records,
                                "table": table})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-time", type=float, default=60.0, help="search budget per path [s] (default 60)")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--only", default=None,
                    help="comma-separated globs on case names (e.g. 'peg*,automate_0001*'); default all")
    ap.add_argument("--limit", type=int, default=None,
                    help="at most N assemblies from each data group (automate, screw, ...); built-ins are kept")
    ap.add_argument("--rotational-all", action="store_true", help="also rotational/general and rotational/puzzle")
    ap.add_argument("--no-builtins", action="store_true", help="skip the built-in assemblies")
    ap.add_argument("--no-data", action="store_true", help="skip the real assemblies")
    ap.add_argument("--planners", default=None, help="restrict to these planners (comma-separated)")
    ap.add_argument("--caches", default="cold,warm", help="cold, warm or both (default cold,warm)")
    ap.add_argument("--plans-dir", default=None, help="also write every plan file here")
    ap.add_argument("--out", default="bench_out/bench_plan.json", help="JSON output file")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_ERROR"):
        wp.config.log_level = wp.LOG_ERROR
    wp.init()
    wp.get_device(args.device)  # fails early on an unknown device

    cases = [] if args.no_builtins else [dict(c) for c in BUILTIN_CASES]
    groups = [g for g in DATA_GROUPS if g["default"] or args.rotational_all]
    dcases = [] if args.no_data else data_cases(groups)
    if args.only:
        globs = [g.strip() for g in args.only.split(",") if g.strip()]
        keep = lambda c: any(fnmatch.fnmatch(c["name"], g) for g in globs)  # noqa: E731
        cases = [c for c in cases if keep(c)]
        dcases = [c for c in dcases if keep(c)]
    if args.limit is not None:
        limited = []
        for g in groups:
            limited += [c for c in dcases if c["group"] == g["group"]][: args.limit]
        dcases = limited
    cases += dcases
    planners_wanted = None if args.planners is None else {p.strip() for p in args.planners.split(",")}
    caches = [c.strip() for c in args.caches.split(",") if c.strip()]
    if not DATA_ROOT.is_dir():
        print(f"# {DATA_ROOT} is absent: only built-in cases", flush=True)

    GIT.update(git_commit())
    emit("plan.startup_s", time.perf_counter() - T_START)
    emit("plan.warmup_s", warm_up(args.device))
    emit("plan.cases", len(cases))
    records = []
    tmp_root = Path(tempfile.mkdtemp(prefix="bench_plan_sdf_"))
    try:
        for case in cases:
            for planner in case["planners"]:
                if planners_wanted is not None and planner not in planners_wanted:
                    continue
                cache_dir = tmp_root / f"{case['name']}.{planner}"  # fresh and empty: a cold cache
                prev = None
                for cache in caches:
                    if cache == "warm" and "cold" not in caches:
                        run_case(case, planner, "prime", cache_dir, args)  # fill the cache first
                    rec = run_case(case, planner, cache, cache_dir, args, reuse=prev)
                    if cache == "cold" and rec.get("sdf_cache_hits"):
                        rec["reason"] = (rec.get("reason", "") + " (cold run hit the cache!)").strip()
                    emit_record(rec)
                    records.append(rec)
                    prev = rec
                    write_json(args, records, partial=True)
                shutil.rmtree(cache_dir, ignore_errors=True)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)

    summ = summary(records)
    table = markdown_table(records)
    print()
    print("Checked with check_plan(CheckConfig()); max pen = the planner's "
          "deepest SDF penetration along the path, simulation units (10-unit box).")
    print(table)
    fails = [r for r in records if not r["success"]]
    if fails:
        print("\nFailures:")
        for r in fails:
            print(f"- {r['case']} {r['planner']} {r['cache']}: {r['reason']}")
    opened = sorted({r["case"]: r["open_parts"] for r in records if r.get("open_parts")}.items())
    if opened:
        print("\nLoaded with open (not watertight) parts: "
              + ", ".join(f"{c} ({'+'.join(p)})" for c, p in opened))
    emit("plan.wall_s", time.perf_counter() - T_START)

    path = write_json(args, records, partial=False, summ=summ, table=table)
    print(f"# wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
