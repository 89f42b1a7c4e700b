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

from asmwarp import cli_parser
from asmwarp.assembly import InputError
from asmwarp.live import LiveLine
from asmwarp.parts import BUILTIN_PREFIX
from asmwarp.status import OK_STATUSES, Status

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

OPTIONAL_EXTRAS = (("step", "cascadio", "STEP input"), ("ray", "ray", "asmwarp bench --executor ray"))
"""(extra, the distribution it installs, what it enables) for each of pyproject's optional
dependencies that change what the command can do (the test and notebook extras only serve
development)."""
MIB = 2**20
"""Bytes per MiB, the unit of the sizes printed."""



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
    from asmwarp.config import PlanConfig, SearchConfig, SimConfig
    from asmwarp.overrides import apply_overrides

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
    from asmwarp.disassembly import plan_removal_file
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
        result, plan = plan_removal_file(asm, args.part, scene=scene, planner=args.planner, rotation=args.rotation,
                                         config=config, rng=np.random.default_rng(args.seed), seed=args.seed,
                                         progress=lambda news: live.update(f"{doing}: {news}"), started=t0)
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


def _gravity_config(args):
    """The ``GravityConfig`` of ``plan --gravity``'s options, or None without ``--gravity``;
    refuses options that only a gravity-aware plan takes, and path planners it does not use."""
    from asmwarp.config import GravityConfig

    if not getattr(args, "gravity", False):
        given = [flag for flag, value in (("--base-part", args.base_part), ("--max-grippers", args.max_grippers),
                                          ("--up", args.up)) if value is not None]
        if given:
            raise InputError(" ".join(given), "only a gravity-aware plan takes it: add --gravity")
        return None
    if args.planner != "bfs" or args.rigid or args.interlock:
        raise InputError("--gravity", "plans its paths with bfs, one part at a time (no --planner, --rigid or "
                         "--interlock)")
    changes = {k: v for k, v in (("max_grippers", args.max_grippers), ("up", args.up)) if v is not None}
    try:
        return GravityConfig(**changes)
    except ValueError as exc:
        raise InputError("--gravity", str(exc)) from None


def cmd_plan(args) -> int:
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
    gravity = _gravity_config(args)
    scene = Scene.build(asm, sim=config.sim, sdf=config.sdf, device=device)
    budget = seq.sequence_time if len(asm.parts) > 2 or gravity else args.path_time
    rng = np.random.default_rng(args.seed)
    with LiveLine(budget, enabled=not args.quiet) as live:
        live.update(f"planning {len(asm.parts)} parts")
        if gravity is not None:
            from asmwarp.gravity_sequence import plan_gravity

            plan = plan_gravity(asm, scene=scene, config=config, seq=seq, gravity=gravity, rotation=args.rotation,
                                rng=rng, seed=args.seed, base_part=args.base_part, assemble=not args.no_assembly,
                                start_poses=start, progress=live.update)
        else:
            plan = plan_assembly(asm, planner=args.planner, seq_planner=args.seq_planner, rotation=args.rotation,
                                 config=config, seq=seq, rng=rng, seed=args.seed, device=device, scene=scene,
                                 assemble=not args.no_assembly, start_poses=start, progress=live.update,
                                 rigid=args.rigid)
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
        for cycle in seq_info.get("blocking_cycles", []) if plan["status"] != Status.SUCCESS else []:
            print(f"  blocking cycle: {', '.join(cycle)} (each held by the others; no group of them came out)")
    else:
        step = plan["disassembly"][0]
        print(f"  {'+'.join(step['parts'])}: {step['status']} in {step['depth']} action(s) "
              f"[{', '.join(a.get('label', '?') for a in step['actions'])}]")
        if step.get("blocking"):
            print(f"  blocking parts per action: {json.dumps(step['blocking'])}")
    _print_input_notes(plan)
    if gravity is not None:
        from asmwarp.gravity_sequence import stability_summary

        print("\n".join(stability_summary(plan)))
    for step in plan.get("assembly_steps", []):
        if step["status"] != Status.SUCCESS:
            why = step.get("reason") or "no collision-free path from its start pose"
            print(f"  assembly step {'+'.join(step['parts'])} {step['status']}: {why}")
    if plan.get("check") and not plan["check"]["valid"]:
        print("  the claimed success failed the strict check: " + "; ".join(plan["check"]["problems"]))
    return EXIT_OK if plan["status"] == Status.SUCCESS else EXIT_FAILED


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
    from asmwarp.plan import load_plan_assembly, read_plan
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
        from asmwarp.plan import load_plan_assembly, read_plan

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
    from asmwarp.check import check_plan
    from asmwarp.config import GravityConfig
    from asmwarp.plan import load_plan_assembly, read_plan

    plan = read_plan(args.plan)
    asm = load_plan_assembly(plan, args.assembly)
    try:
        gravity = GravityConfig() if args.max_grippers is None else GravityConfig(max_grippers=args.max_grippers)
    except ValueError as exc:
        raise InputError("--max-grippers", str(exc)) from None
    report = check_plan(plan, asm, gravity=gravity)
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
    from asmwarp.disassembly import plan_removal_file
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
    result, plan = plan_removal_file(asm, part, scene=scene, config=config, rng=np.random.default_rng(args.seed),
                                     seed=args.seed, started=t0)
    out = Path(args.out)
    atomic_write_json(out, plan)
    print(f"plan: {plan['status']}, {result.depth} action(s) "
          f"[{', '.join(a['label'] for a in result.actions)}], {len(result.frames)} frames -> {out}")
    report = check_plan(plan, asm)
    print(report.format())
    return EXIT_OK if (result.success and report.valid) else EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    """The ``asmwarp`` parser (``asmwarp.cli_parser``), dispatching to this module's commands."""
    commands = {f.__name__: f for f in (
        cmd_bench, cmd_cache, cmd_check, cmd_demo, cmd_doctor, cmd_export_usd, cmd_instructions,
        cmd_plan, cmd_plan_path, cmd_prepare, cmd_render, cmd_report, cmd_simulate,
    )}
    return cli_parser.build_parser(commands, package_version())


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
