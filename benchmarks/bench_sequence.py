"""Sequence planning benchmark (paper §6.3, Table 4 layout): time per removed part and success for
random, queue and prog-queue (batched probe, and part by part) on synthetic assemblies of 5, 10,
20 and 50 parts (and ``--lattices``: beam lattices, whose growth exponent of search time
against part count it prints) and on the multi-part assemblies under ../shared/data, each followed by its assembly
paths (Alg. 3; ``assembly_s``, not in ``search_s``) unless ``--no-assemble``.

Every successful sequence is re-checked by the independent checker (``CheckConfig`` with 500
surface samples per part) before it counts; a sequence that fails the check counts as a failure.

    python benchmarks/bench_sequence.py [--device cpu] [--sizes 5,10,20,50] [--lattices 2x5,10x5] [--planners ...]
        [--no-data] [--no-assemble] [--sequence-time 600] [--world-caps 0,96,1024] [--out bench_out/bench_sequence.json]

``--world-caps`` runs every case and planner once per cap on ``SearchConfig.max_worlds`` (0: the
default, ``simulation.default_worlds``: one node's actions on the CPU, ``GPU_WORLDS`` on a GPU),
so that plan time can be read against how many worlds one launch may hold; each row's ``cap_ratio`` is its search time
(sequence and plan frames, without the scene build, whose SDF cache only the first cap finds
cold) over the same case and planner's at the first cap, from the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

import report
from report import machine_meta, warm_up, write_doc

RESULTS: dict = {}
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
PLANNERS = ("prog-queue", "prog-queue/part-by-part", "queue", "random")
PEG_RADIUS = 0.35
PEG_PITCH = 1.2
CLEARANCE = 0.05
"""Synthetic peg board geometry [unit]: peg radius, grid pitch, radial clearance."""


def emit(name: str, value) -> None:
    report.emit(RESULTS, name, value)


def peg_board(parts: int):
    """A base plate with parts - 2 pegs in blind holes under a lid: the lid first, then any peg."""
    from asmwarp.assembly import assembly_from_meshes
    from asmwarp.fixtures import MAX_EDGE

    pegs = parts - 2
    cols = int(np.ceil(np.sqrt(pegs)))
    rows = int(np.ceil(pegs / cols))
    w, d = cols * PEG_PITCH + PEG_PITCH, rows * PEG_PITCH + PEG_PITCH
    base = trimesh.creation.box((w, d, 1.0))
    base.apply_translation((0, 0, -0.5))
    holes, meshes = [], {}
    for k in range(pegs):
        r, c = divmod(k, cols)
        x, y = (c - (cols - 1) / 2) * PEG_PITCH, (r - (rows - 1) / 2) * PEG_PITCH
        hole = trimesh.creation.cylinder(radius=PEG_RADIUS + CLEARANCE, height=0.6, sections=24)
        hole.apply_translation((x, y, -0.3 + 0.01))
        holes.append(hole)
        peg = trimesh.creation.cylinder(radius=PEG_RADIUS, height=1.5, sections=24)
        peg.apply_translation((x, y, -0.6 + CLEARANCE + 0.75))
        meshes[f"peg{k:02d}"] = peg
    base = trimesh.boolean.difference([base] + holes, engine="manifold")
    top = -0.6 + CLEARANCE + 1.5
    lid = trimesh.creation.box((w, d, 0.4))
    lid.apply_translation((0, 0, top + CLEARANCE + 0.2))
    meshes.update(base=base, lid=lid)
    fine = {}
    for pid, m in meshes.items():
        v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, MAX_EDGE)
        fine[pid] = trimesh.Trimesh(v, f)
    return assembly_from_meshes(f"peg_board_{parts}", fine, generator="bench_sequence.peg_board")


def synthetic(sizes: list[int], lattices: list[tuple[int, int]]):
    """Stacks and peg boards of ``sizes`` parts, and ``fixtures.beam_lattice`` of each (layers,
    beams) of ``lattices``: cross-halved beams that come apart only layer by layer."""
    from asmwarp import fixtures

    out = []
    for n in sizes:
        if n <= 10:
            out.append(("stack", f"stack_{n}", fixtures.stack(layers=n)))
        out.append(("peg_board", f"peg_board_{n}", peg_board(n)))
    for layers, beams in lattices:
        out.append(("lattice", f"lattice_{layers}x{beams}", fixtures.beam_lattice(layers=layers, beams=beams)))
    return out


def growth_exponent(rows: list[dict], kind: str, key: str = "search_s") -> float | None:
    """k of ``key`` ~ parts^k, least squares on the logs over the successful rows of ``kind``
    (None with fewer than two sizes)."""
    ok = [(r["parts"], r[key]) for r in rows if r["kind"] == kind and r["success"] and r[key] > 0]
    if len({p for p, _ in ok}) < 2:
        return None
    parts, cost = np.log([p for p, _ in ok]), np.log([c for _, c in ok])
    return float(np.polyfit(parts, cost, 1)[0])


def data_cases():
    from asmwarp.assembly import InputError, load_assembly

    out = []
    for folder in sorted([*DATA.glob("multi/*"), *DATA.glob("furniture/*")]):
        try:
            out.append((folder.parent.name, folder.name, load_assembly(folder, allow_open=True)))
        except InputError as exc:
            print(f"# skip {folder}: {exc}")
    return out


def run(asm, planner: str, cap: int, args) -> dict:
    from asmwarp.check import check_plan
    from asmwarp.config import CheckConfig, PlanConfig, SearchConfig, SequenceConfig
    from asmwarp.sequence import plan_sequence, sequence_plan
    from asmwarp.simulation import Scene
    from asmwarp.status import PLAN_OK_STATUSES

    name, batched = planner.split("/")[0], not planner.endswith("part-by-part")
    t0 = time.perf_counter()
    scene = Scene.build(asm, device=args.device)
    t_build = time.perf_counter() - t0
    seq = SequenceConfig(path_time=args.path_time, sequence_time=args.sequence_time, batched_probe=batched)
    config = PlanConfig(search=SearchConfig(max_worlds=cap or None))
    result = plan_sequence(asm, seq_planner=name, seq=seq, config=config, rng=np.random.default_rng(args.seed),
                           device=args.device, scene=scene)
    plan = sequence_plan(asm, result, config=config, seed=args.seed, device=args.device, scene=scene,
                         assemble=not args.no_assemble)
    t_plan = time.perf_counter() - t0
    # Algorithm 3's share: the plan's time is the sequence's plus the assembly paths'
    t_assembly = plan["time_s"] - result.time_s
    valid = None
    if result.steps:
        valid = check_plan(plan, asm, CheckConfig()).valid
    removed = len(result.steps)
    return {
        "planner": planner, "world_cap": cap, "status": result.status, "valid": valid,
        "success": plan["status"] in PLAN_OK_STATUSES and bool(valid), "parts": len(asm.parts), "removed": removed,
        "total_s": t_plan, "setup_s": t_build, "search_s": t_plan - t_build - t_assembly, "sequence_s": result.time_s,
        "assembly_s": t_assembly,
        "per_part_s": t_plan / max(removed, 1), "attempts": result.attempts, "probes": result.probes,
        "sim_steps": result.sim_steps, "order": result.order, "remaining": result.remaining,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="5,10,20,50", help="synthetic assembly sizes [parts]")
    ap.add_argument("--lattices", default="", help="beam lattices as LAYERSxBEAMS, comma-separated (e.g. 2x5,10x5,20x5)")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--no-data", action="store_true", help="skip ../shared/data multi-part assemblies")
    ap.add_argument("--path-time", type=float, default=120.0, help="[s] per path (paper: 120)")
    ap.add_argument("--sequence-time", type=float, default=600.0, help="[s] per sequence (paper: 7200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-assemble", action="store_true", help="skip the assembly paths (Alg. 3) after each sequence")
    ap.add_argument("--world-caps", default="0", help="SearchConfig.max_worlds values, 0 = default (e.g. 0,12,96,1024)")
    ap.add_argument("--out", default="bench_out/bench_sequence.json")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR
    emit("sequence.warmup_s", warm_up(args.device))
    lattices = [tuple(int(v) for v in item.split("x")) for item in args.lattices.split(",") if item]
    cases = synthetic([int(s) for s in args.sizes.split(",") if s], lattices)
    if not args.no_data and DATA.is_dir():
        cases += data_cases()
    caps = [int(c) for c in args.world_caps.split(",") if c]
    rows = []
    refused = []
    from asmwarp.assembly import InputError
    from asmwarp.overlap import refuse_overlaps
    from asmwarp.simulation import Scene

    for kind, label, asm in cases:
        # fill the SDF cache first, so that no planner or cap pays the cold grid build in its total;
        # an assembly the planner refuses (overlapping parts, say) is recorded, and the run goes on
        try:
            refuse_overlaps(Scene.build(asm, device=args.device))
        except InputError as exc:
            print(f"# refused {label}: {exc}")
            refused.append({"case": label, "kind": kind, "reason": str(exc)})
            emit(f"sequence.{label}.refused", 1)
            continue
        for planner in args.planners.split(","):
            first = None
            for cap in caps:
                rec = {"case": label, "kind": kind, **run(asm, planner, cap, args)}
                first = first or rec
                rec["cap_ratio"] = rec["search_s"] / first["search_s"]
                rows.append(rec)
                key = f"sequence.{label}.{planner.replace('/', '_')}" + (f".cap{cap}" if len(caps) > 1 else "")
                for m in ("total_s", "search_s", "assembly_s", "per_part_s", "removed", "attempts", "probes", "sim_steps", "cap_ratio"):
                    emit(f"{key}.{m}", rec[m])
                emit(f"{key}.success", int(rec["success"]))
    print("\n| assembly | parts | planner | world cap | success | removed | total [s] | assembly paths [s] | "
          "per removed part [s] | search vs first cap | attempts | probes |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['parts']} | {r['planner']} | {r['world_cap'] or 'default'} | "
              f"{'yes' if r['success'] else 'NO'} | {r['removed']} | {r['total_s']:.1f} | {r['assembly_s']:.2f} | {r['per_part_s']:.2f} | "
              f"{r['cap_ratio']:.2f} | {r['attempts']} | {r['probes']} |")

    for kind in sorted({r["kind"] for r in rows}):
        exponent = growth_exponent(rows, kind)
        if exponent is not None:
            emit(f"sequence.{kind}.search_s_exponent", exponent)
            print(f"# {kind}: search time grows as parts^{exponent:.2f} (the bar: at most 2)")
    out = Path(args.out)
    write_doc(out, {"meta": machine_meta(args.device), "metrics": RESULTS, "records": rows, "refused": refused})
    print(f"# wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
