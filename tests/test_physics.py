"""The contact simulator against closed-form motion and the outcomes the paper relies on.

Scenes are built once per module (SDFs cached in the session's temporary cache) and every test
reuses the two kernel modules, so nothing here compiles a new kernel.
"""

from __future__ import annotations

import copy
import dataclasses
import os

import numpy as np
import pytest
import trimesh
import warp as wp
from scipy.spatial.transform import Rotation

from asmwarp import fixtures
from asmwarp.assembly import assembly_from_meshes
from asmwarp.config import GridPrecision, SearchConfig, SimConfig, cpu_threads
from asmwarp.device_model import cluster_bounds, cluster_order
from asmwarp.sdf import part_sdf
from asmwarp.simulation import BatchSim, BodySpec, Scene, WorldSpec

FORCE = 100.0
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def push(scene: Scene, part: str, force, *, steps: int, rotation=False, torque=(0.0, 0.0, 0.0)):
    """Positions and summaries of one world pushed for ``steps`` planning steps."""
    sim = BatchSim(scene, 1, rotation=rotation)
    sim.load([WorldSpec(moving=(scene.part_ids.index(part),), force=tuple(force), torque=tuple(torque))])
    out = []
    for _ in range(steps):
        r = sim.step()
        # the next step starts where this one ended, from rest
        sim.data.pos.assign(r.pos.astype(np.float32))
        out.append(r)
    return out


def free_flight(n: int, accel: float, dt: float) -> float:
    """Backward Euler from rest under constant acceleration: x_n = a dt^2 n (n + 1) / 2."""
    return accel * dt * dt * n * (n + 1) / 2.0


@pytest.fixture(scope="module")
def peg(device):
    return Scene.build(fixtures.peg_in_hole(), device=device)


@pytest.fixture(scope="module")
def peg16(device):
    """The peg in its hole with half-precision grids (``SimConfig.grid_precision``)."""
    return Scene.build(fixtures.peg_in_hole(), sim=SimConfig(grid_precision=GridPrecision.FLOAT16), device=device)


@pytest.fixture(scope="module")
def washer(device):
    return Scene.build(fixtures.washer_on_shaft(), device=device)


@pytest.fixture(scope="module")
def apart(device):
    """Two boxes far apart: the moving one is in free flight."""
    a = trimesh.creation.box((2.0, 2.0, 2.0))
    b = trimesh.creation.box((1.0, 3.0, 2.0))
    b.apply_translation((6.0, 0.0, 0.0))
    return Scene.build(assembly_from_meshes("apart", {"a": a, "b": b}), device=device)


def test_free_flight_translation_matches_closed_form(apart):
    sim = apart.sim
    sub = sim.substeps
    r = push(apart, "a", (0.0, 0.0, FORCE), steps=1)[0]
    expected = free_flight(sub, FORCE / sim.body_mass, sim.dt)
    np.testing.assert_allclose(r.pos[0], [0.0, 0.0, expected], rtol=1e-5, atol=1e-6)
    assert r.contact_count[0] == 0
    # continuing without zeroing the velocity: x(2n) from rest
    bs = BatchSim(apart, 1, rotation=False)
    bs.load([WorldSpec(moving=(0,), force=(FORCE, 0.0, 0.0))])
    bs.step()
    r2 = bs.step(zero_velocity=False)
    np.testing.assert_allclose(r2.pos[0, 0], free_flight(2 * sub, FORCE / sim.body_mass, sim.dt), rtol=1e-5)
    # and the continuous solution within the O(dt) of backward Euler
    t = 2 * sub * sim.dt
    np.testing.assert_allclose(r2.pos[0, 0], 0.5 * FORCE / sim.body_mass * t * t, rtol=2.0 / (2 * sub))


def test_free_flight_rotation_matches_closed_form(apart):
    """A torque (an angular acceleration alpha) about a principal axis of a box:
    theta_n = alpha dt^2 n (n + 1) / 2."""
    bs = BatchSim(apart, 1, rotation=True)
    torque = 300.0
    bs.load([WorldSpec(moving=(0,), torque=(0.0, 0.0, torque))])
    r = bs.step()
    theta = free_flight(apart.sim.substeps, torque, apart.sim.dt)
    expected = np.array([0.0, 0.0, np.sin(theta / 2), np.cos(theta / 2)])
    np.testing.assert_allclose(r.rot[0], expected, atol=1e-5)
    np.testing.assert_allclose(r.pos[0], 0.0, atol=1e-6)


TORQUE = 300.0


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module", params=[1.0, None], ids=["unit-mass", "density-mass"])
def small_and_large(request, device):
    """A small cube and a large box far apart, with unit mass (``SimConfig.body_mass``) or density
    x volume: their inertias, and in the second case their masses, are many times apart."""
    small = trimesh.creation.box((1.0, 1.0, 1.0))
    large = trimesh.creation.box((2.0, 3.0, 4.0))
    large.apply_translation((6.0, 0.0, 0.0))
    return Scene.build(assembly_from_meshes("small-large", {"small": small, "large": large}),
                       sim=SimConfig(body_mass=request.param), device=device)


def test_actions_are_accelerations_whatever_the_mass_and_inertia(small_and_large):
    """As in the official code (RedMax multiplies the action by the mass matrix), force 100 is
    100 unit/s^2 and torque 300 is 300 rad/s^2 for every body: one planning step from rest
    carries either free body a h^2 n (n + 1) / 2 = 0.505 unit along the push and turns it
    1.515 rad about a skew axis (the torque is I_world alpha at every substep's rotation)."""
    scene = small_and_large
    cfg = scene.sim
    direction, axis = _unit((0.3, -0.5, 0.8)), _unit((1.0, 2.0, 3.0))
    small, large = scene.part_ids.index("small"), scene.part_ids.index("large")
    worlds = []
    for part, other in ((small, large), (large, small)):  # the other part absent: free flight
        worlds += [WorldSpec(moving=(part,), absent=(other,), force=tuple(FORCE * direction)),
                   WorldSpec(moving=(part,), absent=(other,), torque=tuple(TORQUE * axis))]
    sim = BatchSim(scene, len(worlds), rotation=True)
    sim.load(worlds)
    r = sim.step()
    (ms, _, i_small), (ml, _, i_large) = sim.body((small,)), sim.body((large,))
    assert np.linalg.eigvalsh(i_large).min() > 5.0 * np.linalg.eigvalsh(i_small).max()
    if cfg.body_mass is None:
        assert ml > 10.0 * ms
    distance = free_flight(cfg.substeps, FORCE, cfg.dt)
    angle = free_flight(cfg.substeps, TORQUE, cfg.dt)
    assert distance == pytest.approx(0.505) and angle == pytest.approx(1.515)
    for k in (0, 1):
        pushed, turned = 2 * k, 2 * k + 1
        np.testing.assert_allclose(r.pos[pushed], distance * direction, rtol=1e-4, atol=1e-4 * distance)
        np.testing.assert_allclose(r.rot[pushed], [0.0, 0.0, 0.0, 1.0], atol=1e-6)
        np.testing.assert_allclose(Rotation.from_quat(r.rot[turned]).as_rotvec(), angle * axis, rtol=1e-4,
                                   atol=1e-4 * angle)
        np.testing.assert_allclose(r.pos[turned], 0.0, atol=1e-6)
    assert np.all(r.contact_count == 0)


def test_saved_states_follow_free_flight_and_end_at_the_step(small_and_large):
    """The K saved states of a planning step (``SimConfig.saved_states``) lie on the closed form
    at substeps n = k * substeps / K, k = 1..K (n = 10, 20, ..., 100 by default), and the last is
    the step's end state; a second step saves its own states, from where the first ended. Both
    the one-body kernel (K = 10, 1 and 100) and the coupled one, a body pushed and one turned."""
    cfg = small_and_large.sim
    direction, axis = _unit((0.3, -0.5, 0.8)), _unit((1.0, 2.0, 3.0))
    distance, angle = free_flight(cfg.substeps, FORCE, cfg.dt), free_flight(cfg.substeps, TORQUE, cfg.dt)
    assert cfg.saved_states == 10
    for bodies, saved in ((1, 10), (1, 1), (1, 100), (2, 10)):
        scene = copy.copy(small_and_large)
        scene.sim = dataclasses.replace(cfg, saved_states=saved)
        n = np.arange(1, saved + 1) * (cfg.substeps // saved)
        small, large = scene.part_ids.index("small"), scene.part_ids.index("large")
        if bodies == 1:
            worlds = [WorldSpec(moving=(small,), absent=(large,), force=tuple(FORCE * direction)),
                      WorldSpec(moving=(large,), absent=(small,), torque=tuple(TORQUE * axis))]
        else:  # both present, far apart
            worlds = [WorldSpec(moving=(small,), force=tuple(FORCE * direction),
                                others=(BodySpec((large,), torque=tuple(TORQUE * axis)),))]
        sim = BatchSim(scene, len(worlds), rotation=True, bodies=bodies)
        sim.load(worlds)
        for step in range(2):  # each from rest, the second from the first's end pose
            r = sim.step()
            # (pushed body's, turned body's) saved displacements and rotations
            if bodies == 1:
                assert r.traj_pos.shape == (2, saved, 3) and r.traj_rot.shape == (2, saved, 4)
                pushed_pos, turned_pos, turned_rot = r.traj_pos[0], r.traj_pos[1], r.traj_rot[1]
            else:
                assert r.traj_pos.shape == (1, 2, saved, 3) and r.traj_rot.shape == (1, 2, saved, 4)
                pushed_pos, turned_pos, turned_rot = r.traj_pos[0, 0], r.traj_pos[0, 1], r.traj_rot[0, 1]
            np.testing.assert_array_equal(r.traj_pos[..., -1, :], r.pos)
            np.testing.assert_array_equal(r.traj_rot[..., -1, :], r.rot)
            expected = (step * distance + free_flight(n, FORCE, cfg.dt))[:, None] * direction
            np.testing.assert_allclose(pushed_pos, expected, rtol=1e-4, atol=1e-4 * distance)
            turned = (step * angle + free_flight(n, TORQUE, cfg.dt))[:, None] * axis
            np.testing.assert_allclose(Rotation.from_quat(turned_rot).as_rotvec(), turned, rtol=1e-4, atol=1e-4 * angle)
            np.testing.assert_allclose(turned_pos, 0.0, atol=1e-6)
            assert np.all(r.contact_count == 0)


@pytest.mark.parametrize("saved", [7, 0, -10, 200])
def test_saved_states_must_divide_the_substeps(saved):
    with pytest.raises(ValueError, match=r"SimConfig.saved_states must be at least 1 and divide substeps \(100\)"):
        SimConfig(saved_states=saved)
    assert SimConfig(substeps=20, saved_states=5).saved_states == 5


def test_washer_on_tilted_shaft_slides_off_under_a_vertical_force(washer):
    """Paper Fig. 2: a frictionless washer follows the shaft for any force with a positive
    projection on its axis."""
    from asmwarp.separation import SeparationTest

    asm = washer.assembly
    axis = np.asarray(asm.meta["removal"]["direction"])
    tilt = np.degrees(np.arccos(axis[2]))
    assert tilt == pytest.approx(30.0, abs=1e-6)
    results = push(washer, "washer", np.array(AXES["+z"]) * FORCE, steps=40)
    iw = washer.part_ids.index("washer")
    ib = washer.part_ids.index("base")
    sep = SeparationTest(washer.bodies[iw].vertices, washer.bodies[ib].vertices, mode="hull", clearance=0.0)
    out = next(k for k, r in enumerate(results) if sep(_pose(r.pos[0])))
    travel = washer.assembly.meta["removal"]["travel"] * washer.scale
    clearance = washer.assembly.meta["params"]["clearance"] * washer.scale
    for r in results[:out]:
        along = r.pos[0] @ axis
        off_axis = np.linalg.norm(r.pos[0] - along * axis)
        # on the shaft it can only slide along the axis, within the clearance and dead zone
        assert off_axis <= clearance + washer.threshold(iw, ib) + 1e-3
    assert results[out].pos[0] @ axis >= 0.5 * travel  # it rode the shaft a long way up
    # penetration stays within the pair's adaptive threshold
    assert max(r.part_pen[0].max() for r in results) <= washer.threshold(iw, ib)
    assert all(np.isfinite(r.pos).all() for r in results)


@pytest.mark.parametrize("grids", ["peg", "peg16"])
@pytest.mark.parametrize("direction", ["+x", "-x", "+y", "-y", "-z"])
def test_peg_pushed_against_the_hole_stays_in(request, device, grids, direction):
    peg = request.getfixturevalue(grids)
    ip, ib = peg.part_ids.index("peg"), peg.part_ids.index("block")
    results = push(peg, "peg", np.array(AXES[direction]) * FORCE, steps=5)
    clearance = peg.assembly.meta["params"]["clearance"] * peg.scale
    moved = results[-1].pos[0]
    # it can travel the clearance plus the threshold's dead zone, no further
    assert np.linalg.norm(moved) <= clearance + peg.threshold(ip, ib) + 1e-3
    for r in results:
        assert np.isfinite(r.pos).all()
        assert r.part_pen[0, ib] <= peg.threshold(ip, ib)
        assert r.part_excess[0, ib] > 0.0  # the block pushed back: it is the blocking part
    assert results[-1].contact_count[0] > 0


@pytest.mark.parametrize("grids", ["peg", "peg16"])
def test_peg_pushed_along_its_axis_comes_out(request, device, grids):
    from asmwarp.separation import SeparationTest

    peg = request.getfixturevalue(grids)
    ip, ib = peg.part_ids.index("peg"), peg.part_ids.index("block")
    sep = SeparationTest(peg.bodies[ip].vertices, peg.bodies[ib].vertices, mode="hull", clearance=0.0)
    results = push(peg, "peg", np.array(AXES["+z"]) * FORCE, steps=15)
    depth = peg.assembly.meta["removal"]["travel"] * peg.scale
    out = next(k for k, r in enumerate(results) if sep(_pose(r.pos[0])))
    clearance = peg.assembly.meta["params"]["clearance"] * peg.scale
    assert results[out].pos[0, 2] >= depth - clearance  # not out before the bottom clears the top
    assert np.abs(results[out].pos[0, :2]).max() < 1e-3  # straight up
    assert max(r.part_pen[0].max() for r in results) <= peg.threshold(ip, ib)


def pose_test_at_random_poses(scenes, part: str, device, *, seed: int, npose: int, spread: float, tilt: float):
    """The geometric planners' pose test (``kernels/collide.py``) of ``part`` moving against
    the rest, at ``npose`` random poses (displacements uniform in [-spread, spread]^3 [unit],
    rotations by up to 2 * tilt [rad]), in each of ``scenes`` (the same assembly): (npose,
    nparts) penetrations per scene."""
    from asmwarp.kernels.collide import pose_penetration
    from asmwarp.kernels.types import PART_FIXED, PART_MOVING
    from asmwarp.simulation import lanes_for

    first = scenes[0]
    ip = first.part_ids.index(part)
    n = first.nparts
    rng = np.random.default_rng(seed)
    state = wp.array([int(PART_MOVING) if i == ip else int(PART_FIXED) for i in range(n)], dtype=int, device=device)
    axis = rng.normal(size=(npose, 3))
    half = rng.uniform(0.0, tilt, npose)[:, None]
    quat = np.hstack([np.sin(half) * axis / np.linalg.norm(axis, axis=1, keepdims=True), np.cos(half)])
    pos = wp.array(rng.uniform(-spread, spread, (npose, 3)).astype(np.float32), dtype=wp.vec3, device=device)
    rot = wp.array(quat.astype(np.float32), dtype=wp.quat, device=device)
    com = wp.vec3(*first.body((ip,))[1].astype(np.float32))
    pens = []
    for scene in scenes:
        out = [wp.empty((npose, n), dtype=float, device=device) for _ in range(2)] + [wp.empty(1, dtype=int, device=device)]
        pose_penetration(scene.model, state, 0.0, com, pos, rot, *out, lanes=lanes_for(device), prefix=False)
        pens.append(out[0].numpy())
    return pens


def test_float16_grids_err_by_at_most_their_rounding(device, peg, peg16):
    """Half-precision grids hold half the bytes, and the penetrations they give (the initial
    pair penetrations, the pose test at random poses around the assembled one, and a step of
    each rollout kernel) are the float32 grids' within the rounding bound: each node's value is rounded by at most 2^-11 of
    itself, so a sample (a convex combination of its cell's corners) by at most 2^-11 of the
    largest |corner|, which is at most |value| plus one cell diagonal (an SDF is 1-Lipschitz)."""
    assert peg16.model.sdf_data.dtype == wp.float16
    assert 2 * peg16.model.sdf_data.capacity == peg.model.sdf_data.capacity
    diag = max(float(np.linalg.norm(b.sdf.h)) for b in peg.bodies)
    rounding = 2.0 ** -11
    arithmetic = 1e-6  # float32 sums of coordinates within the 10-unit box

    def bound(pen):
        return rounding * (np.abs(pen) + diag) + arithmetic

    pen32, pen16 = peg.initial_penetration, peg16.initial_penetration
    assert np.all(np.abs(pen16 - pen32) <= bound(pen32))
    ip = peg.part_ids.index("peg")
    pens = pose_test_at_random_poses([peg, peg16], "peg", device, seed=5, npose=128, spread=0.3, tilt=0.05)
    a, b = (x[:, 1 - ip].astype(np.float64) for x in pens)
    npose = len(a)
    assert np.count_nonzero(a > 0.05) > npose // 4  # most poses press the peg into the block
    assert np.all(np.abs(b - a) <= bound(a)), float(np.max(np.abs(b - a) - bound(a)))
    assert np.count_nonzero(a != b) > 0  # the rounding is real, so the bound is what is tested
    # a planning step of both rollout kernels from poses pressed into the block, at rest and with
    # no action: the contact only pushes the peg back out, so the step's deepest penetration is
    # its first substep's, where both precisions start from the same state
    specs = [WorldSpec(moving=(ip,), pos=d) for d in [(0.15, 0.0, 0.0), (0.0, -0.15, 0.0), (0.1, 0.1, -0.1), (0.0, 0.0, -0.2)]]
    for bodies in (1, 2):
        steps = []
        for scene in (peg, peg16):
            sim = BatchSim(scene, len(specs), rotation=True, bodies=bodies)
            sim.load(specs)
            steps.append(sim.step().part_pen[:, 1 - ip].astype(np.float64))
        assert np.all(steps[0] > 0.05)
        assert np.all(np.abs(steps[1] - steps[0]) <= bound(steps[0]))


def test_host_grids_are_the_built_grids_and_on_the_cpu_the_models_memory(device, peg, peg16):
    """Each body's host grid holds its part's SDF as ``part_sdf`` builds it (the reference, read
    back from the cache), at the model's offset. On the CPU a float32 model keeps no second copy:
    the host grid is a read-only view of the memory the kernels sample. Float16 models keep the
    float32 host grid beside their own rounded copy."""
    is_cpu = wp.get_device(device).is_cpu
    data = peg.model.sdf_data.numpy()
    offsets = peg.model.sdf_offset.numpy()
    for b, b16, o in zip(peg.bodies, peg16.bodies, offsets, strict=True):
        ref, hit = part_sdf(b.vertices, b.faces, peg.sdf_config, device=device)
        assert hit
        np.testing.assert_array_equal(b.sdf.values, ref.values)
        np.testing.assert_array_equal(data[o:o + ref.values.size], ref.values.ravel())
        np.testing.assert_array_equal(b16.sdf.values, ref.values)
        assert b16.sdf.values.dtype == np.float32
        assert np.shares_memory(b.sdf.values, data) == is_cpu
        assert b.sdf.values.flags.writeable != is_cpu


def test_unknown_grid_precision_is_refused():
    with pytest.raises(ValueError, match="unknown grid precision 'float64'"):
        SimConfig(grid_precision="float64")


def test_hull_vertices_span_each_part(peg):
    """``PartBody.hull_vertices``, which the separation tests hull again per moving set: the
    block's are its box's 8 corners, and the peg's span the same hull as all its vertices."""
    from scipy.spatial import ConvexHull

    block = peg.bodies[peg.part_ids.index("block")]
    corners = trimesh.bounds.corners(np.array([block.vertices.min(axis=0), block.vertices.max(axis=0)]))
    assert sorted(map(tuple, block.hull_vertices.round(9))) == sorted(map(tuple, corners.round(9)))
    pin = peg.bodies[peg.part_ids.index("peg")]
    assert len(pin.hull_vertices) < len(pin.vertices)
    assert ConvexHull(pin.hull_vertices).volume == pytest.approx(ConvexHull(pin.vertices).volume, rel=1e-12)


def _pose(pos):
    m = np.eye(4)
    m[:3, 3] = pos
    return m


def test_batch_equals_separate_runs_and_is_deterministic(peg, device):
    """W worlds in one launch give the trajectories of W single-world runs, bit for bit on the CPU."""
    ip = peg.part_ids.index("peg")
    specs = [WorldSpec(moving=(ip,), force=tuple(np.array(a) * FORCE)) for a in AXES.values()]
    batch = BatchSim(peg, len(specs), rotation=True)
    batch.load(specs)
    together = [batch.step() for _ in range(2)]
    for k, spec in enumerate(specs):
        one = BatchSim(peg, 1, rotation=True)
        one.load([spec])
        alone = [one.step() for _ in range(2)]
        for a, b in zip(together, alone):
            if device == "cpu":
                np.testing.assert_array_equal(a.pos[k], b.pos[0])
                np.testing.assert_array_equal(a.rot[k], b.rot[0])
            else:  # GPU reductions may sum in another order
                np.testing.assert_allclose(a.pos[k], b.pos[0], atol=1e-5)
    again = BatchSim(peg, len(specs), rotation=True)
    again.load(specs)
    repeat = [again.step() for _ in range(2)]
    if device == "cpu":
        np.testing.assert_array_equal(repeat[-1].pos, together[-1].pos)


def test_cpu_threads_share_out_worlds_bit_for_bit():
    """A CPU step over 3 host threads (runs of 2 worlds each) gives every world the result of
    one thread, bit for bit, in the one-body and the coupled kernel; 0 resolves to this
    process's cores. (Host threads serve the CPU only, so this runs there whatever devices exist.)"""
    runs = {}
    for threads in (1, 3):
        scene = Scene.build(fixtures.peg_in_hole(), sim=SimConfig(cpu_threads=threads), device="cpu")
        ip = scene.part_ids.index("peg")
        specs = [WorldSpec(moving=(ip,), force=tuple(np.array(a) * FORCE)) for a in AXES.values()]
        for bodies in (1, 2):  # the one-body kernel and the coupled one
            sim = BatchSim(scene, len(specs), rotation=True, bodies=bodies)
            assert sim.threads == threads
            sim.load(specs)
            runs[threads, bodies] = [sim.step() for _ in range(2)]
    for bodies in (1, 2):
        for a, b in zip(runs[1, bodies], runs[3, bodies]):
            for field in ("pos", "rot", "part_pen", "part_excess", "contact_count"):
                np.testing.assert_array_equal(getattr(b, field), getattr(a, field))
    assert cpu_threads(0) == len(os.sched_getaffinity(0))
    with pytest.raises(ValueError, match="cpu_threads"):
        cpu_threads(-1)


def test_cluster_order_makes_compact_full_clusters():
    """Clusters are a permutation of the points in full runs (the last may be short), every
    point lies within its cluster's ball, and the balls are far tighter than runs of the sorted
    input (the order np.unique gives)."""
    rng = np.random.default_rng(0)
    points = np.unique(np.round(rng.uniform(-5.0, 5.0, (1000, 3)), 9), axis=0)
    size = 32
    order = cluster_order(points, size)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(points)))
    centers, radii = cluster_bounds(points[order], size)
    assert len(radii) == -(-len(points) // size)
    for k, (c, r) in enumerate(zip(centers, radii)):
        run = points[order][k * size:(k + 1) * size]
        assert np.all(np.linalg.norm(run - c, axis=1) <= r * (1.0 + 1e-12))
    _, sorted_radii = cluster_bounds(points, size)
    # 32 uniform points of a 1000-point cube: a compact cluster spans about 10 / (1000/32)^(1/3)
    assert np.median(radii) < 0.5 * np.median(sorted_radii)
    with pytest.raises(ValueError, match="cluster size"):
        cluster_order(points, 0)


def test_cluster_cull_skips_no_contact(device, peg):
    """Culling whole clusters by their balls changes no result, bit for bit: the same steps with
    balls too large to miss anything (every cluster tested point by point) agree exactly, in the
    one-body and the coupled kernel, and the pose test of the geometric planners at random poses.
    The real balls do cull: some of the hole's clusters miss the peg's box at rest."""
    ip = peg.part_ids.index("peg")
    model = peg.model
    huge = wp.full(model.cluster_radius.shape, 1.0e30, dtype=float, device=model.cluster_radius.device)
    no_cull = dataclasses.replace(peg, model=dataclasses.replace(model, cluster_radius=huge))
    specs = [WorldSpec(moving=(ip,), force=tuple(np.array(a) * FORCE), torque=tuple(np.array(a) * 3.0 * FORCE))
             for a in AXES.values()]
    for bodies in (1, 2):
        runs = []
        for scene in (peg, no_cull):
            sim = BatchSim(scene, len(specs), rotation=True, bodies=bodies)
            sim.load(specs)
            runs.append([sim.step() for _ in range(2)])
        for a, b in zip(*runs):
            for field in ("pos", "rot", "part_pen", "part_excess", "contact_count"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # the geometric planners' pose test (kernels/collide.py) culls the same way
    npose = 64
    pens = pose_test_at_random_poses([peg, no_cull], "peg", device, seed=3, npose=npose, spread=8.0, tilt=0.2)
    np.testing.assert_array_equal(pens[0], pens[1])
    assert 0 < np.count_nonzero(pens[0][:, 1 - ip]) < npose
    ih = 1 - ip
    lo, hi = model.box_lo.numpy()[ip], model.box_hi.numpy()[ip]
    k0, k1 = model.cluster_start.numpy()[ih:ih + 2]
    centers, radii = model.cluster_center.numpy()[k0:k1], model.cluster_radius.numpy()[k0:k1]
    outside = np.any((centers < lo - radii[:, None]) | (centers > hi + radii[:, None]), axis=1)
    assert 0 < outside.sum() < len(outside)


def test_lanes_must_split_into_whole_cluster_groups(peg):
    """Threads per world share out clusters in groups of the cluster width (32), so a count
    that leaves a partial group (48) or none (0) is refused before any launch, and so is one
    whose block would need more registers than a GPU has (512, 1024: CUDA error 701 on an H100);
    one group or less (16, 32) and whole multiples up to 256 are taken."""
    for lanes in (0, 48, 100, 512, 1024):
        with pytest.raises(ValueError, match="lanes must be"):
            BatchSim(peg, 1, rotation=False, lanes=lanes)
    for lanes in (16, 32, 64, 256):
        assert BatchSim(peg, 1, rotation=False, lanes=lanes).lanes == lanes


def test_blocks_per_sm_must_be_a_built_variant(peg):
    """``SimConfig.cuda_blocks_per_sm`` picks a prebuilt kernel variant or 0 (per launch), so a
    value with none (-1, 4) is refused with the field's name before any launch, on every device."""
    for blocks in (-1, 4):
        scene = copy.copy(peg)
        scene.sim = dataclasses.replace(peg.sim, cuda_blocks_per_sm=blocks)
        with pytest.raises(ValueError, match="cuda_blocks_per_sm"):
            BatchSim(scene, 1, rotation=False)


@pytest.mark.parametrize(("nworld", "lanes", "build"), [
    (96, 256, 1), (131, 256, 1), (263, 256, 1),  # at most one 256-lane world per SM: no register cap
    (264, 256, 2), (395, 256, 2), (396, 256, 3), (8192, 256, 3),  # k worlds per SM, up to the last build
    (1024, 32, 1), (1024, 64, 2), (1024, 128, 3),  # 7 worlds per SM of 224, 448, 896 threads
])
def test_blocks_per_sm_per_launch_holds_the_threads_each_sm_gets(nworld, lanes, build):
    """Auto (0) picks the least register-capped build whose k * 256 threads per SM hold the
    ``nworld // SMs`` worlds of ``lanes`` threads each SM gets (132 SMs, an H100); an explicit
    build is used as given."""
    from asmwarp.kernels.rollout import BLOCKS_PER_SM, BLOCKS_PER_SM_AUTO, resident_blocks

    assert resident_blocks(BLOCKS_PER_SM_AUTO, nworld, lanes, 132) == build
    assert SimConfig().cuda_blocks_per_sm == BLOCKS_PER_SM_AUTO
    for fixed in BLOCKS_PER_SM:
        assert resident_blocks(fixed, nworld, lanes, 132) == fixed


def two_steps_of_each_push(scene: Scene, lanes: int | None = None) -> list:
    """Two planning steps of the peg pushed along each of the 6 axes, one world per push."""
    ip = scene.part_ids.index("peg")
    sim = BatchSim(scene, len(AXES), rotation=True, lanes=lanes)
    sim.load([WorldSpec(moving=(ip,), force=tuple(np.array(a) * FORCE)) for a in AXES.values()])
    return [sim.step() for _ in range(2)]


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device (the variants differ in registers only)")
@pytest.mark.parametrize("blocks", [2, 3])
def test_cuda_blocks_per_sm_change_no_result(blocks):
    """The kernel built for more resident blocks per SM (fewer registers, spills to local
    memory) is the same PTX but for its launch bounds, so its trajectories are bit-identical to
    the default build's."""
    runs = [two_steps_of_each_push(Scene.build(fixtures.peg_in_hole(), sim=SimConfig(cuda_blocks_per_sm=b), device="cuda:0"))
            for b in (1, blocks)]
    for a, b in zip(*runs):
        np.testing.assert_array_equal(b.pos, a.pos)
        np.testing.assert_array_equal(b.part_pen, a.part_pen)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device (lanes are a GPU launch's threads per world)")
@pytest.mark.parametrize("lanes", [64, 128])
def test_cuda_threads_per_world_change_only_the_summation_order(lanes):
    """A world's trajectory on a GPU does not depend on how many threads share out its points
    (the block size of the tiled launch) beyond what the planner can resolve. The lane count
    reorders the per-world sums (float32 rounding, about 1e-7 relative), and 200 stiff substeps
    of a peg rattling sideways in a frictionless hole amplify that: on an H100 (2026-12-21) 64
    lanes moved one sideways coordinate 3.6e-5 from the default's. The planner tells states
    apart at 0.05 (``translation_threshold``) and penetrations at the 0.01 collision margin, so
    the runs must agree to 1% of that margin."""
    scene = Scene.build(fixtures.peg_in_hole(), device="cuda:0")
    runs = [two_steps_of_each_push(scene, lanes=n) for n in (None, lanes)]
    resolved = 0.01 * scene.sim.collision_margin
    for a, b in zip(*runs):
        np.testing.assert_allclose(b.pos, a.pos, atol=resolved)
        np.testing.assert_allclose(b.part_pen, a.part_pen, atol=resolved)


def test_initial_overlap_up_to_the_threshold_launches_nothing(device):
    """CAD parts that interpenetrate at rest (here by 0.03) stay put with no action, and a push
    into the overlap meets the penalty beyond the adaptive threshold only."""
    a = trimesh.creation.box((2.0, 2.0, 2.0))
    b = trimesh.creation.box((2.0, 2.0, 2.0))
    b.apply_translation((2.0 - 0.03, 0.0, 0.0))
    scene = Scene.build(assembly_from_meshes("overlap", {"a": a, "b": b}), device=device)
    overlap = 0.03 * scene.scale
    assert scene.initial_penetration[0, 1] == pytest.approx(overlap, abs=2e-3)
    rest = push(scene, "a", (0.0, 0.0, 0.0), steps=3)
    np.testing.assert_allclose(rest[-1].pos[0], 0.0, atol=1e-6)
    pressed = push(scene, "a", (FORCE, 0.0, 0.0), steps=5)
    assert all(np.isfinite(r.pos).all() for r in pressed)
    # an overlap past the dead zone widens the pair's dead zone to its cap (the overlap plus the
    # skin is more): it may close that, then the penalty holds it, a sink of at most m a / k_n
    # (one contact carrying the whole push)
    sim = scene.sim
    slack = scene.model.pair_slack.numpy()
    widened = (sim.overlap_dead_zone_fraction - sim.dead_zone_fraction) * sim.collision_margin
    assert slack[0, 1] == slack[1, 0] == pytest.approx(widened)
    sink = sim.body_mass * FORCE / sim.contact_stiffness
    assert pressed[-1].pos[0, 0] <= scene.model.contact_allowance + slack[0, 1] + sink
    assert max(r.part_pen[0].max() for r in pressed) <= scene.threshold(0, 1)


@pytest.fixture(scope="module")
def sunk_bar(device):
    """A bar whose bottom is sunk 0.05 into a 2-cube's top where it lies over it (x in [0, 1]) and
    hangs free past the cube's edge (x in [1, 3]): its overhanging bottom is 0 deep at rest."""
    cube = trimesh.creation.box(bounds=[[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    bar = trimesh.creation.box(bounds=[[0.0, -0.5, 0.95], [3.0, 0.5, 1.5]])
    return Scene.build(assembly_from_meshes("sunk_bar", {"cube": cube, "bar": bar}), device=device)


def test_a_push_does_not_deepen_an_overlap_at_rest(sunk_bar):
    """Each point keeps its own depth at rest as its limit (issue 29 item 5): sliding the bar
    towards the cube would sink its overhanging bottom, 0 deep at rest, to the sunk part's depth
    (0.125 unit here, 12x the margin), which one limit per pair allows; per point it is blocked.
    Lifting it, or sliding it the other way, where no point goes deeper, is free flight."""
    scene = sunk_bar
    sunk = 0.05 * scene.scale
    assert scene.initial_penetration[0, 1] == pytest.approx(sunk, abs=2e-3)
    ibar = scene.part_ids.index("bar")
    bar_points = scene.model.point_rest_depth.numpy()[scene.model.point_start.numpy()[ibar]:][:len(scene.bodies[ibar].points)]
    # depths are taken below the contact skin: the sunk bottom's is sunk + skin
    assert bar_points.min() == 0.0 and bar_points.max() == pytest.approx(sunk + scene.sim.contact_skin, abs=2e-3)
    free = FORCE * scene.sim.dt ** 2 * scene.sim.substeps * (scene.sim.substeps + 1) / 2  # 0.505 unit a step
    rest = push(scene, "bar", (0.0, 0.0, 0.0), steps=2)
    np.testing.assert_allclose(rest[-1].pos[0], 0.0, atol=1e-6)
    for axis in ("+z", "+x"):
        moved = push(scene, "bar", FORCE * np.array(AXES[axis], float), steps=1)[-1].pos[0]
        np.testing.assert_allclose(moved, free * np.array(AXES[axis], float), rtol=1e-3, atol=1e-5)
    blocked = push(scene, "bar", (-FORCE, 0.0, 0.0), steps=3)
    assert abs(blocked[-1].pos[0, 0]) <= scene.sim.collision_margin
    assert blocked[-1].part_excess[0].max() > 0.0  # the cube pushed back
    # the pose test of the geometric planners takes the same per-point limits
    from asmwarp.kernels.collide import pose_penetration
    from asmwarp.kernels.types import PART_FIXED, PART_MOVING
    from asmwarp.simulation import lanes_for

    d = scene.device
    state = wp.array([int(PART_MOVING) if i == ibar else int(PART_FIXED) for i in range(scene.nparts)], dtype=int, device=d)
    shifts = np.array([[0, 0, 0], [0, 0, 0.3], [0.3, 0, 0], [-0.3, 0, 0]], np.float32)
    rot = wp.array(np.tile(np.array([0, 0, 0, 1], np.float32), (4, 1)), dtype=wp.quat, device=d)
    out = [wp.empty((4, scene.nparts), dtype=float, device=d) for _ in range(2)] + [wp.empty(1, dtype=int, device=d)]
    com = wp.vec3(*scene.body((ibar,))[1].astype(np.float32))
    pose_penetration(scene.model, state, scene.model.contact_allowance, com, wp.array(shifts, dtype=wp.vec3, device=d),
                     rot, *out, lanes=lanes_for(d), prefix=False)
    excess = out[1].numpy().max(axis=1)
    assert list(excess > 0.0) == [False, False, False, True]
    # the overhang sunk to the cube's top (no skin in the pose test), less the allowance of its
    # limit: the dead zone, widened to its cap for this pair (it overlaps far more)
    widened = scene.model.contact_allowance + scene.model.pair_slack.numpy()[0, 1]
    assert scene.model.pair_slack.numpy()[0, 1] > 0.0
    assert excess[3] == pytest.approx(sunk - widened, abs=5e-3)


@pytest.mark.parametrize("widened", [True, False])
def test_a_shallow_cad_overlap_widens_its_pairs_dead_zone(device, widened):
    """A bar sunk 0.004 unit into a 2-cube's top (past the 0.0025 dead zone, less than the cap
    of 0.0075 less the skin) is a CAD overlap: its pair's dead zone becomes the overlap plus the
    skin, so sliding the bar over the cube, which sinks its overhang no deeper than its sunk part
    sits at rest, is free flight (a nut's thread turning into the flank drawn into the bolt's).
    With the widening off (the cap at the plain dead zone) the overhang's first points past the
    cube's edge are pushed up at once, and the bar is thrown off the cube."""
    sim = SimConfig() if widened else SimConfig(overlap_dead_zone_fraction=SimConfig().dead_zone_fraction)
    sunk = 0.004  # [unit]; the assembly's box is 4 input units long: 2.5 units per input unit
    cube = trimesh.creation.box(bounds=[[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    bar = trimesh.creation.box(bounds=[[0.0, -0.5, 1.0 - sunk / 2.5], [3.0, 0.5, 1.5]])
    scene = Scene.build(assembly_from_meshes("shallow_bar", {"cube": cube, "bar": bar}), sim=sim, device=device)
    assert scene.scale == pytest.approx(2.5)
    assert scene.initial_penetration[0, 1] == pytest.approx(sunk, abs=1e-4)
    slack = scene.model.pair_slack.numpy()[0, 1]
    assert slack == pytest.approx(sunk if widened else 0.0, abs=1e-4)
    moved = push(scene, "bar", (-FORCE, 0.0, 0.0), steps=1)[-1]
    if widened:
        np.testing.assert_allclose(moved.pos[0], (-free_flight(sim.substeps, FORCE, sim.dt), 0.0, 0.0),
                                   rtol=1e-6, atol=1e-6)
        assert moved.part_pen[0].max() <= scene.threshold(0, 1)
        assert moved.part_excess[0].max() == 0.0  # no point went past its limit
    else:  # the cube pushed the overhang up as it passed the edge and threw the bar clear
        assert moved.pos[0, 2] > sunk


def test_an_impact_is_seen_in_its_saved_state_and_the_step_is_cut_before_it(device):
    """A cube pushed from rest at 100 unit/s^2 moves a h^2 k (k + 1) / 2 in k substeps. The gap
    to the wall is set so that its face passes the depth where contact starts acting (its limit:
    the dead zone less the skin, past the wall's surface) only in substep n = 95, at about
    a h n = 9.5 unit/s, by 0.9 of that substep's travel: that much overshoot happens before
    contact can push back, so it shows in the last saved state's excess only, and a planner
    keeps the nine saved states before it."""
    from asmwarp.device_model import POSE_ROUND_OFF
    from asmwarp.search import RemovalProblem

    sim = SimConfig()
    n = 95
    travel = lambda k: FORCE * sim.dt ** 2 * k * (k + 1) / 2  # noqa: E731
    engage = sim.dead_zone_fraction * sim.collision_margin + POSE_ROUND_OFF - sim.contact_skin
    gap_sim = travel(n - 1) - engage + 0.1 * (travel(n) - travel(n - 1))
    gap = gap_sim * 4.0 / (sim.box_size - gap_sim)  # the input gap that scales to gap_sim
    wall = trimesh.creation.box(bounds=[[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    cube = trimesh.creation.box(bounds=[[1.0 + gap, -1.0, -1.0], [3.0 + gap, 1.0, 1.0]])
    scene = Scene.build(assembly_from_meshes("wall", {"wall": wall, "cube": cube}), device=device)
    assert (1.0 + gap - 1.0) * scene.scale == pytest.approx(gap_sim)
    assert scene.model.contact_allowance == pytest.approx(engage + sim.contact_skin)
    r = push(scene, "cube", (-FORCE, 0.0, 0.0), steps=1)[0]
    every = sim.substeps // sim.saved_states
    hit = (n - 1) // every  # the saved interval of the impact
    np.testing.assert_array_equal(r.traj_excess[0, :hit], 0.0)
    speed = FORCE * sim.dt * n
    assert r.traj_excess[0, hit] == pytest.approx(travel(n) - gap_sim - engage, abs=2e-4)
    assert r.traj_excess[0, hit] <= speed * sim.dt
    problem = RemovalProblem(scene, (scene.part_ids.index("cube"),), (), SearchConfig(), rotation=False)
    assert problem.overshoot_limit < r.traj_excess[0, hit]
    pos, rot, sub_pos, sub_rot, share = problem.kept_step(r, 0)
    assert len(sub_pos) == hit and r.kept_states(0, problem.overshoot_limit) == hit
    np.testing.assert_allclose(pos, r.traj_pos[0, hit - 1])
    kept = hit * every
    assert share == pytest.approx(kept * (kept + 1) / (sim.substeps * (sim.substeps + 1)))
    np.testing.assert_allclose(pos[0], -FORCE * sim.dt ** 2 * kept * (kept + 1) / 2, rtol=1e-4)


def test_contact_points_are_dense_where_parts_meet(device):
    """Faces within ``contact_band`` of another part get points ``contact_edge`` apart, so every
    point of them lies within contact_edge / sqrt(3) of a contact point (the farthest a point of
    a triangle with edges at most e can be from its corners); faces far from any part keep the
    coarse ``max_edge`` spacing."""
    from scipy.spatial import cKDTree

    a = trimesh.creation.box(bounds=[[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    b = trimesh.creation.box(bounds=[[2.04, 0.0, 0.0], [4.04, 2.0, 2.0]])
    scene = Scene.build(assembly_from_meshes("pair", {"a": a, "b": b}), device=device)
    cfg = scene.sim
    ia = scene.part_ids.index("a")
    tree = cKDTree(scene.bodies[ia].points)
    rng = np.random.default_rng(0)
    lo, hi = scene.bodies[ia].vertices.min(axis=0), scene.bodies[ia].vertices.max(axis=0)
    uv = lo[1:] + rng.random((2000, 2)) * (hi[1:] - lo[1:])
    near = np.column_stack([np.full(len(uv), hi[0]), uv])  # the face 0.1 unit from b
    far = np.column_stack([np.full(len(uv), lo[0]), uv])  # the face 4.9 units from b
    assert tree.query(near)[0].max() <= cfg.contact_edge / np.sqrt(3.0) + 1e-6
    assert tree.query(far)[0].max() > cfg.contact_edge / np.sqrt(3.0)
    assert tree.query(far)[0].max() <= cfg.max_edge / np.sqrt(3.0) + 1e-6


def test_stiff_contact_is_stable_where_explicit_euler_is_not(peg):
    """Thousands of contacts at k_n = 1e6 and dt = 1e-3: dt * sqrt(N k_n / m) >> 2, far past the
    explicit limit, and the implicit step stays bounded while the peg is driven hard into the floor."""
    force = 50 * FORCE
    results = push(peg, "peg", (0.0, 0.0, -force), steps=5)
    n = results[-1].contact_count[0]
    assert peg.sim.dt * np.sqrt(n * peg.sim.contact_stiffness / peg.sim.body_mass) > 2.0
    ib, ip = peg.part_ids.index("block"), peg.part_ids.index("peg")
    gap = peg.assembly.meta["params"]["clearance"] * peg.scale + peg.threshold(ip, ib)
    impact_speed = np.sqrt(2.0 * force / peg.sim.body_mass * gap)
    for r in results:
        assert np.isfinite(r.pos).all() and np.isfinite(r.rot).all()
        # the first impact overshoots by at most one step of travel, no blow-up
        assert r.part_excess[0, ib] <= impact_speed * peg.sim.dt
    # pushes that start in contact (from rest) meet no impact: one point alone would hold
    # the force with a depth of F / k_n
    assert results[-1].part_excess[0, ib] <= force / peg.sim.contact_stiffness
