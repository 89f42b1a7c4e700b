"""Batched penalty-contact rollout: one planning step (many substeps) of every world in one launch.

Physics (paper §4.1): the vertices of each shape are contact points tested against the other
shape's SDF, in both directions, between the world's moving rigid body and its fixed parts
(``kernels/contact.py``). A point that penetrates deeper than its own limit (its depth at rest
plus ``Model.contact_allowance``) gets the normal force ``f = (k_n - k_d * ddot) * e * n``
(e: excess penetration, n: the SDF's unit gradient).
Frictionless, no gravity. The action (``Data.force/torque``) is an acceleration, as in the
official code (RedMax multiplies the external wrench by the body's mass matrix): the applied
wrench is ``m a`` and ``I_world alpha`` with ``I_world = R I_body R^T`` at each substep's
rotation, so an action moves every free body alike, whatever its mass or inertia.

Integration is backward Euler with the contact stiffness linearised, as the paper's BDF1:
``(M + h^2 k_n sum a a^T + h k_d sum e a a^T) v' = M v + h F``, with ``a = [n; r x n]`` per
contact and F the contact wrench plus the applied one, then ``x' = x + h v'``. It is stable at
k_n = 1e6, h = 1e-3 with thousands of contacts, where an explicit step blows up. The 6x6 solve
uses the 3x3 Schur complement.

Each part's points come in spatially compact clusters (``Model.cluster_*``); a cluster whose
bounding ball misses the other part's box is skipped with one test. On a GPU the kernel is
tiled: a block of ``block_dim`` lanes per world shares out the clusters, a group of 32 lanes (a
warp) per cluster (``cluster_lanes``), and ``tile_sum`` reduces the per-lane sums. All lanes
integrate the body redundantly from the reduced sums, so there is no host sync and no second
launch inside a planning step. Every ``nsubstep / K`` substeps, lane 0 writes the body's pose
into ``Data.traj_pos/traj_rot`` (K saved states, the last the step's end). The same source,
built with ``tiled`` off, is one thread per world with no tile operation: the CPU's form, which
host threads can run at once over disjoint worlds (Warp's CPU tile storage is one static pointer
per module, so concurrent tiled CPU launches would corrupt each other).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import warp as wp

from .contact import (
    MAX_LANES,
    Lanes,
    box_overlap,
    check_lanes,
    cluster_lanes,
    moved_box,
    moving_body_contacts,
    pair_contacts,
    set_body_row,
)
from .threads import run_slabs
from .types import (
    ACC_LEN,
    BODIES_ACC_LEN,
    BODIES_DOF,
    DATA_STRUCT,
    GRID_DTYPES,
    MAX_BODIES,
    PART_ABSENT,
    PART_MOVING,
    Data,
    Model,
    grid_kernel,
    mat_bodies,
    vec_acc,
    vec_bodies,
    vec_bodies_acc,
)

wp.set_module_options({"enable_backward": False})

MIN_ANGLE = wp.constant(1.0e-12)
"""Rotation angles below this [rad] are treated as no rotation."""
MIN_PIVOT = wp.constant(1.0e-30)
"""Floor of a Cholesky pivot: the coupled system is positive definite (mass on its diagonal), so
this only keeps round-off from taking the square root of a negative number."""
BLOCKS_PER_SM = (1, 2, 3)
"""Resident blocks per SM the tiled one-body rollout kernel is built for (``launch_bounds``
(MAX_LANES, k)): 1 leaves its registers per thread to the compiler (one 256-lane world per SM);
2 and 3 cap them so that two or three worlds share an SM, spilling the rest to local memory.
The same source in every variant, and bit-identical trajectories (a CUDA test). More blocks win
where there are more worlds than SMs and lose below, where the extra blocks find no world to
run and only the spills remain (the counts and times: ``benchmarks/RESULTS.md``, "register
cap")."""
BLOCKS_PER_SM_AUTO = 0
"""``SimConfig.cuda_blocks_per_sm`` value that picks the build per launch (``resident_blocks``)."""


def check_blocks_per_sm(blocks: int) -> None:
    """Raise ValueError unless the tiled rollout kernel is built for ``blocks`` resident blocks
    per SM, or ``blocks`` is ``BLOCKS_PER_SM_AUTO``."""
    if blocks != BLOCKS_PER_SM_AUTO and blocks not in BLOCKS_PER_SM:
        raise ValueError(f"SimConfig.cuda_blocks_per_sm must be {BLOCKS_PER_SM_AUTO} (per launch) or one of "
                         f"{BLOCKS_PER_SM}, got {blocks}")


def resident_blocks(blocks_per_sm: int, nworld: int, lanes: int, sm_count: int) -> int:
    """The build (``BLOCKS_PER_SM``) a launch of ``nworld`` worlds of ``lanes`` threads each, one
    block a world, on a GPU of ``sm_count`` SMs uses for ``SimConfig.cuda_blocks_per_sm =
    blocks_per_sm``. Auto: the build for k blocks of MAX_LANES holds k * MAX_LANES threads per SM
    within its register cap, and the batch fills ``nworld // sm_count`` worlds of ``lanes``
    threads on each SM, so the fewest k that holds them. A batch that fills no more than one
    256-lane world's threads per SM keeps the unspilled kernel: sharing an SM gains it nothing."""
    check_blocks_per_sm(blocks_per_sm)
    if blocks_per_sm != BLOCKS_PER_SM_AUTO:
        return blocks_per_sm
    threads_per_sm = (nworld // max(sm_count, 1)) * lanes
    return min(max(-(-threads_per_sm // MAX_LANES), BLOCKS_PER_SM[0]), BLOCKS_PER_SM[-1])


@wp.func
def integrate_rotation(q: wp.quat, w: wp.vec3, dt: float):
    """Rotation q advanced by angular velocity w (world frame) over dt."""
    angle = wp.length(w) * dt
    if angle > MIN_ANGLE:
        return wp.normalize(wp.quat_from_axis_angle(w / wp.length(w), angle) * q)
    return q


@wp.func
def sym33(a: float, b: float, c: float, xy: float, xz: float, yz: float):
    return wp.mat33(a, xy, xz, xy, b, yz, xz, yz, c)


@wp.func
def one_body_velocity(tot: vec_acc, fm: wp.vec3, ta: wp.vec3, m: float, ib: wp.mat33, v: wp.vec3, w: wp.vec3,
                      q: wp.quat, kn: float, dt: float, rotation: int):
    """The backward-Euler velocities (v', w') of one body from the reduced contact sums ``tot``
    (``ACC_LEN``), the applied force ``fm`` and angular acceleration ``ta``, its mass m and body
    inertia ib at rotation q: A v' = M v + h F with A = M + h^2 kn S (damping, zero by default,
    acts through ddot in the sums). Without rotation only v' is solved and w comes back as given."""
    f = wp.vec3(tot[0], tot[1], tot[2]) + fm
    sff = sym33(tot[6], tot[7], tot[8], tot[9], tot[10], tot[11])
    kh2 = kn * dt * dt
    a11 = wp.identity(3, dtype=float) * m + sff * kh2
    b1 = v * m + f * dt
    if rotation == 0:
        return wp.inverse(a11) * b1, w
    rm = wp.quat_to_matrix(q)
    iw = rm * ib * wp.transpose(rm)
    tq = wp.vec3(tot[3], tot[4], tot[5]) + iw * ta  # the action is an angular acceleration
    stt = sym33(tot[12], tot[13], tot[14], tot[15], tot[16], tot[17])
    sft = wp.mat33(tot[18], tot[19], tot[20], tot[21], tot[22], tot[23], tot[24], tot[25], tot[26])
    a12 = sft * kh2
    a22 = iw + stt * kh2
    b2 = iw * w + tq * dt
    a11i = wp.inverse(a11)
    schur = a22 - wp.transpose(a12) * a11i * a12
    w_new = wp.inverse(schur) * (b2 - wp.transpose(a12) * (a11i * b1))
    return a11i * (b1 - a12 * w_new), w_new


def _rollout_kernel(tiled: bool, grid, blocks: int = 1) -> wp.Kernel:
    """The one-body rollout kernel: ``tiled`` for a GPU (a block of lanes per world, launched
    with ``wp.launch_tiled``), else one thread per world with no tile operation (``wp.launch``),
    which several host threads may run at once on the CPU (see ``rollout``); ``grid`` is the
    storage type of ``sdf_data`` (``grid_kernel``); ``blocks`` > 1 builds it for that many
    resident blocks per SM (``BLOCKS_PER_SM``)."""

    def rollout_kernel(model: int, data: int, kn: float, kd: float, dt: float, nsubstep: int, rotation: int):
        """Advance each world of ``data`` (a ``DATA_STRUCT``) by ``nsubstep`` steps of ``dt``
        among the parts of ``model`` (a ``MODEL_STRUCTS`` struct; both typed by grid_kernel).
        Launch with dim = nworld (the tiled form with ``wp.launch_tiled``)."""
        if wp.static(tiled):
            worldid, lane = wp.tid()
            lanes = cluster_lanes(lane, wp.block_dim(), model.cluster_width)
        else:
            worldid = wp.tid()
            lane = 0
            lanes = cluster_lanes(0, 1, model.cluster_width)
        first = data.part_first[worldid]
        nparts = data.part_count[worldid]
        c = data.com[worldid]
        m = data.mass[worldid]
        fm = data.force[worldid] * m  # the action is an acceleration: F = m a
        ta = data.torque[worldid]
        x = data.pos[worldid]
        q = data.rot[worldid]
        v = data.lin_vel[worldid]
        w = data.ang_vel[worldid]
        if rotation == 0:
            ta = wp.vec3(0.0)
            w = wp.vec3(0.0)
        count = int(0)
        every = nsubstep // data.traj_pos.shape[1]  # substeps between saved states (rollout checks it divides)
        for step in range(nsubstep):
            acc, worst = moving_body_contacts(vec_acc(), model, lanes, data.part_state, worldid, first, nparts,
                                              model.contact_allowance, model.contact_skin, 0.0, c, x, q,
                                              set_body_row(vec_bodies(), 0, v, w), kn, kd, 1.0,
                                              data.part_pen, data.part_excess, worldid)
            if worst > 0.0:
                wp.atomic_max(data.traj_excess, worldid, step // every, worst)
            if wp.static(tiled):
                tot = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
            else:
                tot = acc
            count = int(tot[ACC_LEN - 1])
            v, w = one_body_velocity(tot, fm, ta, m, data.inertia[worldid], v, w, q, kn, dt, rotation)
            if rotation != 0:
                q = integrate_rotation(q, w, dt)
            x = x + v * dt
            if lane == 0 and (step + 1) % every == 0:  # every lane holds the same state
                data.traj_pos[worldid, (step + 1) // every - 1] = x
                data.traj_rot[worldid, (step + 1) // every - 1] = q
        if lane == 0:
            data.pos[worldid] = x
            data.rot[worldid] = q
            data.lin_vel[worldid] = v
            data.ang_vel[worldid] = w
            data.contact_count[worldid] = count

    if blocks == 1:
        return grid_kernel(rollout_kernel, f"rollout_kernel_{'tiled' if tiled else 'thread'}", grid)
    return grid_kernel(rollout_kernel, f"rollout_kernel_tiled_b{blocks}", grid, launch_bounds=(MAX_LANES, blocks))


@wp.func
def spd_solve(a: mat_bodies, b: vec_bodies):
    """x = a^-1 b for a symmetric positive definite a, by Cholesky (a = L L^T)."""
    n = BODIES_DOF
    lo = mat_bodies()
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= lo[j, k] * lo[j, k]
        d = wp.sqrt(wp.max(d, MIN_PIVOT))
        lo[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= lo[i, k] * lo[j, k]
            lo[i, j] = t / d
    y = vec_bodies()
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= lo[i, k] * y[k]
        y[i] = t / lo[i, i]
    x = vec_bodies()
    for ii in range(n):
        i = n - 1 - ii
        t = y[i]
        for k in range(i + 1, n):
            t -= lo[k, i] * x[k]
        x[i] = t / lo[i, i]
    return x


@wp.func
def body_select(b: int, a0: wp.vec3, a1: wp.vec3):
    return wp.where(b == 0, a0, a1)


@wp.func
def bodies_contacts(acc: vec_bodies_acc, model: Any, lanes: Lanes, data: DATA_STRUCT, worldid: int,
                    c0: wp.vec3, c1: wp.vec3, x0: wp.vec3, x1: wp.vec3, q0: wp.quat, q1: wp.quat,
                    vel: vec_bodies, kn: float, kd: float, turn: float):
    """Every pair of world ``worldid`` whose boxes meet, of a part of a moving body (body b's
    parts: ``data.part_state`` PART_MOVING + b, at centre c_b, displacement x_b, rotation q_b)
    and a part of a later body or a fixed part, among the world's parts (``data.part_first``,
    ``part_count``: column j is the model's part first + j), as ``pair_contacts``. Writes the
    deepest penetration and excess of each pair into ``data.part_pen``/``part_excess`` for the
    second part, and for the first too where both move. Returns the accumulator and the deepest
    excess over every pair [unit]."""
    worst = float(0.0)
    first = data.part_first[worldid]
    count = data.part_count[worldid]
    for ja in range(count):
        sa = data.part_state[worldid, ja]
        if sa < PART_MOVING:
            continue
        pa = first + ja
        ba = sa - PART_MOVING
        ca = body_select(ba, c0, c1)
        xa = body_select(ba, x0, x1)
        qa = wp.where(ba == 0, q0, q1)
        alo, ahi = moved_box(model.box_lo[pa], model.box_hi[pa], ca, xa, qa)
        for jb in range(count):
            sb = data.part_state[worldid, jb]
            if sb == PART_ABSENT:
                continue
            pb = first + jb
            bb = int(-1)
            cb = wp.vec3(0.0)
            xb = wp.vec3(0.0)
            qb = wp.quat_identity()
            if sb >= PART_MOVING:
                bb = sb - PART_MOVING
                if bb <= ba:  # same body, or a pair of bodies met from the other side
                    continue
                cb = body_select(bb, c0, c1)
                xb = body_select(bb, x0, x1)
                qb = wp.where(bb == 0, q0, q1)
            blo, bhi = moved_box(model.box_lo[pb], model.box_hi[pb], cb, xb, qb)
            if not box_overlap(alo, ahi, blo, bhi):
                continue
            acc, pen, exc = pair_contacts(acc, model, lanes, model.contact_allowance, model.contact_skin, 0.0,
                                          pa, ba, ca, xa, qa, alo, ahi, pb, bb, cb, xb, qb, blo, bhi,
                                          vel, kn, kd, turn)
            if pen > 0.0:
                wp.atomic_max(data.part_pen, worldid, jb, pen)
                if bb >= 0:
                    wp.atomic_max(data.part_pen, worldid, ja, pen)
            if exc > 0.0:
                wp.atomic_max(data.part_excess, worldid, jb, exc)
                worst = wp.max(worst, exc)
                if bb >= 0:
                    wp.atomic_max(data.part_excess, worldid, ja, exc)
    return acc, worst


@wp.func
def bodies_velocity(tot: vec_bodies_acc, data: DATA_STRUCT, worldid: int, q0: wp.quat, q1: wp.quat,
                    v0: wp.vec3, v1: wp.vec3, w0: wp.vec3, w1: wp.vec3, kn: float, dt: float, turn: float):
    """The backward-Euler velocities of every body of world ``worldid`` (``vec_bodies``: v_b,
    w_b per body) from the reduced sums ``tot`` (``BODIES_ACC_LEN``): A V' = M V + h F with
    A = M + h^2 kn S; ``turn`` 0 (no rotation) makes the angular rows identity and zero."""
    kh2 = kn * dt * dt
    a = mat_bodies()
    rhs = vec_bodies()
    idx = BODIES_DOF
    for r in range(BODIES_DOF):
        for c in range(r, BODIES_DOF):
            a[r, c] = tot[idx] * kh2
            a[c, r] = a[r, c]
            idx += 1
        rhs[r] = tot[r] * dt
    for b in range(MAX_BODIES):
        k = worldid * MAX_BODIES + b
        m = data.mass[k]
        fa = data.force[k]
        rm = wp.quat_to_matrix(wp.where(b == 0, q0, q1))
        iw = rm * data.inertia[k] * wp.transpose(rm) * turn + wp.identity(3, dtype=float) * (1.0 - turn)
        vb = body_select(b, v0, v1)
        wb = body_select(b, w0, w1)
        lb = iw * wb
        # the action is an acceleration: F = m a, T = I_world alpha (zero without rotation)
        ta = iw * data.torque[k] * turn
        for i in range(3):
            a[6 * b + i, 6 * b + i] = a[6 * b + i, 6 * b + i] + m
            rhs[6 * b + i] += m * (vb[i] + dt * fa[i])
            rhs[6 * b + 3 + i] += lb[i] + dt * ta[i]
            for j in range(3):
                a[6 * b + 3 + i, 6 * b + 3 + j] = a[6 * b + 3 + i, 6 * b + 3 + j] + iw[i, j]
    return spd_solve(a, rhs)


def _rollout_bodies_kernel(tiled: bool, grid) -> wp.Kernel:
    """The coupled-bodies rollout kernel, tiled or one thread per world, reading ``grid`` nodes
    (as ``_rollout_kernel``)."""

    def rollout_bodies_kernel(model: int, data: int, kn: float, kd: float, dt: float, nsubstep: int, rotation: int):
        """``rollout_kernel`` for worlds of up to MAX_BODIES moving bodies, each with its own action
        (world w's body b at w * MAX_BODIES + b of the per-body arrays). Contacts between two
        moving bodies act on both, so the backward-Euler system couples them:
        ``(M + h^2 k_n sum J^T J) V' = M V + h F`` over all bodies' velocities V, solved by
        Cholesky. Launch with dim = nworld (the tiled form with ``wp.launch_tiled``)."""
        if wp.static(tiled):
            worldid, lane = wp.tid()
            lanes = cluster_lanes(lane, wp.block_dim(), model.cluster_width)
        else:
            worldid = wp.tid()
            lane = 0
            lanes = cluster_lanes(0, 1, model.cluster_width)
        turn = wp.where(rotation == 0, 0.0, 1.0)
        k0 = worldid * MAX_BODIES
        k1 = k0 + 1
        c0 = data.com[k0]
        c1 = data.com[k1]
        x0 = data.pos[k0]
        x1 = data.pos[k1]
        q0 = data.rot[k0]
        q1 = data.rot[k1]
        v0 = data.lin_vel[k0]
        v1 = data.lin_vel[k1]
        w0 = data.ang_vel[k0] * turn
        w1 = data.ang_vel[k1] * turn
        count = int(0)
        every = nsubstep // data.traj_pos.shape[1]  # substeps between saved states (rollout checks it divides)
        for step in range(nsubstep):
            vel = set_body_row(set_body_row(vec_bodies(), 0, v0, w0), 1, v1, w1)
            acc, worst = bodies_contacts(vec_bodies_acc(), model, lanes, data, worldid, c0, c1, x0, x1, q0, q1,
                                         vel, kn, kd, turn)
            if worst > 0.0:
                wp.atomic_max(data.traj_excess, worldid, step // every, worst)
            if wp.static(tiled):
                tot = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
            else:
                tot = acc
            count = int(tot[BODIES_ACC_LEN - 1])
            sol = bodies_velocity(tot, data, worldid, q0, q1, v0, v1, w0, w1, kn, dt, turn)
            v0 = wp.vec3(sol[0], sol[1], sol[2])
            w0 = wp.vec3(sol[3], sol[4], sol[5]) * turn
            v1 = wp.vec3(sol[6], sol[7], sol[8])
            w1 = wp.vec3(sol[9], sol[10], sol[11]) * turn
            x0 = x0 + v0 * dt
            x1 = x1 + v1 * dt
            q0 = integrate_rotation(q0, w0, dt)
            q1 = integrate_rotation(q1, w1, dt)
            if lane == 0 and (step + 1) % every == 0:  # every lane holds the same state
                saved = (step + 1) // every - 1
                data.traj_pos[k0, saved] = x0
                data.traj_pos[k1, saved] = x1
                data.traj_rot[k0, saved] = q0
                data.traj_rot[k1, saved] = q1
        if lane == 0:
            data.pos[k0] = x0
            data.pos[k1] = x1
            data.rot[k0] = q0
            data.rot[k1] = q1
            data.lin_vel[k0] = v0
            data.lin_vel[k1] = v1
            data.ang_vel[k0] = w0
            data.ang_vel[k1] = w1
            data.contact_count[worldid] = count

    return grid_kernel(rollout_bodies_kernel, f"rollout_bodies_kernel_{'tiled' if tiled else 'thread'}", grid)


ROLLOUT_KERNELS = {(bodies, tiled, grid, 1): (_rollout_kernel if bodies == 1 else _rollout_bodies_kernel)(tiled, grid)
                   for bodies in (1, MAX_BODIES) for tiled in (True, False) for grid in GRID_DTYPES.values()}
ROLLOUT_KERNELS.update({(1, True, grid, blocks): _rollout_kernel(True, grid, blocks)
                        for grid in GRID_DTYPES.values() for blocks in BLOCKS_PER_SM[1:]})
"""The rollout kernels by (moving bodies per world, tiled, grid storage type, resident blocks
per SM). Each is its own module, so a device compiles only the variants it launches: the tiled
ones on a GPU, the one-thread ones on the CPU, each for the grids' storage type; the one-body
tiled kernel also for each of ``BLOCKS_PER_SM``."""


def _world_slice(data: Data, a: int, b: int) -> Data:
    """Worlds ``a .. b-1`` of ``data`` as views (no copy): per-world arrays sliced by world,
    per-body ones by ``world * bodies``. Cached in ``data.views`` while the arrays stay the same."""
    arrays = {f.name: getattr(data, f.name) for f in dataclasses.fields(data) if isinstance(getattr(data, f.name), wp.array)}
    key = (a, b, tuple(id(x) for x in arrays.values()))
    if key not in data.views:
        nb = data.bodies
        per_world = {"part_state", "part_first", "part_count", "part_pen", "part_excess", "contact_count", "traj_excess"}
        views = {name: x[a:b] if name in per_world else x[a * nb: b * nb] for name, x in arrays.items()}
        data.views[key] = Data(nworld=b - a, bodies=nb, **views)
    return data.views[key]


def rollout(model: Model, data: Data, *, kn: float, kd: float, dt: float, nsubstep: int,
            rotation: bool, block_dim: int, threads: int = 1, blocks_per_sm: int = BLOCKS_PER_SM_AUTO) -> None:
    """One planning step of every world: ``nsubstep`` implicit steps of ``dt`` seconds.

    Updates ``data.pos/rot/lin_vel/ang_vel`` in place and writes ``data.part_pen``,
    ``data.part_excess``, ``data.traj_excess`` (all three zeroed here first),
    ``data.contact_count`` and the K saved states ``data.traj_pos/traj_rot`` (after substeps
    k * nsubstep / K, k = 1..K; K must divide ``nsubstep``). No host sync on a GPU. ``data.bodies`` picks the kernel: one moving body per
    world, or MAX_BODIES coupled ones.

    On a GPU the launch is tiled with ``block_dim`` lanes per world. On the CPU each world is one
    thread's work, and ``threads`` > 1 shares the worlds out in contiguous runs over that many
    host threads at once, returning when all are done; a world's result does not depend on it.
    ``blocks_per_sm`` picks the one-body tiled kernel's build (``resident_blocks``); the CPU and
    the coupled kernel have one build.
    """
    if data.bodies not in (1, MAX_BODIES):
        raise ValueError(f"{data.bodies} moving bodies per world; the kernels take 1 or {MAX_BODIES}")
    nsave = data.traj_pos.shape[1] if data.traj_pos.ndim == 2 else 0
    if nsave < 1 or nsubstep % nsave != 0 or data.traj_rot.shape != data.traj_pos.shape:
        raise ValueError(f"saved states per step ({nsave}, Data.traj_pos {data.traj_pos.shape}, traj_rot "
                         f"{data.traj_rot.shape}) must be at least 1, divide the {nsubstep} substeps and agree")
    device = data.pos.device
    tiled = not device.is_cpu
    if tiled:
        check_lanes(block_dim, model.cluster_width)
    data.part_pen.zero_()
    data.part_excess.zero_()
    data.traj_excess.zero_()
    blocks = resident_blocks(blocks_per_sm, data.nworld, block_dim, device.sm_count) if tiled and data.bodies == 1 else 1
    kernel = ROLLOUT_KERNELS[(data.bodies, tiled, model.sdf_data.dtype, blocks)]

    def launch(d: Data) -> None:
        inputs = [model.device(), d.device(), kn, kd, dt, nsubstep, int(rotation)]
        if tiled:
            wp.launch_tiled(kernel, dim=[d.nworld], inputs=inputs, block_dim=block_dim, device=device)
        else:
            wp.launch(kernel, dim=d.nworld, inputs=inputs, device=device)

    if tiled or threads <= 1:
        launch(data)
    else:
        run_slabs(kernel, device, data.nworld, threads, lambda a, b: launch(_world_slice(data, a, b)))


__all__ = ["ACC_LEN", "MAX_BODIES", "Data", "Model", "rollout"]
