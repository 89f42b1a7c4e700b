"""Sweep over every real assembly: pre-processing, scene build and one batched planning step.

Run ``python benchmarks/sweep_data.py --help``; benchmarks/README.md says what every metric means.

For every assembly folder under the data root (/work/shared/data: automate, rotational/*,
threaded, multi, furniture), two independent stages, each of which records its exception and
lets the sweep carry on:

  prepare  ``asmwarp.prepare.prepare(src, tmp, PrepareConfig(), allow_open=True)`` into a fresh
           temporary folder (deleted afterwards): ok or the InputError message, parts kept and
           dropped (with the reasons), wall time.
  sim      the *unprepared* assembly, ``load_assembly(src, allow_open=True)``, then
           ``Scene.build`` (cold SDF cache: a fresh temporary ``ASMWARP_CACHE_DIR``) and ONE
           batched planning step (``BatchSim.step``, rotation on, velocities from rest) with one
           world per push: the first part under each of the 6 axis forces (+z, -z, +y, -y, +x,
           -x), every other part under +z; force 100 (SearchConfig.force). Validation: every pose
           is finite and the deepest penetration beyond the pair's dead zone
           (``StepResult.part_excess``) is below the collision margin 0.01 [simulation unit].

Output: flat ``name.metric value`` lines on stdout, a Markdown table, and one JSON file.
"""

from __future__ import annotations

import argparse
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

import report
from report import machine_meta, warm_up, write_doc

T_START = time.perf_counter()

DATA_ROOT = Path(os.environ.get("ASMWARP_DATA", "/work/shared/data"))
FORCE = 100.0
"""Push magnitude, an acceleration [unit/s^2] (SearchConfig.force, paper Table 6)."""
MAX_EXCESS = 0.01
"""Validation: max part_excess after the step < this (SimConfig.collision_margin) [unit]."""
AXIS_FORCES = [("+z", (0, 0, 1)), ("-z", (0, 0, -1)), ("+y", (0, 1, 0)), ("-y", (0, -1, 0)),
               ("+x", (1, 0, 0)), ("-x", (-1, 0, 0))]
"""The official action order; the first part gets all six, the others +z."""
ROTATION = True
"""Bodies of the sweep step may rotate (6-DoF solve)."""

RESULTS: dict[str, object] = {}


def emit(name: str, value) -> None:
    report.emit(RESULTS, name, value)




def assembly_folders(root: Path) -> list[Path]:
    """Every folder with a truth.json or mesh files directly inside it, sorted."""
    from asmwarp.assembly import IGNORED_SUFFIXES

    out = []
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        has_mesh = any(not f.startswith(".") and Path(f).suffix.lower() not in IGNORED_SUFFIXES
                       and Path(f).suffix for f in files)
        if "truth.json" in files or has_mesh:
            out.append(Path(folder))
    return sorted(out)


def short_error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


# ------------------------------------------------------------------------------------------------
# stages
# ------------------------------------------------------------------------------------------------


def _prepare_child(src: str, dst: str, queue) -> None:
    from asmwarp.assembly import InputError
    from asmwarp.config import PrepareConfig
    from asmwarp.prepare import prepare

    try:
        report = prepare(src, dst, PrepareConfig(), allow_open=True)
        queue.put(dict(ok=True, kept=report.kept_ids, dropped=report.dropped, scale=float(report.scale)))
    except InputError as exc:
        queue.put(dict(ok=False, error=str(exc), error_type="InputError"))
    except Exception as exc:  # anything else is a bug to report, not a reason to stop
        queue.put(dict(ok=False, error=short_error(exc), error_type=type(exc).__name__,
                       traceback=traceback.format_exc()))


def stage_prepare(src: Path, timeout: float) -> dict:
    """prepare() in a forked child (the parent only waits, so one core is used), cut after
    ``timeout`` seconds so that one slow assembly cannot stall the sweep."""
    import multiprocessing as mp
    import queue as _queue

    tmp = Path(tempfile.mkdtemp(prefix="sweep_prepare_"))
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    t0 = time.perf_counter()
    proc = ctx.Process(target=_prepare_child, args=(str(src), str(tmp / "out"), q), daemon=True)
    proc.start()
    try:
        rec = q.get(timeout=timeout)
    except _queue.Empty:
        rec = dict(ok=False, error=f"timeout: prepare did not finish in {timeout:g} s", error_type="Timeout")
    rec["time_s"] = time.perf_counter() - t0
    proc.join(5)
    if proc.is_alive():
        proc.kill()
        proc.join()
    shutil.rmtree(tmp, ignore_errors=True)
    return rec


def stage_sim(src: Path, device: str) -> dict:
    from asmwarp.assembly import load_assembly
    from asmwarp.simulation import BatchSim, Scene, WorldSpec

    rec: dict = {"ok": False}
    try:
        t0 = time.perf_counter()
        asm = load_assembly(src, allow_open=True)
        rec["load_s"] = time.perf_counter() - t0
        rec["open_parts"] = [p.id for p in asm.parts if not p.mesh.is_watertight]
        t0 = time.perf_counter()
        scene = Scene.build(asm, device=device)
        rec["setup_s"] = time.perf_counter() - t0
        rec["sdf_s"] = float(scene.timings["sdf_s"])
        rec["sdf_cache_hits"] = int(scene.timings["sdf_cache_hits"])
        rec["scale"] = float(scene.scale)
        rec["contact_points"] = int(sum(len(b.points) for b in scene.bodies))
        rec["sdf_nodes"] = int(sum(b.sdf.values.size for b in scene.bodies))
        off = scene.initial_penetration[~np.eye(scene.nparts, dtype=bool)]
        rec["initial_penetration_max"] = float(off.max()) if off.size else 0.0
        worlds, labels = [], []
        for i, pid in enumerate(scene.part_ids):
            pushes = AXIS_FORCES if i == 0 else AXIS_FORCES[:1]
            for lab, axis in pushes:
                worlds.append(WorldSpec(moving=(i,), force=tuple(FORCE * float(a) for a in axis)))
                labels.append(f"{pid}{lab}")
        t0 = time.perf_counter()
        sim = BatchSim(scene, len(worlds), rotation=ROTATION)
        sim.load(worlds)
        rec["load_worlds_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = sim.step()
        rec["step_s"] = time.perf_counter() - t0
        rec["worlds"] = len(worlds)
        finite = bool(np.all(np.isfinite(res.pos)) and np.all(np.isfinite(res.rot)))
        excess = float(np.max(res.part_excess)) if res.part_excess.size else 0.0
        worst = int(np.argmax(res.part_excess.max(axis=1))) if res.part_excess.size else 0
        rec["finite"] = finite
        rec["max_excess"] = excess
        rec["max_excess_world"] = labels[worst]
        rec["max_penetration"] = float(np.max(res.part_pen)) if res.part_pen.size else 0.0
        rec["world_labels"] = labels
        rec["displacement"] = [float(np.linalg.norm(p)) for p in res.pos]
        rec["contacts"] = [int(c) for c in res.contact_count]
        problems = []
        if not finite:
            problems.append("non-finite pose")
        if not excess < MAX_EXCESS:
            problems.append(f"penetration excess {excess:.3g} >= {MAX_EXCESS} (world {labels[worst]})")
        rec["problems"] = problems
        rec["ok"] = not problems
    except Exception as exc:  # record and carry on
        rec["error"] = short_error(exc)
        rec["traceback"] = traceback.format_exc()
    return rec


# ------------------------------------------------------------------------------------------------



def fmt(x, digits=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def markdown_table(records: list[dict]) -> str:
    lines = ["| assembly | kind | parts | open | prepare | prep [s] | dropped | sim setup [s] | SDF [s] | "
             "step [s] | worlds | max excess | sim ok |", "|" + "---|" * 13]
    for r in records:
        p, s = r["prepare"], r["sim"]
        prep = "skipped" if p.get("skipped") else ("ok" if p.get("ok") else "FAIL")
        dropped = len(p.get("dropped", {})) if p.get("ok") else "-"
        sim_ok = "ok" if s.get("ok") else ("ERROR" if "error" in s else "FAIL")
        lines.append(
            f"| {r['name']} | {r['kind']} | {r['parts']} | {len(s.get('open_parts', [])) if 'open_parts' in s else '-'} | "
            f"{prep} | {fmt(p.get('time_s'))} | {dropped} | {fmt(s.get('setup_s'))} | {fmt(s.get('sdf_s'))} | "
            f"{fmt(s.get('step_s'))} | {s.get('worlds', '-')} | {fmt(s.get('max_excess'))} | {sim_ok} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA_ROOT), help="data root (default /work/shared/data)")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--only", default=None, help="comma-separated globs on 'folder/name' (e.g. 'furniture/*')")
    ap.add_argument("--limit", type=int, default=None, help="at most N assemblies in all")
    ap.add_argument("--skip-prepare", action="store_true")
    ap.add_argument("--prepare-timeout", type=float, default=120.0, help="cut prepare() after this [s] (default 120)")
    ap.add_argument("--prepare-limit", type=int, default=None,
                    help="run prepare() on at most N assemblies of each parent folder (automate, rotational/screw, ...);"
                         " the rest are skipped")
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--out", default="bench_out/sweep_data.json", help="JSON output file")
    args = ap.parse_args(argv)

    root = Path(args.data)
    if not root.is_dir():
        print(f"# {root} is absent: nothing to sweep", flush=True)
        return 0
    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_ERROR"):
        wp.config.log_level = wp.LOG_ERROR
    wp.init()
    wp.get_device(args.device)  # fails early on an unknown device

    folders = assembly_folders(root)
    names = [str(f.relative_to(root)) for f in folders]
    if args.only:
        globs = [g.strip() for g in args.only.split(",") if g.strip()]
        pairs = [(f, n) for f, n in zip(folders, names) if any(fnmatch.fnmatch(n, g) for g in globs)]
        folders, names = [f for f, _ in pairs], [n for _, n in pairs]
    if args.limit is not None:
        folders, names = folders[: args.limit], names[: args.limit]

    cache = Path(tempfile.mkdtemp(prefix="sweep_sdf_"))
    os.environ["ASMWARP_CACHE_DIR"] = str(cache)  # cold: SDF times are build times
    emit("sweep.warmup_s", warm_up(args.device))
    emit("sweep.assemblies", len(folders))
    records = []
    prep_count: dict[str, int] = {}
    try:
        for folder, name in zip(folders, names):
            truth = {}
            try:
                truth = json.loads((folder / "truth.json").read_text())
            except (OSError, ValueError):
                pass
            from asmwarp.assembly import IGNORED_SUFFIXES

            nparts = sum(1 for f in folder.iterdir() if f.is_file() and not f.name.startswith(".")
                         and f.suffix and f.suffix.lower() not in IGNORED_SUFFIXES)
            rec = {"name": name, "path": str(folder), "kind": truth.get("kind", "?"),
                   "rotation": truth.get("rotation"), "parts": nparts}
            top = str(Path(name).parent)  # automate, furniture, rotational/screw, ...
            prep_count[top] = prep_count.get(top, 0) + 1
            skip_prep = args.skip_prepare or (args.prepare_limit is not None and prep_count[top] > args.prepare_limit)
            rec["prepare"] = {"skipped": True} if skip_prep else stage_prepare(folder, args.prepare_timeout)
            rec["sim"] = {"skipped": True} if args.skip_sim else stage_sim(folder, args.device)
            key = "sweep." + name.replace("/", "_")
            p, s = rec["prepare"], rec["sim"]
            if not p.get("skipped"):
                emit(f"{key}.prepare_ok", int(bool(p.get("ok"))))
                emit(f"{key}.prepare_s", p["time_s"])
                if p.get("ok"):
                    emit(f"{key}.prepare_kept", len(p["kept"]))
                    emit(f"{key}.prepare_dropped", len(p["dropped"]))
                else:
                    print(f"# {key} prepare: {p.get('error')}", flush=True)
            if not args.skip_sim:
                for m in ("setup_s", "sdf_s", "step_s", "worlds", "contact_points", "sdf_nodes", "max_excess",
                          "max_penetration", "initial_penetration_max"):
                    if m in s:
                        emit(f"{key}.{m}", s[m])
                if "open_parts" in s:
                    emit(f"{key}.open_parts", len(s["open_parts"]))
                emit(f"{key}.sim_ok", int(bool(s.get("ok"))))
                if not s.get("ok"):
                    print(f"# {key} sim: {s.get('error') or '; '.join(s.get('problems', []))}", flush=True)
            records.append(rec)
    finally:
        shutil.rmtree(cache, ignore_errors=True)

    emit("sweep.prepare_run", sum(not r["prepare"].get("skipped") for r in records))
    emit("sweep.prepare_ok", sum(bool(r["prepare"].get("ok")) for r in records))
    emit("sweep.sim_ok", sum(bool(r["sim"].get("ok")) for r in records))
    emit("sweep.wall_s", time.perf_counter() - T_START)
    table = markdown_table(records)
    print()
    print(table)
    notes = []
    for r in records:
        p, s = r["prepare"], r["sim"]
        if p.get("ok") and p.get("dropped"):
            notes.append(f"- {r['name']} prepare dropped: " + "; ".join(f"{k}: {v}" for k, v in p["dropped"].items()))
        if p.get("ok") is False:
            notes.append(f"- {r['name']} prepare failed: {p.get('error')}")
        if s.get("ok") is False:
            notes.append(f"- {r['name']} sim failed: {s.get('error') or '; '.join(s.get('problems', []))}")
    if notes:
        print("\nNotes:")
        print("\n".join(notes))

    meta = {
        **machine_meta(args.device),
        "argv": sys.argv[1:] if argv is None else list(argv),
        "data_root": str(root),
        "force": FORCE,
        "max_excess": MAX_EXCESS,
        "rotation": ROTATION,
    }
    path = write_doc(args.out, {"meta": meta, "metrics": RESULTS, "records": records, "table": table})
    print(f"# wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
