"""Benchmark of the batched contact simulator and of the SDF build.

Run ``python benchmarks/bench_sim.py --help``; benchmarks/README.md says what every metric means.

Workloads are declared as data (``SIM_BENCHMARKS``, ``SDF_BENCHMARKS``) and each is validated
before it is timed. Output: flat ``name.metric value`` lines on stdout and one JSON file.

Definitions (see README):
  contact evaluation  one contact point of one part processed against the other part's SDF in
                      one substep, counted in both directions (moving points in the fixed
                      part's SDF, fixed points in the moving part's SDF) for every
                      (moving, fixed) pair whose boxes overlap, BEFORE the cluster and the
                      per-point box culls:
                      evals per planning step and world = substeps x points_per_world.
  sampled evaluation  the subset that survives the per-point box cull and reads the grid: one
                      value of the cull grid; counted on the host by replaying the kernel's
                      culls in numpy at every substep of the first planning step.
  read evaluation     the subset of those that the cull grid lets through to the trilinear
                      sample (8 values, value + gradient).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import statistics
import sys
import time

import numpy as np

import report
from report import machine_meta, write_doc

OFFICIAL_EVALS_PER_S = 1.0e7
"""Contact evaluations per second of the paper's official C++ simulator (one branch at a time)."""

# ------------------------------------------------------------------------------------------------
# workloads, declared as data
# ------------------------------------------------------------------------------------------------

PEG = {
    # a peg in a blind hole, built directly in simulation units (longest extent 10, so the
    # Scene's normalisation is the identity up to centring); ~5.3k contact points in all
    "peg_radius": 1.5,
    "clearance": 0.05,
    "block_half": 2.5,
    "depth": 5.0,
    "floor": 1.0,
    "stick_out": 4.0,
    "segments": 32,
    "max_edge": 0.5,
}

SIM_BENCHMARKS = [
    # worlds, timed steps (CPU, CUDA); one warm-up step is always run first and validated
    {"name": "sim.w1", "worlds": 1, "repeats": {"cpu": 5, "cuda": 20}},
    {"name": "sim.w6", "worlds": 6, "repeats": {"cpu": 3, "cuda": 20}},
    {"name": "sim.w12", "worlds": 12, "repeats": {"cpu": 3, "cuda": 20}},
    {"name": "sim.w96", "worlds": 96, "repeats": {"cpu": 3, "cuda": 20}},
    {"name": "sim.w1024", "worlds": 1024, "repeats": {"cpu": 3, "cuda": 10}},
]
QUICK_REPEATS = {"cpu": 1, "cuda": 5}

SDF_BENCHMARKS = {
    # an icosphere of 20480 faces, 8 units across: 165^3 nodes at the default 0.05 cell
    "full": {"name": "sdf.sphere20k", "subdivisions": 5, "radius": 4.0},
    # --quick: 5120 faces, 4 units across: 85^3 nodes
    "quick": {"name": "sdf.sphere5k", "subdivisions": 4, "radius": 2.0},
}

ACTION_FORCE = 100.0
"""Magnitude of each world's push, an acceleration [unit/s^2] (SearchConfig.force, paper Table 6)."""
MAX_EXCESS = 1.0e-2
"""Validation: deepest penetration beyond the pair threshold after the warm-up step [unit]."""
FREE_FRACTION_UP = 0.8
"""Validation: the +z world must move at least this fraction of free flight [-]."""
BLOCKED_FRACTION = 0.2
"""Validation: the -z world must move less than this fraction of free flight [-]."""
BAND_TOL = 1.0e-4
"""Validation: banded vs exact SDF inside the band [unit]."""
REF_TOL = 1.0e-3
"""Validation: exact SDF vs trimesh's exact signed distance at sampled nodes [unit]."""


class BenchmarkError(RuntimeError):
    """A workload failed validation; nothing was timed."""


def check(cond: bool, msg: str) -> None:
    if not cond:
        raise BenchmarkError(msg)


# ------------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------------

RESULTS: dict[str, object] = {}


def emit(name: str, value) -> None:
    report.emit(RESULTS, name, value)






# ------------------------------------------------------------------------------------------------
# the assembly
# ------------------------------------------------------------------------------------------------


def peg_assembly(p: dict = PEG):
    """A peg (free only along +z) in a blind hole of a block, meshed like asmwarp.fixtures."""
    import manifold3d as mf
    import trimesh

    from asmwarp.assembly import assembly_from_meshes

    def box(lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        return mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))

    def cylinder(r, z0, z1):
        return mf.Manifold.cylinder(z1 - z0, r, -1.0, p["segments"]).translate((0.0, 0.0, z0))

    def mesh(solid):
        m = solid.refine_to_length(p["max_edge"]).to_mesh()
        v = np.asarray(m.vert_properties, np.float64)[:, :3]
        f = np.asarray(m.tri_verts, np.int64)
        v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=p["max_edge"], max_iter=20)
        out = trimesh.Trimesh(v, f, process=True)
        check(out.is_volume, "benchmark part is not a closed volume")
        return out

    r, c, hw, d = p["peg_radius"], p["clearance"], p["block_half"], p["depth"]
    block = box((-hw, -hw, -d - p["floor"]), (hw, hw, 0.0)) - cylinder(r + c, -d, 1.0)
    peg = cylinder(r, -d + c, p["stick_out"])
    return assembly_from_meshes("bench_peg_in_hole", {"block": mesh(block), "peg": mesh(peg)},
                                generator="bench_sim.peg_assembly", params=dict(p))


def action_forces() -> list[tuple[str, tuple[float, float, float]]]:
    """The 6 axis forces in the official order (+z, -z, +y, -y, +x, -x), magnitude 100."""
    from asmwarp.actions import action_set
    from asmwarp.config import SearchConfig

    acts = action_set(SearchConfig(force=ACTION_FORCE), rotation=False)
    return [(a.label, a.force) for a in acts]


def make_worlds(n: int, moving: int):
    from asmwarp.simulation import WorldSpec

    acts = action_forces()
    return [WorldSpec(moving=(moving,), force=acts[k % len(acts)][1]) for k in range(n)], acts


# ------------------------------------------------------------------------------------------------
# host replay of the kernel's cull (kernels/rollout.py, rollout_kernel)
# ------------------------------------------------------------------------------------------------


def read_mask(body, cull: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N,) bool: the points ``q`` (N, 3) of the body's grid frame, inside its grid box, that its
    cull grid ``cull`` lets through to the 8-value sample (``kernels/sdf.py``, ``sdf_may_reach``)."""
    from asmwarp.kernels.sdf import CULL_BLOCK, INDEX_EPS

    dims = np.asarray(body.sdf.values.shape)
    u = np.clip((q - body.sdf.origin) / body.sdf.h, 0.0, dims - 1 - float(INDEX_EPS))
    b = np.floor(u).astype(np.int64) // int(CULL_BLOCK)
    return cull[b[:, 0], b[:, 1], b[:, 2]] < 0.0


def cull_counts(scene, culls: list, moving: int, com: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> tuple[int, int, int]:
    """(points visited, points sampled, points read) for one world at one pose: the kernel's
    loops, in numpy (``culls``: each body's ``cull_grid``).

    Visited: every point of both parts of each (moving, fixed) pair whose boxes overlap.
    Sampled: the moving points inside the fixed grid box, plus the fixed points inside the
    moving grid box's world AABB and, mapped back, inside the moving grid box; each reads one
    value of the cull grid. Read: the sampled points the cull grid lets through, which read the
    8 values of the trilinear sample.
    """
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(quat).as_matrix()
    mb = scene.bodies[moving]
    mlo, mhi = mb.sdf.origin, mb.sdf.upper
    corners = np.array([[(mhi if (k >> a) & 1 else mlo)[a] for a in range(3)] for k in range(8)])
    wc = com + pos + (corners - com) @ R.T
    mwlo, mwhi = wc.min(axis=0), wc.max(axis=0)
    visited = sampled = read = 0
    for fp, fb in enumerate(scene.bodies):
        if fp == moving:
            continue
        flo, fhi = fb.sdf.origin, fb.sdf.upper
        if not (np.all(mwlo <= fhi) and np.all(flo <= mwhi)):
            continue
        visited += len(mb.points) + len(fb.points)
        p = com + pos + (mb.points - com) @ R.T
        p = p[np.all((p >= flo) & (p <= fhi), axis=1)]
        sampled += len(p)
        read += int(read_mask(fb, culls[fp], p).sum())
        y = fb.points
        inb = np.all((y >= mwlo) & (y <= mwhi), axis=1)
        yl = com + (y[inb] - (com + pos)) @ R  # R^T (y - cw)
        yl = yl[np.all((yl >= mlo) & (yl <= mhi), axis=1)]
        sampled += len(yl)
        read += int(read_mask(mb, culls[moving], yl).sum())
    return visited, sampled, read


def replay_first_step(scene, moving: int, rotation: bool) -> dict:
    """Re-run the first planning step of the 6 actions one substep per launch, recording the pose
    at the start of every substep, and count the sampled points there. The final poses are
    compared with the 100-substep launch (same arithmetic, so they agree to float rounding)."""
    from asmwarp.kernels.sdf import cull_grid
    from asmwarp.simulation import BatchSim

    sim_cfg = scene.sim
    one = dataclasses.replace(scene, sim=dataclasses.replace(sim_cfg, substeps=1, saved_states=1))
    worlds, acts = make_worlds(len(action_forces()), moving)
    bs = BatchSim(one, len(worlds), rotation=rotation)
    bs.load(worlds)
    com = bs.data.com.numpy()[: len(worlds)].astype(np.float64)
    visited = np.zeros(len(worlds))
    sampled = np.zeros(len(worlds))
    read = np.zeros(len(worlds))
    culls = [cull_grid(b.sdf.values) for b in scene.bodies]
    for s in range(sim_cfg.substeps):
        pos = bs.data.pos.numpy()[: len(worlds)].astype(np.float64)
        rot = bs.data.rot.numpy()[: len(worlds)].astype(np.float64)
        for k in range(len(worlds)):
            v, n, r8 = cull_counts(scene, culls, moving, com[k], pos[k], rot[k])
            visited[k] += v
            sampled[k] += n
            read[k] += r8
        bs.step(zero_velocity=(s == 0))
    ref = BatchSim(scene, len(worlds), rotation=rotation)
    ref.load(worlds)
    r = ref.step()
    final = bs.data.pos.numpy()[: len(worlds)].astype(np.float64)
    drift = float(np.max(np.abs(final - r.pos)))
    check(drift < 1e-4, f"substep replay drifted from the fused step by {drift:.3g}")
    return {
        "labels": [a[0] for a in acts],
        "visited_per_step": (visited).tolist(),
        "sampled_per_step": (sampled).tolist(),
        "read_per_step": (read).tolist(),
        "replay_max_drift": drift,
    }


# ------------------------------------------------------------------------------------------------
# simulator benchmark
# ------------------------------------------------------------------------------------------------


def validate_step(res, acts, worlds: int, free_flight: float, tag: str) -> dict:
    """Fail loudly unless the warm-up step is physically sane."""
    check(np.all(np.isfinite(res.pos)) and np.all(np.isfinite(res.rot)), f"{tag}: non-finite pose")
    excess = float(np.max(res.part_excess))
    check(excess < MAX_EXCESS, f"{tag}: penetration excess {excess:.3g} >= {MAX_EXCESS}")
    labels = [acts[k % len(acts)][0] for k in range(worlds)]
    out = {"max_excess": excess}
    if "+z" in labels:
        dz = float(res.pos[labels.index("+z"), 2])
        check(dz > FREE_FRACTION_UP * free_flight,
              f"{tag}: the +z world moved {dz:.4g}, free flight is {free_flight:.4g}")
        out["up_dz"] = dz
    if "-z" in labels:
        d = float(np.linalg.norm(res.pos[labels.index("-z")]))
        check(d < BLOCKED_FRACTION * free_flight,
              f"{tag}: the -z world moved {d:.4g}, it should be blocked by the floor")
        out["down_disp"] = d
    return out


def sync(device: str) -> None:
    import warp as wp

    wp.synchronize_device(device)


def bench_sim(args, scene, moving: int, rotation: bool, replay: dict, tag: str = "") -> dict:
    """Time every world count (and lane count) on ``scene``; ``tag`` is appended to each row's
    name (a second grid precision, or blocks per SM), whose rates are also given over the untagged row's."""
    import warp as wp

    from asmwarp.kernels.rollout import resident_blocks
    from asmwarp.simulation import BatchSim

    cfg = scene.sim
    dev_kind = "cpu" if wp.get_device(args.device).is_cpu else "cuda"
    acts = action_forces()
    n_act = len(acts)
    h, n = cfg.dt, cfg.substeps
    # backward Euler from rest; the action is an acceleration, so no mass enters
    free_flight = ACTION_FORCE * h * h * n * (n + 1) / 2
    points_per_world = int(replay["visited_per_step"][0] / n)
    evals_world = n * points_per_world
    emit("sim.substeps", n)
    emit("sim.points_per_world", points_per_world)
    emit("sim.evals_per_world_step", evals_world)
    emit("sim.free_flight", free_flight)
    out = {}
    base_rate = None
    wanted = [int(w) for w in args.worlds.split(",") if w.strip()]
    table = {b["worlds"]: b for b in SIM_BENCHMARKS}
    lane_counts = [int(x) for x in args.lanes.split(",") if x.strip()] or [None]
    for w, lanes in itertools.product(wanted, lane_counts):
        spec = table.get(w, {"name": f"sim.w{w}", "worlds": w, "repeats": {"cpu": 3, "cuda": 20}})
        # one lane count keeps the plain names; a sweep tags each row with its lanes
        name = (spec["name"] if len(lane_counts) == 1 else f"{spec['name']}.l{lanes}") + tag
        reps = (QUICK_REPEATS if args.quick else spec["repeats"])[dev_kind]
        worlds, _ = make_worlds(w, moving)
        # warm-up (compiles / loads the module on first use), then validate
        try:
            sim = BatchSim(scene, w, rotation=rotation, lanes=lanes)
            sim.load(worlds)
            t0 = time.perf_counter()
            res = sim.step()
            sync(args.device)
        except Exception as e:  # a lane count refused (check_lanes) or that the card cannot launch
            if len(lane_counts) == 1:
                raise
            emit(f"{name}.error", f"{type(e).__name__}: {e}".splitlines()[0])
            out[name] = {"worlds": w, "lanes": lanes, "error": str(e)}
            continue
        warm_s = time.perf_counter() - t0
        val = validate_step(res, acts, w, free_flight, name)
        # timed, interleaved so that machine noise hits both alike:
        #  - BatchSim.step(), the whole planning step with the readback of the summaries;
        #  - the hot kernel alone (BatchSim.advance: one rollout launch, synchronised).
        # Each starts from the assembled pose (load is outside the timing), so every timed
        # step is the validated one.
        step_t, kern_t = [], []
        d = sim.data
        for _ in range(reps):
            sim.load(worlds)
            sync(args.device)
            t0 = time.perf_counter()
            sim.step()
            step_t.append(time.perf_counter() - t0)
            sim.load(worlds)
            d.lin_vel.zero_()
            d.ang_vel.zero_()
            sync(args.device)
            t0 = time.perf_counter()
            sim.advance()
            sync(args.device)
            kern_t.append(time.perf_counter() - t0)
        t = statistics.median(step_t)
        tk = statistics.median(kern_t)
        # sampled (after the box cull): the replayed first step of each action, cycled like the worlds
        sampled_world = float(np.mean([replay["sampled_per_step"][k % n_act] for k in range(w)]))
        read_world = float(np.mean([replay["read_per_step"][k % n_act] for k in range(w)]))
        rate = w * evals_world / t
        emit(f"{name}.worlds", w)
        emit(f"{name}.lanes", sim.lanes)
        if dev_kind == "cpu":
            emit(f"{name}.cpu_threads", min(sim.threads, w))
        else:  # the kernel build the launches used
            sm_count = wp.get_device(args.device).sm_count
            emit(f"{name}.blocks_per_sm", resident_blocks(cfg.cuda_blocks_per_sm, w, sim.lanes, sm_count))
        emit(f"{name}.repeats", reps)
        emit(f"{name}.warmup_s", warm_s)
        emit(f"{name}.step_s_median", t)
        emit(f"{name}.step_s_min", min(step_t))
        emit(f"{name}.kernel_s_median", tk)
        emit(f"{name}.step_overhead_s", t - tk)
        emit(f"{name}.planning_steps_per_s", w / t)
        emit(f"{name}.contact_evals_per_s", rate)
        emit(f"{name}.sampled_evals_per_step", sampled_world * w)
        emit(f"{name}.sampled_fraction", sampled_world / evals_world)
        emit(f"{name}.sampled_evals_per_s", sampled_world * w / t)
        emit(f"{name}.read_fraction", read_world / evals_world)
        emit(f"{name}.read_evals_per_s", read_world * w / t)
        emit(f"{name}.ns_per_contact_eval", 1e9 / rate)
        emit(f"{name}.ratio_vs_official", rate / OFFICIAL_EVALS_PER_S)
        if base_rate is None:
            base_rate = rate
            base_w = w
        emit(f"{name}.rate_over_w{base_w}", rate / base_rate)
        if tag:
            untagged = RESULTS.get(f"{name[:-len(tag)]}.contact_evals_per_s")
            if untagged:
                emit(f"{name}.rate_over_untagged", rate / untagged)
        emit(f"{name}.max_excess", val["max_excess"])
        emit(f"{name}.contacts_last_substep_mean", float(np.mean(res.contact_count)))
        out[name] = {"worlds": w, "lanes": sim.lanes, "repeats": reps, "step_s": step_t, "kernel_s": kern_t,
                     "validation": val, "contact_count": res.contact_count.tolist()[:n_act]}
    return out


# ------------------------------------------------------------------------------------------------
# SDF build benchmark
# ------------------------------------------------------------------------------------------------


def bench_sdf(args) -> dict:
    import trimesh

    from asmwarp.config import SdfConfig
    from asmwarp.kernels.sdf import build_sdf_exact
    from asmwarp.sdf import grid_layout, part_sdf

    spec = SDF_BENCHMARKS["quick" if args.quick else "full"]
    name = spec["name"]
    cfg = SdfConfig()
    # warm-up on a tiny mesh: compile / load both kernels' module outside the timing
    tiny = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    part_sdf(tiny.vertices, tiny.faces, cfg, device=args.device, use_cache=False)
    lo, hi = tiny.vertices.min(0), tiny.vertices.max(0)
    o, hh, dd = grid_layout(lo, hi, cfg)
    build_sdf_exact(tiny.vertices, tiny.faces, o, hh, dd, device=args.device)

    mesh = trimesh.creation.icosphere(subdivisions=spec["subdivisions"], radius=spec["radius"])
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    origin, h, dims = grid_layout(v.min(0), v.max(0), cfg)
    t0 = time.perf_counter()
    grid, hit = part_sdf(v, f, cfg, device=args.device, use_cache=False)
    t_band = time.perf_counter() - t0
    check(not hit, "part_sdf used the cache")
    t0 = time.perf_counter()
    exact = build_sdf_exact(v, f, origin, h, dims, device=args.device)
    t_exact = time.perf_counter() - t0

    # validate: banded == exact inside the band, signs agree everywhere, exact == trimesh
    diag = float(np.linalg.norm(h * cfg.coarse_factor))
    band = cfg.band_cells * diag
    # the coarse interpolant errs by at most half a coarse diagonal (SdfConfig.band_cells), so
    # every node within (band_cells - 0.5) diagonals of the surface must be exact
    exact_radius = max(cfg.band_cells - 0.5, 0.25 * cfg.band_cells) * diag
    inner = np.abs(exact) < exact_radius
    check(grid.values.shape == exact.shape, "banded and exact grids differ in shape")
    d_band = float(np.max(np.abs(grid.values[inner] - exact[inner])))
    check(d_band < BAND_TOL, f"banded vs exact differ by {d_band:.3g} inside the band")
    far = np.abs(exact) > 2 * float(np.max(h))
    sign_err = int(np.sum(np.sign(grid.values[far]) != np.sign(exact[far])))
    check(sign_err == 0, f"{sign_err} sign errors in the banded grid")
    rng = np.random.default_rng(0)
    idx = rng.choice(np.flatnonzero(inner.ravel()), size=200, replace=False)
    ijk = np.stack(np.unravel_index(idx, exact.shape), axis=1)
    pts = origin + ijk * h
    ref = -trimesh.proximity.signed_distance(mesh, pts)  # trimesh: positive inside
    d_ref = float(np.max(np.abs(exact.ravel()[idx] - ref)))
    check(d_ref < REF_TOL, f"exact SDF vs trimesh differ by {d_ref:.3g}")
    d_out = float(np.max(np.abs(grid.values - exact)))
    band_nodes = int(np.sum(np.abs(grid.values) <= band))

    emit(f"{name}.faces", int(len(f)))
    emit(f"{name}.nx", int(dims[0]))
    emit(f"{name}.ny", int(dims[1]))
    emit(f"{name}.nz", int(dims[2]))
    emit(f"{name}.nodes", int(np.prod(dims)))
    emit(f"{name}.cell", float(np.max(h)))
    emit(f"{name}.band_node_fraction", band_nodes / float(np.prod(dims)))
    emit(f"{name}.validated_radius", exact_radius)
    emit(f"{name}.banded_s", t_band)
    emit(f"{name}.exact_s", t_exact)
    emit(f"{name}.exact_over_banded", t_exact / t_band)
    emit(f"{name}.banded_nodes_per_s", float(np.prod(dims)) / t_band)
    emit(f"{name}.max_diff_in_band", d_band)
    emit(f"{name}.max_diff_anywhere", d_out)
    emit(f"{name}.max_diff_vs_trimesh", d_ref)
    return {"name": name, "dims": [int(x) for x in dims], "band": band, "validated_radius": exact_radius,
            "validated_nodes": int(inner.sum())}


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--worlds", default="1,6,12,96,1024", help="comma-separated world counts")
    ap.add_argument("--out", default="bench_out/bench_sim.json", help="JSON output file")
    ap.add_argument("--quick", action="store_true", help="reduced run: 1 timed step, small SDF mesh")
    ap.add_argument("--lanes", default="",
                    help="comma-separated threads per world to sweep (default: the device's, 1 on the CPU, 256 on CUDA)")
    ap.add_argument("--cpu-threads", type=int, default=0,
                    help="host threads of a CPU step (SimConfig.cpu_threads; default 0: every core)")
    ap.add_argument("--no-rotation", action="store_true", help="translation-only bodies (3-DoF solve)")
    ap.add_argument("--grid-precision", default="float32",
                    help="comma-separated SimConfig.grid_precision values, timed one after the other in this run; "
                         "rows of the second and later are tagged with it (default float32)")
    ap.add_argument("--blocks-per-sm", default="0",
                    help="comma-separated SimConfig.cuda_blocks_per_sm values (1, 2, 3: the GPU kernel's register cap; "
                         "0: picked per launch from the world count, the default), timed one after the other in this "
                         "run; rows of values other than 0 are tagged .bK; ignored on the CPU")
    ap.add_argument("--skip-sdf", action="store_true", help="only the simulator benchmark")
    args = ap.parse_args(argv)
    if args.quick and args.worlds == ap.get_default("worlds"):
        args.worlds = "1,6,12,96"

    os.environ.setdefault("ASMWARP_CACHE_DIR", "/tmp/asmwarp_bench_cache")
    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_ERROR"):
        wp.config.log_level = wp.LOG_ERROR
    wp.init()
    from asmwarp.config import SimConfig, cpu_threads
    from asmwarp.kernels.rollout import BLOCKS_PER_SM_AUTO
    from asmwarp.simulation import Scene, lanes_for

    device = wp.get_device(args.device)
    rotation = not args.no_rotation
    t_all = time.perf_counter()

    asm = peg_assembly()
    moving = asm.index("peg")
    precisions = [p.strip() for p in args.grid_precision.split(",") if p.strip()]
    blocks = [int(b) for b in args.blocks_per_sm.split(",") if b.strip()]
    configs = [(precision, b) for precision in precisions for b in blocks]
    sims, replays = {}, {}
    for precision, b in configs:
        # the first precision and the per-launch choice of blocks per SM keep the plain names
        btag = f".b{b}" if b != BLOCKS_PER_SM_AUTO else ""
        key = precision + btag
        tag = (f".{precision}" if precision != precisions[0] else "") + btag
        t0 = time.perf_counter()
        sim_config = SimConfig(cpu_threads=args.cpu_threads, grid_precision=precision, cuda_blocks_per_sm=b)
        scene = Scene.build(asm, sim=sim_config, device=args.device)
        emit(f"scene{tag}.build_s", time.perf_counter() - t0)
        emit(f"scene{tag}.sdf_cache_hits", int(scene.timings["sdf_cache_hits"]))
        emit(f"scene{tag}.grid_bytes", int(scene.model.sdf_data.capacity))
        for b in scene.bodies:
            emit(f"scene.{b.id}.points", int(len(b.points)))
            emit(f"scene.{b.id}.faces", int(len(b.faces)))
            emit(f"scene.{b.id}.grid_nodes", int(b.sdf.values.size))
        emit(f"scene{tag}.initial_penetration_max", float(np.max(scene.initial_penetration)))
        check(scene.scale == 1.0 or abs(scene.scale - 1.0) < 1e-9, f"unexpected normalisation {scene.scale}")

        replay = replay_first_step(scene, moving, rotation)
        for lab, s, r8, vis in zip(replay["labels"], replay["sampled_per_step"], replay["read_per_step"],
                                   replay["visited_per_step"]):
            emit(f"sim.action{lab}{tag}.sampled_fraction", s / vis)
            emit(f"sim.action{lab}{tag}.read_fraction", r8 / vis)
        sims[key] = bench_sim(args, scene, moving, rotation, replay, tag)
        replays[key] = replay
    sdf = None if args.skip_sdf else bench_sdf(args)
    emit("total_s", time.perf_counter() - t_all)

    meta = {
        **machine_meta(args.device),
        "numpy": np.__version__,
        "quick": bool(args.quick),
        "rotation": rotation,
        "lanes_per_world": lanes_for(args.device),
        "cpu_threads": cpu_threads(args.cpu_threads) if device.is_cpu else None,
        "lanes_swept": args.lanes or None,
        "official_evals_per_s": OFFICIAL_EVALS_PER_S,
        "assembly": PEG,
        "sim_config": dataclasses.asdict(scene.sim),
        "sdf_config": dataclasses.asdict(scene.sdf_config),
        "action_order": replay["labels"],
        "grid_precisions": precisions,
        "blocks_per_sm": blocks,
    }
    one = len(configs) == 1  # a single configuration keeps the documents' earlier layout
    path = write_doc(args.out, {"meta": meta, "metrics": RESULTS, "sim": next(iter(sims.values())) if one else sims,
                                "replay": replay if one else replays, "sdf": sdf})
    print(f"# wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BenchmarkError as e:
        print(f"VALIDATION FAILED: {e}", file=sys.stderr)
        sys.exit(2)
