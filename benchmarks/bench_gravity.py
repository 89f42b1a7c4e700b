"""Gravity-aware sequences against today's gravity-free ones (issue 34): how many steps of each
would fall, and what the stability check costs batched against one stand at a time.

For every product:

1. the gravity-free plan (``asmwarp plan``'s default, the paper's prog-queue); each of its
   removals leaves parts behind, and that stand is simulated with nothing held, the product as
   assembled (``GravityConfig.up`` up) on a ground under its lowest point. A step whose stand
   does not hold *would fall*: the plan says nothing of holding.
2. the gravity-aware plan (``plan --gravity``) of the same product; the independent check
   simulates each of its stands again at ``GravityConfig.check_dt``; a step it rejects falls.
3. the gravity-aware plan's stands, timed as one batch (one launch) and one launch each, after
   checking that both give the same verdicts and displacements (under the load of ``--jobs``).

First, with nothing else running, ``--timing`` product's every held set of up to two parts, as
``least_held`` batches them, is timed the same way: the time per stability evaluation batched
against one at a time.

Only disassembly is planned (``assemble`` off): the assembly paths from start poses (Alg. 3) do
not change with gravity, and the stands are the same. Rows go to ``results.csv`` and the whole
run with its machine to ``bench_gravity.json`` under ``--out``.

    python benchmarks/bench_gravity.py --out benchmarks/results/DIR --device cpu \\
        [--assemblies builtin:counterweight ../shared/data/multi/beam_assembly ...] [--dataset DIR]
        [--path-time 60] [--sequence-time 1800] [--jobs 1] [--timing builtin:counterweight]
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import multiprocessing
import time
from pathlib import Path

import numpy as np

import report
from report import machine_meta, warm_up, write_doc

COLUMNS = ["product", "parts", "free_status", "free_valid", "free_steps", "free_falling", "gravity_status",
           "gravity_valid", "gravity_steps", "gravity_falling", "max_grippers", "held_steps", "free_s", "gravity_s",
           "stands", "batched_s", "one_at_a_time_s", "one_at_a_time_over_batched", "same_verdicts", "error"]


def _load(source: str):
    from asmwarp.assembly import load_assembly
    from asmwarp.fixtures import builtin_assembly

    return builtin_assembly(source) if source.startswith("builtin:") else load_assembly(source, allow_open=True)


def _remainders(plan: dict, ids: list[str]) -> list[tuple[int, ...]]:
    """The parts each removal of a plan leaves, as scene indices."""
    gone: set[str] = set()
    out = []
    for step in plan["disassembly"]:
        if step["status"] not in ("success", "already_free"):
            break
        gone |= set(step["parts"])
        out.append(tuple(i for i, p in enumerate(ids) if p not in gone))
    return out


def _gravity_stands(plan: dict, scene, base: str | None) -> list:
    """The stands a gravity-aware plan claims (its removals' and the finished product's)."""
    from asmwarp.stability import Stand

    ids = scene.part_ids
    out = []
    records = [(r, s["stability"]) for r, s in zip(_remainders(plan, ids), plan["disassembly"])]
    records.append((tuple(range(len(ids))), plan["gravity"]["final"]))
    for present, record in records:
        held = [ids.index(p) for p in record["held"]] + ([ids.index(base)] if base else [])
        out.append(Stand(present, tuple(sorted(held)), np.asarray(record["ground_pose"])[:3, :3]))
    return out


def run_one(source: str, args) -> dict:
    from asmwarp.config import GravityConfig, PlanConfig, SequenceConfig, SimConfig
    from asmwarp.gravity_sequence import plan_gravity
    from asmwarp.sequence import plan_assembly
    from asmwarp.simulation import Scene
    from asmwarp.stability import Stand, Stander, up_rotation

    asm = _load(source)
    config, gravity = PlanConfig(sim=SimConfig(cpu_threads=args.cpu_threads)), GravityConfig()
    scene = Scene.build(asm, sim=config.sim, device=args.device)
    seq = SequenceConfig(path_time=args.path_time, sequence_time=args.sequence_time)
    row = {"product": source, "parts": len(asm.parts)}
    t0 = time.perf_counter()
    free = plan_assembly(asm, config=config, seq=seq, rng=np.random.default_rng(0), seed=0, scene=scene,
                         assemble=False)
    row["free_s"] = time.perf_counter() - t0
    stander = Stander(scene, gravity, judge=True)  # the judge's limit, as the check uses
    rests = _remainders(free, scene.part_ids)
    seen = stander.settle([Stand(r, (), up_rotation(gravity.up)) for r in rests])
    row.update(free_status=free["status"], free_valid=bool((free.get("check") or {}).get("valid", False)),
               free_steps=len(rests), free_falling=sum(not s.stable for s in seen))
    base = asm.meta.get("gravity", {}).get("base")
    t0 = time.perf_counter()
    plan = plan_gravity(asm, scene=scene, config=config, seq=seq, gravity=gravity, rotation=False,
                        rng=np.random.default_rng(0), seed=0, base_part=base, assemble=False)
    row["gravity_s"] = time.perf_counter() - t0
    valid = bool((plan.get("check") or {}).get("valid", False))
    problems = (plan.get("check") or {}).get("problems", [])
    row.update(gravity_status=plan["status"], gravity_valid=valid, gravity_steps=len(plan["disassembly"]),
               gravity_falling=sum("does not stand" in p for p in problems), max_grippers=plan.get("max_grippers"),
               held_steps=sum(bool(s["stability"]["held"]) for s in plan["disassembly"]))
    if plan["status"] == "success":
        row.update(_timing(stander, _gravity_stands(plan, scene, base)))
    return row


def _timing(stander, stands: list) -> dict:
    """The stands settled in one batch and one at a time: seconds of each, and whether both gave
    the same displacements and verdicts."""
    t0 = time.perf_counter()
    batch = stander.settle(stands)
    batched = time.perf_counter() - t0
    t0 = time.perf_counter()
    alone = [stander.settle([s])[0] for s in stands]
    single = time.perf_counter() - t0
    same = all(a.moved == b.moved and a.fallen == b.fallen for a, b in zip(batch, alone))
    return {"stands": len(stands), "batched_s": batched, "one_at_a_time_s": single,
            "one_at_a_time_over_batched": single / batched if batched > 0 else None, "same_verdicts": same}


def _run_safe(job: tuple) -> dict:
    """``run_one`` of (source, args); a product's failure is its row's, the run goes on."""
    source, args = job
    try:
        return run_one(source, args)
    except Exception as exc:
        return {"product": source, "error": f"{type(exc).__name__}: {exc}"}


def timing(source: str, device: str) -> dict:
    """Every held set of at most two parts of ``source``, as assembled, timed as one batch and one
    stand at a time (``_timing``), after a first batch that loads the kernel."""
    from asmwarp.config import GravityConfig
    from asmwarp.simulation import Scene
    from asmwarp.stability import Stand, Stander, up_rotation

    scene = Scene.build(_load(source), device=device)
    stander = Stander(scene)
    every = tuple(range(scene.nparts))
    stands = [Stand(every, held, up_rotation(GravityConfig().up)) for k in range(3)
              for held in itertools.combinations(every, k)]
    stander.settle(stands[:1])
    return {"product": source, "parts": scene.nparts, **_timing(stander, stands)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--assemblies", nargs="*", default=[], help="assembly folders, files or builtin:NAME")
    ap.add_argument("--dataset", type=Path, default=None, help="also every item folder of a generated dataset")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--path-time", type=float, default=60.0)
    ap.add_argument("--sequence-time", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, required=True, help="folder for results.csv and bench_gravity.json")
    ap.add_argument("--jobs", type=int, default=1, help="products planned at once, one process each")
    ap.add_argument("--cpu-threads", type=int, default=0, help="SimConfig.cpu_threads of each product (0: every core)")
    ap.add_argument("--only", default=None, help="only the dataset items whose folder name contains this")
    ap.add_argument("--timing", default=None, help="the product whose held sets are timed batched against one at a time")
    args = ap.parse_args(argv)
    sources = list(args.assemblies)
    if args.dataset is not None:
        sources += sorted(str(p.parent) for p in args.dataset.rglob("truth.json")
                          if args.only is None or args.only in p.parent.name)
    results: dict = {"meta": machine_meta(args.device), "args": {k: str(v) for k, v in vars(args).items()}}
    results["meta"]["warm_up_s"] = warm_up(args.device)
    rows: list[dict] = []
    args.out.mkdir(parents=True, exist_ok=True)
    if args.timing:  # first, with nothing else running
        results["timing"] = timing(args.timing, args.device)
        print(f"timing {results['timing']}", flush=True)
    jobs = [(source, args) for source in sources]
    with multiprocessing.get_context("spawn").Pool(max(1, args.jobs)) as pool:
        for row in pool.imap_unordered(_run_safe, jobs):  # as each ends: a run cut short keeps them
            rows.append(row)
            print(" ".join(f"{k}={row.get(k)}" for k in COLUMNS if k in row), flush=True)
            _write(args.out, rows, results)
    ok = [r for r in rows if r.get("gravity_status") == "success"]
    report.emit(results, "products", len(rows))
    report.emit(results, "gravity_planned_and_valid", sum(bool(r["gravity_valid"]) for r in ok))
    report.emit(results, "free_steps_falling", sum(r.get("free_falling", 0) for r in rows))
    report.emit(results, "gravity_steps_falling", sum(r.get("gravity_falling", 0) for r in rows))
    rows.sort(key=lambda r: r["product"])
    _write(args.out, rows, results)
    return 0


def _write(out: Path, rows: list[dict], results: dict) -> None:
    from asmwarp.io import atomic_write_bytes

    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(out / "results.csv", text.getvalue().encode())
    write_doc(out / "bench_gravity.json", {**results, "rows": rows})


if __name__ == "__main__":
    raise SystemExit(main())
