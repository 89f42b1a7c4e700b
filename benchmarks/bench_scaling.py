"""Scaling with work: time per planning step against contact points (1k-50k per world) and against parts (2-100).

Run ``python benchmarks/bench_scaling.py --help``; benchmarks/README.md (bench_scaling.py) says what every metric means.

Two sweeps, declared as data (``POINT_SWEEP``, ``PART_SWEEP``), each workload validated before it
is timed, on the chosen device and, when that is a GPU, on the CPU in the same run (the baseline):

  points  bench_sim's peg in a blind hole (two parts), meshed and subdivided to ``max_edge`` so
          that a world holds about 1k to 50k contact points; the SDF grids stay the same.
  parts   N - 1 square posts in a grid on a 10 x 10 base plate (N parts in all, ``post_board``);
          the post nearest the centre moves, every other part is fixed. Points per part stay
          the same, so points per world grow with N, but the kernel's box test skips every
          (moving, fixed) pair whose grid boxes do not overlap: at most the 8 neighbours and
          the base are visited, plus an O(N) loop over the parts.

World k is pushed from the assembled pose along the k-th of +z, -z, +y, -y, +x, -x (cycled).
Contact evaluations are counted as in bench_sim (every point of every overlapping pair visited in
every substep, before the per-point cull), from the host replay of the kernel's loops.
Output: flat ``name.metric value`` lines on stdout and one JSON file.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import statistics
import sys
import time

# bench_sim (the file beside this one) declares the peg workload, the pushes and the checks
import bench_sim
import numpy as np
from bench_sim import ACTION_FORCE, PEG, QUICK_REPEATS, BenchmarkError, check, make_worlds, replay_first_step, sync, validate_step

import report
from report import machine_meta, write_doc

# ------------------------------------------------------------------------------------------------
# workloads, declared as data
# ------------------------------------------------------------------------------------------------

POINT_SWEEP = [
    # bench_sim's peg in a blind hole, meshed (manifold3d refine + subdivide) and simulated at
    # SimConfig(max_edge=...); the value was picked for the point count in the name (the actual
    # count, block + peg, is printed as points_per_world: 979, 1898, 5146, 10293, 19819, 51184)
    {"name": "points.p1k", "max_edge": 1.4, "quick": True},
    {"name": "points.p2k", "max_edge": 1.0, "quick": False},
    {"name": "points.p5k", "max_edge": 0.5, "quick": True},
    {"name": "points.p10k", "max_edge": 0.32, "quick": False},
    {"name": "points.p20k", "max_edge": 0.24, "quick": True},
    {"name": "points.p50k", "max_edge": 0.14, "quick": False},
]

PART_SWEEP = [
    # post_board(parts): parts - 1 posts on a base; SimConfig() defaults (max_edge 0.5)
    {"name": "parts.n2", "parts": 2, "quick": True},
    {"name": "parts.n5", "parts": 5, "quick": False},
    {"name": "parts.n10", "parts": 10, "quick": True},
    {"name": "parts.n20", "parts": 20, "quick": False},
    {"name": "parts.n50", "parts": 50, "quick": True},
    {"name": "parts.n100", "parts": 100, "quick": False},
]

BOARD = {
    # square posts standing in a grid on a base plate, in simulation units: the base's 10-unit
    # side is the longest extent, so the Scene's normalisation is the identity up to centring
    # for every N, and every post has the same size and mesh whatever N is
    "base_side": 10.0,
    "base_thickness": 1.0,
    "post_side": 0.8,
    "post_height": 4.0,
    # post spacing: a 0.1 gap between neighbours, below the two SdfConfig.margin (0.1) paddings,
    # so each post's grid box overlaps its neighbours' (diagonal ones too); 10 x 0.9 fits the base
    "pitch": 0.9,
    # gap between a post's bottom and the base's top face [unit], as the fixtures' clearance
    "clearance": 0.05,
}

REPEATS = {"cpu": 3, "cuda": 15}
"""Timed planning steps per workload and device (--quick: bench_sim.QUICK_REPEATS)."""
DEFAULT_WORLDS = {"cpu": 12, "cuda": 1024}
"""Worlds per launch when --worlds is not given: two cycles of the 6 pushes on a CPU thread, and
1024 on a GPU, where warp-notes' probe and bench_sim's H100 run reach full throughput."""
CPU_BASELINE_WORLDS = 12
"""Worlds of the CPU baseline of a GPU run (--cpu-worlds): the CPU rate does not depend on W."""
MIN_WORLDS = 2
"""Validation needs the +z (free) and the -z (blocked) world, the first two of the cycle."""
ROTATION = True
"""6-DoF bodies, as BatchSim(scene, capacity, rotation=True) in a search with torques."""

# ------------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------------

RESULTS: dict[str, object] = {}
emit = functools.partial(report.emit, RESULTS)

# ------------------------------------------------------------------------------------------------
# the assemblies
# ------------------------------------------------------------------------------------------------


def peg_assembly(max_edge: float):
    """bench_sim's peg in a blind hole with every mesh edge <= ``max_edge`` [unit]."""
    return bench_sim.peg_assembly({**PEG, "max_edge": max_edge})


def post_board(parts: int, b: dict = BOARD):
    """A base plate and ``parts - 1`` square posts on a grid of ``b["pitch"]``, rows centred
    (``fixtures.grid_centres``), each ``b["clearance"]`` above the base. Returns (assembly, id of the
    post nearest the centre). Every post comes straight up (+z); the base stays."""
    from asmwarp import fixtures

    check(parts >= 2, "a post board needs a base and at least one post")
    posts = parts - 1
    cols = math.ceil(math.sqrt(posts))
    centres = fixtures.grid_centres(posts, cols, b["pitch"])
    half, s, c = b["base_side"] / 2, b["post_side"] / 2, b["clearance"]
    reach = max(max(abs(x), abs(y)) for x, y in centres) + s
    check(reach <= half, f"{posts} posts at pitch {b['pitch']} do not fit the base")
    ids = fixtures.numbered_ids("post", posts)
    solids = {"base": fixtures.box_solid((-half, -half, -b["base_thickness"]), (half, half, 0.0))}
    for pid, (x, y) in zip(ids, centres):
        solids[pid] = fixtures.box_solid((x - s, y - s, c), (x + s, y + s, c + b["post_height"]))
    moving = ids[int(np.argmin([math.hypot(x, y) for x, y in centres]))]
    order = [moving] + [p for p in ids if p != moving]
    up = [0.0, 0.0, 1.0]
    travel = b["post_height"] + c  # the post's bottom ends `c` above the neighbours' tops
    meta = {
        "generator": "bench_scaling.post_board",
        "params": {"parts": parts, **b},
        **fixtures.sequence_meta(order, {}, "base", {p: up for p in ids}, {p: travel for p in ids}),
    }
    return fixtures.finish_assembly(f"post_board_{parts}", solids, meta), moving


# ------------------------------------------------------------------------------------------------
# measurement
# ------------------------------------------------------------------------------------------------


def free_flight(scene, moving: int) -> float:
    """Distance one planning step from rest carries the moving body in free flight [unit]:
    a h^2 n (n + 1) / 2 under backward Euler (search.RemovalProblem.free_factor), a = the action
    itself (an acceleration, whatever the body's mass)."""
    cfg = scene.sim
    return ACTION_FORCE * cfg.dt * cfg.dt * cfg.substeps * (cfg.substeps + 1) / 2


def overlapping_pairs(scene, moving: int) -> list[int]:
    """The fixed parts whose grid box overlaps the moving part's in the assembled pose: the
    (moving, fixed) pairs that rollout_kernel's box test lets through at the first substep."""
    m = scene.bodies[moving].sdf
    return [i for i, b in enumerate(scene.bodies) if i != moving and np.all(m.origin <= b.sdf.upper) and np.all(b.sdf.origin <= m.upper)]


def time_steps(scene, moving: int, worlds: int, reps: int, tag: str) -> dict:
    """One warm-up planning step, validated, then ``reps`` timed ones, each from the assembled
    pose (``load`` is outside the timing, so every timed step is the validated one) [s]."""
    from asmwarp.simulation import BatchSim

    specs, acts = make_worlds(worlds, moving)
    sim = BatchSim(scene, worlds, rotation=ROTATION)
    sim.load(specs)
    t0 = time.perf_counter()
    res = sim.step()
    warm_s = time.perf_counter() - t0
    val = validate_step(res, acts, worlds, free_flight(scene, moving), tag)
    check("up_dz" in val and "down_disp" in val, f"{tag}: needs the +z and the -z world")
    step_s = []
    for _ in range(reps):
        sim.load(specs)
        sync(scene.device)
        t0 = time.perf_counter()
        sim.step()  # reads the per-world summaries back, so the device is synchronised
        step_s.append(time.perf_counter() - t0)
    return {
        "worlds": worlds,
        "cpu_threads": min(sim.threads, worlds) if scene.device == "cpu" else None,
        "repeats": reps,
        "warmup_s": warm_s,
        "step_s": step_s,
        "validation": val,
        "contacts_last_substep_mean": float(np.mean(res.contact_count)),
    }


def run_workload(name: str, asm, sim_cfg, moving_id: str, runs: list[tuple[str, str, int]], args, first: dict) -> dict:
    """Build the scene on every device of ``runs`` ((label, device, worlds)), replay the kernel's
    cull once (the counts do not depend on the device), time each device and emit the lines.
    ``first`` holds each device's contact rate of the sweep's first workload (filled here)."""
    from asmwarp.simulation import Scene

    moving = asm.index(moving_id)
    out: dict = {"runs": {}}
    replay = None
    for label, device, worlds in runs:
        t0 = time.perf_counter()
        scene = Scene.build(asm, sim=sim_cfg, device=device)
        build_s = time.perf_counter() - t0
        check(abs(scene.scale - 1.0) < 1e-9, f"{name}: unexpected normalisation {scene.scale}")
        if replay is None:  # the primary device: geometry, pairs and cull counts
            emit(f"{name}.scene_build_s", build_s)
            emit(f"{name}.sdf_cache_hits", int(scene.timings["sdf_cache_hits"]))
            points = [len(b.points) for b in scene.bodies]
            pairs = overlapping_pairs(scene, moving)
            n = scene.sim.substeps
            replay = replay_first_step(scene, moving, ROTATION)
            visited = np.asarray(replay["visited_per_step"])
            emit(f"{name}.max_edge", scene.sim.max_edge)
            emit(f"{name}.parts", scene.nparts)
            emit(f"{name}.points_per_world", int(sum(points)))
            emit(f"{name}.moving_points", int(points[moving]))
            emit(f"{name}.pairs_overlapping", len(pairs))
            emit(f"{name}.overlap_points", int(sum(points[moving] + points[f] for f in pairs)))
            emit(f"{name}.visited_points_mean", float(visited.mean() / n))
            emit(f"{name}.sampled_fraction", float(np.sum(replay["sampled_per_step"]) / visited.sum()))
            emit(f"{name}.read_fraction", float(np.sum(replay["read_per_step"]) / visited.sum()))
            emit(f"{name}.free_flight", free_flight(scene, moving))
            out.update(points=points, pairs=[scene.part_ids[f] for f in pairs], replay=replay)
        reps = args.repeats or (QUICK_REPEATS if args.quick else REPEATS)["cpu" if label == "cpu" else "cuda"]
        r = time_steps(scene, moving, worlds, reps, f"{name}.{label}")
        # contact evaluations: the replayed visits of the first planning step of each push, cycled
        # like the worlds (every substep, both directions, overlapping pairs only, before the cull)
        n_act = len(replay["labels"])
        evals = float(sum(replay["visited_per_step"][k % n_act] for k in range(worlds)))
        sampled = float(sum(replay["sampled_per_step"][k % n_act] for k in range(worlds)))
        read = float(sum(replay["read_per_step"][k % n_act] for k in range(worlds)))
        t = statistics.median(r["step_s"])
        rate = evals / t
        first.setdefault(label, rate)
        p = f"{name}.{label}"
        emit(f"{p}.worlds", worlds)
        if r["cpu_threads"] is not None:
            emit(f"{p}.cpu_threads", r["cpu_threads"])
        emit(f"{p}.repeats", reps)
        emit(f"{p}.warmup_s", r["warmup_s"])
        emit(f"{p}.step_s_median", t)
        emit(f"{p}.step_s_min", min(r["step_s"]))
        emit(f"{p}.world_step_us", 1e6 * t / worlds)
        emit(f"{p}.planning_steps_per_s", worlds / t)
        emit(f"{p}.contact_evals_per_s", rate)
        emit(f"{p}.sampled_evals_per_s", sampled / t)
        emit(f"{p}.read_evals_per_s", read / t)
        emit(f"{p}.ns_per_contact_eval", 1e9 / rate)
        emit(f"{p}.rate_over_first", rate / first[label])
        emit(f"{p}.max_excess", r["validation"]["max_excess"])
        out["runs"][label] = {"device": device, "scene_build_s": build_s, **r, "contact_evals_per_step": evals}
    if len(out["runs"]) > 1:
        rates = {k: v["contact_evals_per_step"] / statistics.median(v["step_s"]) for k, v in out["runs"].items()}
        emit(f"{name}.{runs[0][0]}_over_cpu", rates[runs[0][0]] / rates["cpu"])
    return out


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument(
        "--worlds",
        type=int,
        default=None,
        help=f"worlds per launch (default {DEFAULT_WORLDS['cuda']} on CUDA, {DEFAULT_WORLDS['cpu']} on CPU)",
    )
    ap.add_argument(
        "--cpu-worlds",
        type=int,
        default=CPU_BASELINE_WORLDS,
        help=f"worlds of the CPU baseline of a CUDA run (default {CPU_BASELINE_WORLDS})",
    )
    ap.add_argument("--no-cpu-baseline", action="store_true", help="CUDA run: do not also time the CPU")
    ap.add_argument("--out", default="bench_out/bench_scaling.json", help="JSON output file")
    ap.add_argument("--quick", action="store_true", help="points 1k/5k/20k, parts 2/10/50; 1 timed step on a CPU, 5 on CUDA")
    ap.add_argument("--only", choices=("points", "parts"), default=None, help="run one sweep only")
    ap.add_argument("--repeats", type=int, default=None, help="timed steps per workload and device (overrides the defaults)")
    args = ap.parse_args(argv)

    os.environ.setdefault("ASMWARP_CACHE_DIR", "/tmp/asmwarp_bench_cache")
    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_ERROR"):
        wp.config.log_level = wp.LOG_ERROR
    wp.init()
    from asmwarp.config import SdfConfig, SearchConfig, SimConfig

    check(ACTION_FORCE == SearchConfig().force, "bench_sim's push is not SearchConfig().force")
    kind = "cpu" if wp.get_device(args.device).is_cpu else "cuda"
    worlds = DEFAULT_WORLDS[kind] if args.worlds is None else args.worlds
    runs = [(kind, args.device, worlds)]
    if kind == "cuda" and not args.no_cpu_baseline:
        runs.append(("cpu", "cpu", args.cpu_worlds))
    if min(w for _, _, w in runs) < MIN_WORLDS:
        ap.error(f"every world count must be >= {MIN_WORLDS} (the free +z and the blocked -z world)")
    t_all = time.perf_counter()
    for label, device, _ in runs:  # load (or compile) the Warp modules outside every timing
        emit(f"warmup.{label}_s", report.warm_up(device))

    meta = {
        **machine_meta(args.device),
        "cpu_name": report.cpu_model(),
        "numpy": np.__version__,
        "quick": bool(args.quick),
        "rotation": ROTATION,
        "runs": [{"label": lab, "device": dev, "worlds": w} for lab, dev, w in runs],
        "point_sweep": POINT_SWEEP,
        "part_sweep": PART_SWEEP,
        "peg": PEG,
        "board": BOARD,
        "sim_config": dataclasses.asdict(SimConfig()),
        "sdf_config": dataclasses.asdict(SdfConfig()),
        "action_force": ACTION_FORCE,
    }
    sweeps: dict[str, dict] = {"points": {}, "parts": {}}

    def save(partial: bool):
        """(Re)write the JSON; after every workload, so a run cut short keeps what it measured."""
        return write_doc(args.out, {"meta": {**meta, "partial": partial}, "metrics": RESULTS, "sweeps": sweeps})

    first: dict[str, dict] = {"points": {}, "parts": {}}
    if args.only in (None, "points"):
        for spec in POINT_SWEEP:
            if args.quick and not spec["quick"]:
                continue
            asm = peg_assembly(spec["max_edge"])
            cfg = SimConfig(max_edge=spec["max_edge"])
            sweeps["points"][spec["name"]] = run_workload(spec["name"], asm, cfg, "peg", runs, args, first["points"])
            save(partial=True)
    if args.only in (None, "parts"):
        for spec in PART_SWEEP:
            if args.quick and not spec["quick"]:
                continue
            asm, moving = post_board(spec["parts"])
            sweeps["parts"][spec["name"]] = run_workload(spec["name"], asm, SimConfig(), moving, runs, args, first["parts"])
            save(partial=True)
    emit("total_s", time.perf_counter() - t_all)
    print(f"# wrote {save(partial=False)}", flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BenchmarkError as e:
        print(f"VALIDATION FAILED: {e}", file=sys.stderr)
        sys.exit(2)
