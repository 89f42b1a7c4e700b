"""The ``asmwarp`` command line. Each subcommand mirrors a library function.

Exit codes: 0 success, 1 a plan or check that did not succeed, 2 bad input (the message names
the file and the reason, and nothing is written).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from asmwarp.assembly import InputError
from asmwarp.live import LiveLine
from asmwarp.parts import BUILTIN_PREFIX

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
ASSEMBLY_HELP = ("assembly folder (one mesh per part), a USD or STEP file (every Mesh or solid is a part), "
                 "or builtin:NAME")

OPTIONAL_EXTRAS = (("step", "cascadio", "STEP input"), ("ray", "ray", "asmwarp bench --executor ray"))
"""(extra, the distribution it installs, what it enables) for each of pyproject's optional
dependencies that change what the command can do (the test and notebook extras only serve
development)."""
MIB = 2**20
"""Bytes per MiB, the unit of the sizes printed."""

EPILOG = """units: lengths are the input assembly's own units unless a flag says 'simulation units'
(the assembly normalised into a 10-unit cube); times are seconds; forces in simulation units.
examples:
  asmwarp demo
  asmwarp plan-path builtin:peg_in_hole --part peg --out plan.json && asmwarp check plan.json
  asmwarp prepare raw_assembly/ prepared/
"""


def _load(spec: str, *, allow_open: bool, units: str | None = None):
    """An assembly from a folder or 'builtin:NAME'; ``units`` names the length unit of an input
    that names none (``--units``), recorded in its meta and so in the plan."""
    asm = _read(spec, allow_open=allow_open)
    if units is not None:
        from asmwarp.parts import LENGTH_UNITS

        if units not in LENGTH_UNITS:
            raise InputError(f"--units {units}", f"is not a length unit (have: {', '.join(LENGTH_UNITS)})")
        said = asm.meta.get("meters_per_unit")
        if said is not None and abs(float(said) - LENGTH_UNITS[units]) > 1e-9 * LENGTH_UNITS[units]:
            raise InputError(f"--units {units}", f"{spec} says its unit is {asm.meta.get('units', said)} ({said} m)")
        asm.meta.update(units=units, meters_per_unit=LENGTH_UNITS[units])
    return asm


def _read(spec: str, *, allow_open: bool):
    from asmwarp.assembly import load_assembly

    if spec.startswith(BUILTIN_PREFIX):
        from asmwarp.fixtures import builtin_assembly

        return builtin_assembly(spec)
    return load_assembly(spec, allow_open=allow_open)


def _device(arg: str | None) -> str:
    from asmwarp.simulation import resolve_device

    return resolve_device(arg)


def _plan_config(args, seq=None):
    """(PlanConfig, SequenceConfig or None): a command's arguments with its ``--set`` items
    applied, to ``seq`` too where the command plans a sequence (``apply_overrides``)."""
    from asmwarp.config import PlanConfig, SearchConfig, SimConfig, apply_overrides

    threads = getattr(args, "cpu_threads", None)
    if threads is not None and threads < 0:
        raise InputError(f"--cpu-threads {threads}", "must be 0 (every core) or a positive thread count")
    sim_changes = {"cpu_threads": threads, "grid_precision": getattr(args, "grid_precision", None)}
    sim = SimConfig(**{k: v for k, v in sim_changes.items() if v is not None})
    search = SearchConfig()
    changes = {}
    if getattr(args, "max_time", None) is not None:
        changes["max_time"] = args.max_time
    if getattr(args, "max_depth", None) is not None:
        changes["max_depth"] = args.max_depth
    if getattr(args, "max_worlds", None) is not None:
        changes["max_worlds"] = args.max_worlds
    if getattr(args, "strict", False):
        changes["disassembled"] = "strict"
    config = PlanConfig(sim=sim, search=search.replace(**changes))
    try:
        return apply_overrides(getattr(args, "set", ()), config, seq)
    except ValueError as exc:
        raise InputError("--set", str(exc)) from None


def cmd_plan_path(args) -> int:
    from asmwarp.disassembly import plan_part_removal, removal_plan
    from asmwarp.io import atomic_write_json
    from asmwarp.simulation import Scene

    t0 = time.perf_counter()
    _check_usd_out(args.usd)
    asm = _load(args.assembly, allow_open=args.allow_open, units=args.units)
    for pid in args.part:
        if pid not in asm.part_ids:
            raise InputError(args.assembly, f"has no part {pid!r} (parts: {', '.join(asm.part_ids)})")
    device = _device(args.device)
    config, _ = _plan_config(args)
    scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=device)
    with LiveLine(config.search.max_time, enabled=not args.quiet) as live:
        doing = f"searching {'+'.join(args.part)} ({args.planner}{', with torques' if args.rotation else ''})"
        live.update(doing)
        result = plan_part_removal(asm, args.part, rotation=args.rotation, planner=args.planner, config=config,
                                   rng=np.random.default_rng(args.seed), device=device, scene=scene,
                                   progress=lambda news: live.update(f"{doing}: {news}"))
    plan = removal_plan(asm, [result], planner=args.planner, config=config, seed=args.seed, device=device,
                        time_s=time.perf_counter() - t0, scene=scene)
    atomic_write_json(args.out, plan)
    _export_usd(plan, asm, args.usd)
    print(f"{plan['status']}: {'+'.join(result.parts)} in {result.depth} action(s) "
          f"[{', '.join(a.get('label', '?') for a in result.actions)}], {result.nodes_expanded} nodes, "
          f"{result.sim_steps} planning steps, max penetration {result.max_penetration:.3g}, "
          f"{plan['time_s']:.2f} s (setup {scene.timings['build_s']:.2f} s) -> {args.out}")
    if not result.success:
        print(f"  blocking parts per action: {json.dumps(result.blocking)}")
    _print_input_notes(plan)
    return EXIT_OK if result.success else EXIT_FAILED


def _print_input_notes(plan: dict) -> None:
    """Name the rigid groups (``sequence.rigid_groups``), the solids whose open seams were closed
    (``assembly.repaired``) and the pairs that overlap at rest (``overlaps_at_rest``), and what
    was done about each."""
    for group in (plan.get("sequence") or {}).get("rigid_groups", []):
        print(f"  rigid: {group['name']} = {'+'.join(group['parts'])}, moved as one body ({group['why']})")
    for fix in plan["assembly"].get("repaired", []):
        print(f"  repaired: {fix['instance']} [{fix['product']}]: {fix['merged_vertices']} seam vertices within "
              f"{fix['tolerance']:.3g} (input units) merged, watertight")
    for pair in plan.get("overlaps_at_rest", []):
        a, b = pair["parts"]
        print(f"  overlap at rest: {a} and {b} by {pair['depth']:.3g} (input units); kept as drawn, no push "
              "deepens any of its points")


def cmd_plan(args) -> int:
    from asmwarp.check import OK_STATUSES
    from asmwarp.config import SequenceConfig
    from asmwarp.io import atomic_write_json
    from asmwarp.sequence import plan_assembly
    from asmwarp.simulation import Scene

    _check_usd_out(args.usd)
    asm = _load(args.assembly, allow_open=args.allow_open, units=args.units)
    device = _device(args.device)
    args.max_time = args.path_time  # a two-part assembly is one path search
    config, seq = _plan_config(args, SequenceConfig(
        path_time=args.path_time, sequence_time=args.sequence_time, batched_probe=not args.no_batched_probe,
        keep_base=not args.all_move, queue_order=args.queue_order, interlock=args.interlock,
        interlock_time=args.interlock_time))
    start = None
    if args.start_poses:
        from asmwarp.reverse import read_start_poses

        start = read_start_poses(args.start_poses)
    scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=device)
    budget = seq.sequence_time if len(asm.parts) > 2 else args.path_time
    with LiveLine(budget, enabled=not args.quiet) as live:
        live.update(f"planning {len(asm.parts)} parts")
        plan = plan_assembly(asm, planner=args.planner, seq_planner=args.seq_planner, rotation=args.rotation,
                             config=config, seq=seq, rng=np.random.default_rng(args.seed), seed=args.seed,
                             device=device, scene=scene, assemble=not args.no_assembly, start_poses=start,
                             progress=live.update, rigid=args.rigid)
    atomic_write_json(args.out, plan)
    _export_usd(plan, asm, args.usd)
    removed = [pid for s in plan["disassembly"] if s["status"] in OK_STATUSES for pid in s["parts"]]
    print(f"{plan['status']}: removed {len(removed)} of {len(asm.parts)} parts in {plan['time_s']:.2f} s "
          f"({plan['planner']}) -> {args.out}")
    seq_info = plan.get("sequence")
    if seq_info is not None:
        steps = ["+".join(s["parts"]) for s in plan["disassembly"] if s["status"] in OK_STATUSES]
        print(f"  order: {' -> '.join(steps)}; left: {', '.join(seq_info['remaining'])} "
              f"({seq_info['attempts']} path searches, {seq_info['probes']} batched probes)")
        for pid, why in seq_info["reasons"].items():
            print(f"  {pid}: {why}")
        for cycle in seq_info.get("blocking_cycles", []) if plan["status"] != "success" else []:
            print(f"  blocking cycle: {', '.join(cycle)} (each held by the others; no group of them came out)")
    else:
        step = plan["disassembly"][0]
        print(f"  {'+'.join(step['parts'])}: {step['status']} in {step['depth']} action(s) "
              f"[{', '.join(a.get('label', '?') for a in step['actions'])}]")
        if step.get("blocking"):
            print(f"  blocking parts per action: {json.dumps(step['blocking'])}")
    _print_input_notes(plan)
    for step in plan.get("assembly_steps", []):
        if step["status"] != "success":
            why = step.get("reason") or "no collision-free path from its start pose"
            print(f"  assembly step {'+'.join(step['parts'])} {step['status']}: {why}")
    if plan.get("check") and not plan["check"]["valid"]:
        print("  the claimed success failed the strict check: " + "; ".join(plan["check"]["problems"]))
    return EXIT_OK if plan["status"] == "success" else EXIT_FAILED


def cmd_bench(args) -> int:
    from asmwarp.bench import run_bench
    from asmwarp.config import BenchConfig

    seeds = _int_list(args.seeds, "--seeds")
    budgets = {"two_part_time": args.two_part_time, "rotational_time": args.rotational_time,
               "sequence_time": args.sequence_time, "path_time": args.path_time}
    config = BenchConfig(**{k: v for k, v in budgets.items() if v is not None})
    # a Ray cluster's GPUs may not be on this machine: its tasks check the device where they run
    device = (args.device or "cpu") if args.executor == "ray" else _device(args.device)
    summary = run_bench(args.dataset, args.log_dir, planner=args.planner, seq_planner=args.seq_planner,
                        rotation=args.rotation, seeds=seeds, max_time=args.max_time, device=device,
                        workers=args.workers, executor=args.executor, ray_address=args.ray_address,
                        progress=not args.no_progress, allow_open=args.allow_open, config=config,
                        grid_precision=args.grid_precision, redo_errors=args.redo_errors, overrides=args.set)
    print(f"{summary.total} task(s): {summary.ran} run now, {summary.skipped} already done; "
          f"{summary.succeeded} succeeded (plan checked), {summary.errors} raised; {summary.time_s:.1f} s "
          f"-> {args.log_dir}")
    return EXIT_OK


def cmd_report(args) -> int:
    from asmwarp.report import write_report

    written = write_report(args.log_dir, args.out)
    print(f"{len(written)} file(s) -> {written[0].parent}: {', '.join(p.name for p in written)}")
    return EXIT_OK


def _int_list(text: str, flag: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise InputError(f"{flag} {text}", "must be comma-separated integers, for example 0,1,2") from exc
    if not values:
        raise InputError(f"{flag} {text}", "names no value")
    return values


def _check_usd_out(path: str | None) -> None:
    """Refuse a --usd file name USD cannot write before any planning time is spent."""
    if path is not None:
        from asmwarp.usd_export import check_usd_path

        check_usd_path(path)


def _export_usd(plan: dict, asm, path: str | None) -> None:
    """Write ``plan`` as USD to ``path`` (both time ranges) when --usd asked for it."""
    if path is not None:
        from asmwarp.usd_export import export_usd

        print(f"USD -> {export_usd(plan, asm, path)}")


def cmd_export_usd(args) -> int:
    from asmwarp.check import load_plan_assembly
    from asmwarp.io import read_plan
    from asmwarp.usd_export import check_usd_path, export_usd

    check_usd_path(args.out)
    plan = read_plan(args.plan)
    asm = load_plan_assembly(plan, args.assembly)
    out = export_usd(plan, asm, args.out, order=args.order, meters_per_unit=args.meters_per_unit)
    steps = len(plan.get("disassembly", [])) + len(plan.get("assembly_steps", []))
    print(f"{plan['status']} plan of {asm.name!r}: {len(asm.parts)} parts, {steps} step(s), order {args.order} "
          f"-> {out}")
    return EXIT_OK


def cmd_render(args) -> int:
    from asmwarp.render import RenderConfig, render_exploded, render_plan_gif, render_plan_sheet

    changes = {}
    if args.size is not None:
        changes.update(panel_width=args.size[0], panel_height=args.size[1])
    if args.columns is not None:
        changes["sheet_columns"] = args.columns
    if args.explode is not None:
        changes["explode_factor"] = args.explode
    try:
        config = RenderConfig(**changes)
    except ValueError as exc:
        raise InputError("render options", str(exc)) from exc
    device = _device(args.device)
    source = Path(args.source)
    if source.suffix.lower() == ".json" and source.is_file():
        from asmwarp.check import load_plan_assembly
        from asmwarp.io import read_plan

        asm = load_plan_assembly(read_plan(source), args.assembly)
        out = render_plan_sheet(source, asm, args.out, phase=args.phase, config=config, device=device)
        print(f"{args.phase} steps -> {out}")
        if args.gif:
            print(f"animation -> {render_plan_gif(source, asm, args.gif, phase=args.phase, config=config, device=device)}")
        return EXIT_OK
    if args.gif:
        raise InputError(args.source, "--gif animates a plan; an assembly gets an exploded view only")
    asm = _load(args.source, allow_open=args.allow_open)
    print(f"exploded view of {asm.name!r} ({len(asm.parts)} parts) -> "
          f"{render_exploded(asm, args.out, config=config, device=device)}")
    return EXIT_OK


def cmd_instructions(args) -> int:
    from asmwarp.instructions import run_cli

    return run_cli(args)


def cmd_check(args) -> int:
    from asmwarp.check import check_plan, load_plan_assembly
    from asmwarp.io import read_plan

    plan = read_plan(args.plan)
    asm = load_plan_assembly(plan, args.assembly)
    report = check_plan(plan, asm)
    print(report.format())
    return EXIT_OK if report.valid else EXIT_FAILED


def cmd_prepare(args) -> int:
    from asmwarp.config import PrepareConfig
    from asmwarp.prepare import prepare

    config = PrepareConfig(
        check_watertight=not args.no_watertight, remove_duplicates=not args.no_duplicates,
        check_overlap=not args.no_overlap, check_thin=not args.no_thin,
        keep_connected=not args.no_connected, normalize=not args.no_normalize,
        subdivide=not args.no_subdivide,
    )
    report = prepare(args.src, args.dst, config, allow_open=args.allow_open)
    print(report.format())
    return EXIT_OK


def cmd_simulate(args) -> int:
    from asmwarp.simulation import BatchSim, Scene, WorldSpec

    asm = _load(args.assembly, allow_open=args.allow_open)
    if args.part not in asm.part_ids:
        raise InputError(args.assembly, f"has no part {args.part!r} (parts: {', '.join(asm.part_ids)})")
    device = _device(args.device)
    config, _ = _plan_config(args)
    scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=device)
    _print_scene(scene)
    moving = (asm.index(args.part),)
    rotation = any(abs(t) > 0 for t in args.torque)
    sim = BatchSim(scene, 1, rotation=rotation)
    sim.load([WorldSpec(moving=moving, force=tuple(args.force), torque=tuple(args.torque))])
    t = time.perf_counter()
    for k in range(args.steps):
        r = sim.step()
        print(f"step {k + 1}: displacement {np.round(r.pos[0] / scene.scale, 6).tolist()} (input units), "
              f"quat xyzw {np.round(r.rot[0], 5).tolist()}, contacts {int(r.contact_count[0])}, "
              f"max penetration {r.part_pen[0].max() / scene.scale:.3g}")
    print(f"{args.steps} planning step(s) in {time.perf_counter() - t:.3f} s on {device}")
    return EXIT_OK


def _print_scene(scene) -> None:
    t = scene.timings
    print(f"assembly {scene.assembly.name!r}: {scene.nparts} parts, scale {scene.scale:.4g} sim units per "
          f"input unit, setup {t['build_s']:.2f} s (SDF {t['sdf_s']:.2f} s, {t['sdf_cache_hits']} cached), "
          f"grids {scene.model.sdf_data.capacity / 2**20:.1f} MiB ({scene.sim.grid_precision})")
    for i, b in enumerate(scene.bodies):
        pen = max((scene.initial_penetration[i, j] for j in range(scene.nparts) if j != i), default=0.0)
        fit = b.sdf_fit
        print(f"  {b.id:>12}: {len(b.points):6d} contact points, SDF {'x'.join(map(str, b.sdf.dims))} "
              f"(cell {b.sdf.h.max():.3g} sim units, halved {fit.refine}x, error {fit.error:.2g} at "
              f"{fit.samples} contact points), initial penetration {pen / scene.scale:.3g}")


def cmd_cache(args) -> int:
    """Where the SDF cache is, what it holds and its limit, after ``prune`` (to the limit) or
    ``clear`` (every grid) when asked."""
    from asmwarp.sdf import (
        CACHE_LIMIT_ENV,
        abandoned_writes,
        cache_dir,
        cache_entries,
        cache_limit,
        clear_cache,
        prune_cache,
    )

    folder = cache_dir()
    limit = cache_limit()
    if args.action in ("prune", "clear"):
        removed, freed = prune_cache(limit, folder) if args.action == "prune" else clear_cache(folder)
        print(f"removed {removed} file(s), {freed / 2**20:.1f} MiB, from {folder}")
    entries = cache_entries(folder)
    total = sum(size for _, size, _ in entries)
    print(f"SDF cache: {folder}")
    print(f"  {len(entries)} grid(s), {total / 2**20:.1f} MiB; limit "
          + (f"{limit / 2**20:.1f} MiB" if limit else "none") + f" (${CACHE_LIMIT_ENV} or CacheConfig.max_bytes)")
    stale = abandoned_writes(folder)
    if stale:
        print(f"  {len(stale)} abandoned write(s), {sum(size for _, size in stale) / 2**20:.1f} MiB "
              "(a process killed midway; the next prune or clear removes them)")
    return EXIT_OK


def package_version() -> str:
    """asmwarp's version: its installed distribution's metadata, else (a source checkout that was
    never installed) the package's own ``__version__``."""
    from importlib import metadata

    try:
        return metadata.version("asmwarp")
    except metadata.PackageNotFoundError:
        import asmwarp

        return asmwarp.__version__


def _distribution_version(name: str) -> str | None:
    """The installed version of the distribution ``name``, or None when it is not installed."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def folder_usage(folder: Path) -> tuple[int, int] | None:
    """(files, bytes) of every file under ``folder``, or None when it does not exist. A file
    removed meanwhile (another process pruning a cache) is skipped."""
    if not folder.is_dir():
        return None
    files = size = 0
    for parent, _, names in os.walk(folder):
        for name in names:
            try:
                size += os.lstat(os.path.join(parent, name)).st_size
            except FileNotFoundError:
                continue
            files += 1
    return files, size


def _usage_text(folder: Path) -> str:
    usage = folder_usage(folder)
    if usage is None:
        return f"{folder}: absent (made on first use)"
    files, size = usage
    return f"{folder}: {files} file(s), {size / MIB:.1f} MiB ({size} bytes)"


def _device_text(device) -> str:
    if device.is_cuda:
        return f"{device.alias} ({device.name}, sm_{device.arch}, {device.total_memory / 2**30:.1f} GiB)"
    return f"{device.alias} ({device.name})"


def cmd_doctor(args) -> int:
    """What this installation runs on: versions, the CUDA driver and devices Warp sees, the
    optional extras, and the caches with their sizes. For bug reports; it changes nothing."""
    import numpy
    import trimesh
    import warp as wp

    import asmwarp
    import asmwarp.kernels as kernels
    from asmwarp.sdf import cache_dir

    wp.init()  # sets the kernel cache folder and finds the devices
    print(f"asmwarp {package_version()}: {Path(asmwarp.__file__).parent} (kernels: {Path(kernels.__file__).parent})")
    print(f"Python {sys.version.split()[0]}: {sys.executable}")
    print(f"Warp {wp.__version__}")
    print(f"NumPy {numpy.__version__}")
    print(f"trimesh {trimesh.__version__}")
    driver = wp.get_cuda_driver_version()
    cuda = wp.get_cuda_devices() if wp.is_cuda_available() else []
    if driver is None:
        print("CUDA driver: none found; Warp sees no CUDA device, so everything runs on the CPU")
    else:
        print(f"CUDA driver: {driver[0]}.{driver[1]}" + ("" if cuda else "; Warp sees no CUDA device"))
    print("devices: " + ", ".join(_device_text(d) for d in wp.get_devices()))
    print("extras:")
    for extra, dist, what in OPTIONAL_EXTRAS:
        version = _distribution_version(dist)
        state = f"{dist} {version}" if version else f"not installed (pip install 'asmwarp[{extra}]')"
        print(f"  {extra}: {state}; {what}")
    print("caches:")
    print(f"  SDF grids: {_usage_text(cache_dir())}")
    print(f"  Warp kernels: {_usage_text(Path(wp.config.kernel_cache_dir))}")
    return EXIT_OK


def cmd_demo(args) -> int:
    """Load a built-in assembly, build SDFs, push the part each way once, plan, check."""
    from asmwarp.actions import action_set
    from asmwarp.check import check_plan
    from asmwarp.config import PlanConfig
    from asmwarp.disassembly import plan_part_removal, removal_plan
    from asmwarp.io import atomic_write_json
    from asmwarp.search import RemovalProblem
    from asmwarp.simulation import BatchSim, Scene

    t0 = time.perf_counter()
    asm = _load(BUILTIN_PREFIX + args.example, allow_open=False)
    part = asm.meta["removal"]["part"]
    device = _device(args.device)
    config = PlanConfig()
    scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=device)
    _print_scene(scene)
    problem = RemovalProblem(scene, (asm.index(part),), (), config.search, rotation=False)
    actions = action_set(config.search, rotation=False)
    sim = BatchSim(scene, len(actions), rotation=False)
    sim.load([problem.spec(np.zeros(3), np.array([0, 0, 0, 1.0]), a) for a in actions])
    step = sim.step()
    print(f"one planning step ({config.sim.planning_dt:g} s) of '{part}' under each force, in one batch:")
    for k, a in enumerate(actions):
        print(f"  {a.label:>3}: moved {np.linalg.norm(step.pos[k]) / scene.scale:.4f} (input units), "
              f"{int(step.contact_count[k])} contacts, max penetration {step.part_pen[k].max() / scene.scale:.2g}")
    result = plan_part_removal(asm, part, config=config, rng=np.random.default_rng(args.seed), device=device,
                               scene=scene)
    plan = removal_plan(asm, [result], planner="bfs", config=config, seed=args.seed, device=device,
                        time_s=time.perf_counter() - t0, scene=scene)
    out = Path(args.out)
    atomic_write_json(out, plan)
    print(f"plan: {plan['status']}, {result.depth} action(s) "
          f"[{', '.join(a['label'] for a in result.actions)}], {len(result.frames)} frames -> {out}")
    report = check_plan(plan, asm)
    print(report.format())
    return EXIT_OK if (result.success and report.valid) else EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="asmwarp", description="Physics-based assembly planning by "
                                     "disassembly (Assemble Them All) on NVIDIA Warp.", epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--verbose", action="store_true", help="show Warp's messages")
    parser.add_argument("--version", action="version", version=f"asmwarp {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    from asmwarp.config import GridPrecision, QueueOrder, SequenceConfig
    from asmwarp.planners import PLANNERS

    planners = sorted(PLANNERS)
    seq = SequenceConfig()

    def common(p, *, device=True):
        p.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight")
        if device:
            p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when present, else cpu)")

    def run_options(p):  # plan and plan-path
        p.add_argument("--quiet", action="store_true", help="no live status line on a terminal's stderr")
        p.add_argument("--units", default=None, help="length unit of an input that names none (a folder of meshes: "
                       "mm, cm, m, inch, ...), recorded in the plan for the USD export and the sheet")

    def sim_options(p):
        p.add_argument("--cpu-threads", type=int, default=None,
                       help="host threads of a CPU planning step and SDF build (default 0: every core this process may use)")
        p.add_argument("--grid-precision", default=None, choices=GridPrecision.ALL,
                       help="storage of the SDF grids the planning steps read: float16 halves their memory "
                            "(default float32)")
        p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                       help="change a planner parameter, SECTION.FIELD=VALUE with SECTION sim, sdf or search, and "
                       "sequence on plan (for example sim.dead_zone_fraction=0; repeatable; the check keeps the "
                       "defaults)")

    p = sub.add_parser("demo", help="run the main job on a built-in example and check the plan")
    p.add_argument("--example", default="peg_in_hole", help="built-in assembly (default peg_in_hole)")
    p.add_argument("--out", default="demo_plan.json", help="plan file to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("plan-path", help="plan the removal of one part (paper Alg. 1)", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("assembly", help=ASSEMBLY_HELP)
    p.add_argument("--part", required=True, action="append", help="moving part id (repeat for a group)")
    p.add_argument("--rotation", action="store_true", help="12 actions (forces and torques) instead of 6 forces")
    p.add_argument("--planner", default="bfs", choices=planners,
                   help="path planner (default bfs, the paper's Alg. 1; the rest are baselines)")
    p.add_argument("--max-time", type=float, default=None, help="search budget [s] (default 120)")
    p.add_argument("--max-depth", type=int, default=None, help="maximum pushes along a path (default unlimited)")
    p.add_argument("--max-worlds", type=int, default=None, help="worlds per batch (default: one node's actions on "
                   "the CPU, a GPU's width on CUDA)")
    p.add_argument("--strict", action="store_true", help="stricter 'disassembled' test (bounding boxes apart)")
    run_options(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="plan file (JSON, schema asmwarp.plan/1)")
    p.add_argument("--usd", default=None, help="also write the plan as an animated USD stage (.usda text, "
                   ".usdc binary), both time ranges")
    common(p)
    sim_options(p)
    p.set_defaults(func=cmd_plan_path)

    p = sub.add_parser("plan", help="plan a whole assembly: one path search for two parts, the disassembly "
                       "sequence (paper Alg. 2) for more, then the assembly paths (Alg. 3)",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("assembly", help=ASSEMBLY_HELP)
    p.add_argument("--planner", default="bfs", choices=planners,
                   help="path planner of each removal (default bfs, the paper's; the rest are baselines)")
    p.add_argument("--seq-planner", default="prog-queue", choices=["prog-queue", "queue", "random"])
    p.add_argument("--rotation", action="store_true", help="try torques (12 actions) after forces (6) fail")
    p.add_argument("--path-time", type=float, default=seq.path_time, help=f"budget of one path search [s] (default {seq.path_time:g})")
    p.add_argument("--sequence-time", type=float, default=seq.sequence_time,
                   help=f"budget of the sequence [s] (default {seq.sequence_time:g})")
    p.add_argument("--max-worlds", type=int, default=None, help="worlds per batch")
    p.add_argument("--no-batched-probe", action="store_true", help="probe parts one at a time at depth 1")
    p.add_argument("--all-move", action="store_true", help="let the largest part move too (no fixed base)")
    p.add_argument("--queue-order", choices=QueueOrder.ALL, default=seq.queue_order,
                   help="the order parts first enter the sequence planner's queue: smallest first, or shuffled "
                        "with --seed as the official code does (default %(default)s)")
    p.add_argument("--interlock", action="store_true", help="when no part nor rigid pair comes out, try pairs "
                   "with a different action on each part (paper §6.4; 138 joint actions per node, so slow on a CPU)")
    p.add_argument("--interlock-time", type=float, default=seq.interlock_time,
                   help=f"budget of one pair's interlocking search [s] (default {seq.interlock_time:g})")
    p.add_argument("--start-poses", default=None, help="JSON of part id -> 4x4 start pose (input units); "
                   "default: a grid beside the assembly, on its floor level")
    p.add_argument("--no-assembly", action="store_true", help="disassembly only: no assembly paths (Alg. 3)")
    p.add_argument("--rigid", action="append", default=[], metavar="PATTERN",
                   help="move the parts of each sub-assembly of a STEP product tree whose name matches this glob "
                        "as one body (a bought bearing); with no tree, the part ids that match; repeatable")
    run_options(p)
    p.add_argument("--strict", action="store_true", help="stricter 'disassembled' test (bounding boxes apart)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="plan file (JSON, schema asmwarp.plan/1)")
    p.add_argument("--usd", default=None, help="also write the plan as an animated USD stage (.usda text, "
                   ".usdc binary), both time ranges")
    common(p)
    sim_options(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("check", help="re-check a plan with exact mesh distances (independent of the simulator)")
    p.add_argument("plan")
    p.add_argument("--assembly", default=None, help="assembly folder (default: the one the plan names)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("export-usd", help="write a plan as an animated USD stage: parts, motion paths, camera",
                       epilog="example:\n  asmwarp export-usd plan.json --out plan.usda --order disassembly",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plan")
    p.add_argument("--out", required=True, help="USD file: .usda (text), .usdc or .usd (binary)")
    p.add_argument("--order", default="both", choices=["both", "disassembly", "assembly"],
                   help="time ranges to write: the removals, the assembly steps, or both one after the other "
                   "(default both; both is the removals alone for a plan without assembly steps)")
    p.add_argument("--assembly", default=None, help="assembly folder or USD file (default: the one the plan names)")
    p.add_argument("--meters-per-unit", type=float, default=None,
                   help="metres per input length unit [m], the stage's metersPerUnit (default: the unit the plan "
                        "recorded from a STEP or USD input, else 1: metres)")
    p.set_defaults(func=cmd_export_usd)

    from asmwarp.instructions import EXAMPLE as INSTRUCTIONS_EXAMPLE
    from asmwarp.instructions import add_arguments as instructions_arguments

    p = sub.add_parser("instructions", help="an assembly instruction sheet of a plan: a bill of materials, then a "
                       "picture, directions and contacts per step (HTML and Markdown that work offline)",
                       epilog=INSTRUCTIONS_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    instructions_arguments(p)
    p.set_defaults(func=cmd_instructions)

    p = sub.add_parser("bench", help="plan every assembly of a dataset with one planner and several seeds; "
                       "resumable, on local processes or Ray",
                       epilog="example:\n  asmwarp bench data/ --planner bfs --seeds 0,1,2 --log-dir logs/ --workers 2"
                       "\n  asmwarp report logs/", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", help="folder of assembly folders (any depth; truth.json gives the category)")
    p.add_argument("--planner", default="bfs", choices=planners)
    p.add_argument("--seq-planner", default="prog-queue", choices=["prog-queue", "queue", "random"],
                   help="sequence planner for three parts or more (default prog-queue)")
    p.add_argument("--rotation", action="store_true", help="try torques after forces fail")
    p.add_argument("--max-time", type=float, default=None, help="one budget for every task [s] (default: by kind, "
                   "below)")
    p.add_argument("--two-part-time", type=float, default=None, help="path budget of a two-part assembly [s] "
                   "(default 300, the paper's)")
    p.add_argument("--rotational-time", type=float, default=None, help="path budget of a rotational assembly [s] "
                   "(default 600)")
    p.add_argument("--sequence-time", type=float, default=None, help="budget of a multi-part sequence [s] "
                   "(default 7200)")
    p.add_argument("--path-time", type=float, default=None, help="budget of one path search in a sequence [s] "
                   "(default 120)")
    p.add_argument("--seeds", default="0", help="comma-separated seeds, one task each (default 0)")
    p.add_argument("--log-dir", required=True, help="plans and result records; re-running resumes")
    p.add_argument("--workers", type=int, default=1, help="local processes at once (default 1)")
    p.add_argument("--executor", default="local", choices=["local", "ray"])
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N for every task (default: local, cuda "
                   "when present, else cpu; ray, cpu)")
    p.add_argument("--grid-precision", default=GridPrecision.FLOAT32, choices=GridPrecision.ALL,
                   help="storage of every plan's SDF grids in its planning steps (default float32)")
    p.add_argument("--redo-errors", action="store_true", help="on resume, run the tasks recorded as errors again "
                   "(after fixing their input) and keep the rest")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change a planner parameter, SECTION.FIELD=VALUE with SECTION sim, sdf, search or sequence "
                   "(for example sim.dead_zone_fraction=0 or sequence.queue_order=shuffled; repeatable; the check "
                   "keeps the defaults)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("report", help="tables (paper Tables 2-4, Markdown and CSV) and plots of 'asmwarp bench' logs")
    p.add_argument("log_dir")
    p.add_argument("--out", default=None, help="output folder (default: the log folder)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("render", help="pictures with no display: a contact sheet of a plan's steps (and a GIF), "
                       "or an exploded view of an assembly",
                       epilog="examples:\n  asmwarp render plan.json --out steps.png --gif steps.gif\n"
                       "  asmwarp render builtin:stack --out exploded.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="a plan file (.json), or an " + ASSEMBLY_HELP)
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--gif", default=None, help="also an animated GIF of every frame (plans only)")
    p.add_argument("--phase", default="disassembly", choices=["disassembly", "assembly"],
                   help="which steps of a plan to draw (default disassembly)")
    p.add_argument("--assembly", default=None, help="assembly folder of a plan (default: the one the plan names)")
    p.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"), help="panel size [px]")
    p.add_argument("--columns", type=int, default=None, help="panels per row of a sheet")
    p.add_argument("--explode", type=float, default=None,
                   help="exploded view: parts pushed out by this multiple of their offset from the centre [-]")
    common(p)
    p.set_defaults(func=cmd_render)

    from asmwarp.dataset import add_dataset_cli

    add_dataset_cli(sub)

    p = sub.add_parser("prepare", help="the paper's dataset pre-processing (App. B.1) into the dataset layout")
    p.add_argument("src")
    p.add_argument("dst")
    for flag, what in [("watertight", "watertight check"), ("duplicates", "duplicate removal"),
                       ("overlap", "overlap > 10%% check"), ("thin", "thin-part check"),
                       ("connected", "largest connected subset"), ("normalize", "normalisation into a 10-unit box"),
                       ("subdivide", "subdivision to edges <= 0.5 (simulation units)")]:
        p.add_argument(f"--no-{flag}", action="store_true", help=f"skip the {what}")
    common(p, device=False)
    p.set_defaults(func=cmd_prepare)

    p = sub.add_parser("cache", help="the SDF grid cache: where it is, its size and limit; prune it to the "
                       "limit, or clear it")
    p.add_argument("action", nargs="?", choices=("info", "prune", "clear"), default="info")
    p.set_defaults(func=cmd_cache)

    p = sub.add_parser("doctor", help="what this installation runs on: versions of Python, Warp, NumPy and "
                       "trimesh, the CUDA driver and devices, the optional extras, the caches and their sizes")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("simulate", help="push one part with a constant force/torque and print its motion")
    p.add_argument("assembly")
    p.add_argument("--part", required=True)
    p.add_argument("--force", type=float, nargs=3, default=[0.0, 0.0, 100.0], metavar=("FX", "FY", "FZ"),
                   help="the push as a linear acceleration of the part [simulation unit/s^2], whatever its "
                   "mass (as the official code; default 0 0 100)")
    p.add_argument("--torque", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("TX", "TY", "TZ"),
                   help="the turn as an angular acceleration about the centre of mass [rad/s^2], whatever "
                   "the part's inertia (the search's torque is 300)")
    p.add_argument("--steps", type=int, default=5, help="planning steps of 0.1 s")
    common(p)
    sim_options(p)
    p.set_defaults(func=cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_INFO if args.verbose else wp.LOG_ERROR
    try:
        return args.func(args)
    except InputError as exc:
        print(f"asmwarp: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
