"""Batched penalty-contact rollout: one planning step (many substeps) of every world in one launch.

Physics (paper §4.1): the vertices of each shape are contact points tested against the other
shape's SDF, in both directions, between the world's moving rigid body and its fixed parts.
A point that penetrates deeper than the pair's dead zone gets the normal force
``f = (k_n - k_d * ddot) * e * n`` (e: excess penetration, n: the SDF's unit gradient).
Frictionless, no gravity.

Integration is backward Euler with the contact stiffness linearised, as the paper's BDF1:
``(M + h^2 k_n sum a a^T + h k_d sum e a a^T) v' = M v + h F``, with ``a = [n; r x n]`` per
contact, then ``x' = x + h v'``. It is stable at k_n = 1e6, h = 1e-3 with thousands of
contacts, where an explicit step blows up. The 6x6 solve uses the 3x3 Schur complement.

The kernel is tiled: a block of ``block_dim`` lanes per world strides over the contact points
and ``tile_sum`` reduces the per-lane sums, so the same source runs with one lane per world
on the CPU and 256 per world on a GPU. All lanes integrate the body redundantly from the
reduced sums, so there is no host sync and no second launch inside a planning step.
"""

from __future__ import annotations

import warp as wp

from .sdf import sdf_sample
from .types import ACC_LEN, PART_FIXED, PART_MOVING, Data, Model, vec_acc

wp.set_module_options({"enable_backward": False})

MIN_GRAD = wp.constant(1.0e-8)
"""Gradients shorter than this give no usable normal (flat SDF plateau); the contact is skipped."""
MIN_ANGLE = wp.constant(1.0e-12)
"""Rotation angles below this [rad] are treated as no rotation."""


@wp.func
def box_overlap(alo: wp.vec3, ahi: wp.vec3, blo: wp.vec3, bhi: wp.vec3):
    return (
        alo[0] <= bhi[0] and blo[0] <= ahi[0]
        and alo[1] <= bhi[1] and blo[1] <= ahi[1]
        and alo[2] <= bhi[2] and blo[2] <= ahi[2]
    )


@wp.func
def in_box(p: wp.vec3, lo: wp.vec3, hi: wp.vec3):
    return p[0] >= lo[0] and p[0] <= hi[0] and p[1] >= lo[1] and p[1] <= hi[1] and p[2] >= lo[2] and p[2] <= hi[2]


@wp.func
def moved_box(lo: wp.vec3, hi: wp.vec3, com: wp.vec3, pos: wp.vec3, rot: wp.quat):
    """World AABB (lo, hi) of a local box moved by (pos, rot) about com."""
    blo = wp.vec3(1.0e30)
    bhi = wp.vec3(-1.0e30)
    for c in range(8):
        corner = wp.vec3(
            wp.where((c & 1) != 0, hi[0], lo[0]),
            wp.where((c & 2) != 0, hi[1], lo[1]),
            wp.where((c & 4) != 0, hi[2], lo[2]),
        )
        w = com + pos + wp.quat_rotate(rot, corner - com)
        blo = wp.min(blo, w)
        bhi = wp.max(bhi, w)
    return blo, bhi


@wp.func
def acc_contact(acc: vec_acc, nb: wp.vec3, r: wp.vec3, e: float, ddot: float, kn: float, kd: float):
    """Add one contact (body normal nb, lever r from the centre of mass, excess e) to acc."""
    fmag = (kn - kd * ddot) * e
    f = nb * fmag
    rn = wp.cross(r, nb)
    tq = rn * fmag
    acc[0] += f[0]
    acc[1] += f[1]
    acc[2] += f[2]
    acc[3] += tq[0]
    acc[4] += tq[1]
    acc[5] += tq[2]
    # S_ff (xx, yy, zz, xy, xz, yz)
    acc[6] += nb[0] * nb[0]
    acc[7] += nb[1] * nb[1]
    acc[8] += nb[2] * nb[2]
    acc[9] += nb[0] * nb[1]
    acc[10] += nb[0] * nb[2]
    acc[11] += nb[1] * nb[2]
    # S_tt
    acc[12] += rn[0] * rn[0]
    acc[13] += rn[1] * rn[1]
    acc[14] += rn[2] * rn[2]
    acc[15] += rn[0] * rn[1]
    acc[16] += rn[0] * rn[2]
    acc[17] += rn[1] * rn[2]
    # S_ft = nb rn^T (row-major)
    acc[18] += nb[0] * rn[0]
    acc[19] += nb[0] * rn[1]
    acc[20] += nb[0] * rn[2]
    acc[21] += nb[1] * rn[0]
    acc[22] += nb[1] * rn[1]
    acc[23] += nb[1] * rn[2]
    acc[24] += nb[2] * rn[0]
    acc[25] += nb[2] * rn[1]
    acc[26] += nb[2] * rn[2]
    acc[27] += 1.0
    return acc


@wp.func
def sym33(a: float, b: float, c: float, xy: float, xz: float, yz: float):
    return wp.mat33(a, xy, xz, xy, b, yz, xz, yz, c)


@wp.kernel
def rollout_kernel(
    # Model:
    nparts: int,
    sdf_data: wp.array(dtype=float),
    sdf_offset: wp.array(dtype=int),
    sdf_dims: wp.array(dtype=wp.vec3i),
    sdf_origin: wp.array(dtype=wp.vec3),
    sdf_inv_h: wp.array(dtype=wp.vec3),
    box_lo: wp.array(dtype=wp.vec3),
    box_hi: wp.array(dtype=wp.vec3),
    point_pos: wp.array(dtype=wp.vec3),
    point_start: wp.array(dtype=int),
    pair_deadzone: wp.array2d(dtype=float),
    kn: float,
    kd: float,
    dt: float,
    nsubstep: int,
    rotation: int,
    # Data in:
    part_state: wp.array2d(dtype=int),
    com_in: wp.array(dtype=wp.vec3),
    mass_in: wp.array(dtype=float),
    inertia_in: wp.array(dtype=wp.mat33),
    force_in: wp.array(dtype=wp.vec3),
    torque_in: wp.array(dtype=wp.vec3),
    # Data in/out:
    pos: wp.array(dtype=wp.vec3),
    rot: wp.array(dtype=wp.quat),
    lin_vel: wp.array(dtype=wp.vec3),
    ang_vel: wp.array(dtype=wp.vec3),
    # Data out:
    part_pen_out: wp.array2d(dtype=float),
    part_excess_out: wp.array2d(dtype=float),
    contact_count_out: wp.array(dtype=int),
):
    """Advance each world by ``nsubstep`` steps of ``dt``. Launch tiled with dim = nworld."""
    worldid, lane = wp.tid()
    nlane = wp.block_dim()
    c = com_in[worldid]
    m = mass_in[worldid]
    ib = inertia_in[worldid]
    fa = force_in[worldid]
    ta = torque_in[worldid]
    x = pos[worldid]
    q = rot[worldid]
    v = lin_vel[worldid]
    w = ang_vel[worldid]
    if rotation == 0:
        ta = wp.vec3(0.0)
        w = wp.vec3(0.0)
    count = int(0)
    for _step in range(nsubstep):
        acc = vec_acc()
        cw = c + x  # current centre of mass, world
        for mp in range(nparts):
            if part_state[worldid, mp] != PART_MOVING:
                continue
            mlo = box_lo[mp]
            mhi = box_hi[mp]
            mwlo, mwhi = moved_box(mlo, mhi, c, x, q)
            for fp in range(nparts):
                if part_state[worldid, fp] != PART_FIXED:
                    continue
                flo = box_lo[fp]
                fhi = box_hi[fp]
                if not box_overlap(mwlo, mwhi, flo, fhi):
                    continue
                dz = pair_deadzone[mp, fp]
                pen = float(0.0)
                exc = float(0.0)
                # moving points in the fixed part's SDF (fixed part is in the assembled frame)
                for i in range(point_start[mp] + lane, point_start[mp + 1], nlane):
                    r = wp.quat_rotate(q, point_pos[i] - c)
                    p = cw + r
                    if not in_box(p, flo, fhi):
                        continue
                    s = sdf_sample(sdf_data, sdf_offset[fp], sdf_dims[fp], sdf_origin[fp], sdf_inv_h[fp], p)
                    depth = -s[0]
                    if depth <= 0.0:
                        continue
                    pen = wp.max(pen, depth)
                    e = depth - dz
                    g = wp.vec3(s[1], s[2], s[3])
                    gl = wp.length(g)
                    if e <= 0.0 or gl < MIN_GRAD:
                        continue
                    exc = wp.max(exc, e)
                    nb = g / gl
                    ddot = wp.dot(nb, v + wp.cross(w, r))
                    acc = acc_contact(acc, nb, r, e, ddot, kn, kd)
                # fixed points in the moving part's SDF (sampled in the assembled frame)
                for i in range(point_start[fp] + lane, point_start[fp + 1], nlane):
                    y = point_pos[i]
                    if not in_box(y, mwlo, mwhi):
                        continue
                    yl = c + wp.quat_rotate_inv(q, y - cw)
                    if not in_box(yl, mlo, mhi):
                        continue
                    s = sdf_sample(sdf_data, sdf_offset[mp], sdf_dims[mp], sdf_origin[mp], sdf_inv_h[mp], yl)
                    depth = -s[0]
                    if depth <= 0.0:
                        continue
                    pen = wp.max(pen, depth)
                    e = depth - dz
                    g = wp.quat_rotate(q, wp.vec3(s[1], s[2], s[3]))
                    gl = wp.length(g)
                    if e <= 0.0 or gl < MIN_GRAD:
                        continue
                    exc = wp.max(exc, e)
                    nb = -g / gl  # the fixed point is pushed out along +n, the body along -n
                    r = y - cw
                    ddot = wp.dot(nb, v + wp.cross(w, r))
                    acc = acc_contact(acc, nb, r, e, ddot, kn, kd)
                if pen > 0.0:
                    wp.atomic_max(part_pen_out, worldid, fp, pen)
                if exc > 0.0:
                    wp.atomic_max(part_excess_out, worldid, fp, exc)
        tot = wp.tile_sum(wp.tile(acc, preserve_type=True))[0]
        count = int(tot[27])
        f = wp.vec3(tot[0], tot[1], tot[2]) + fa
        sff = sym33(tot[6], tot[7], tot[8], tot[9], tot[10], tot[11])
        # A v' = M v + h F with A = M + h^2 kn S; damping (k_d, zero by default) acts through ddot
        kh2 = kn * dt * dt
        a11 = wp.identity(3, dtype=float) * m + sff * kh2
        b1 = v * m + f * dt
        if rotation == 0:
            v = wp.inverse(a11) * b1
        else:
            tq = wp.vec3(tot[3], tot[4], tot[5]) + ta
            rm = wp.quat_to_matrix(q)
            iw = rm * ib * wp.transpose(rm)
            stt = sym33(tot[12], tot[13], tot[14], tot[15], tot[16], tot[17])
            sft = wp.mat33(tot[18], tot[19], tot[20], tot[21], tot[22], tot[23], tot[24], tot[25], tot[26])
            a12 = sft * kh2
            a22 = iw + stt * kh2
            b2 = iw * w + tq * dt
            a11i = wp.inverse(a11)
            schur = a22 - wp.transpose(a12) * a11i * a12
            w = wp.inverse(schur) * (b2 - wp.transpose(a12) * (a11i * b1))
            v = a11i * (b1 - a12 * w)
            angle = wp.length(w) * dt
            if angle > MIN_ANGLE:
                q = wp.normalize(wp.quat_from_axis_angle(w / wp.length(w), angle) * q)
        x = x + v * dt
    if lane == 0:
        pos[worldid] = x
        rot[worldid] = q
        lin_vel[worldid] = v
        ang_vel[worldid] = w
        contact_count_out[worldid] = count


@wp.kernel
def pair_penetration_kernel(
    # Model:
    sdf_data: wp.array(dtype=float),
    sdf_offset: wp.array(dtype=int),
    sdf_dims: wp.array(dtype=wp.vec3i),
    sdf_origin: wp.array(dtype=wp.vec3),
    sdf_inv_h: wp.array(dtype=wp.vec3),
    box_lo: wp.array(dtype=wp.vec3),
    box_hi: wp.array(dtype=wp.vec3),
    point_pos: wp.array(dtype=wp.vec3),
    point_start: wp.array(dtype=int),
    # Data out:
    pen_out: wp.array2d(dtype=float),
):
    """Deepest penetration of part a's points into part b's SDF, in the assembled pose.
    Launch with dim = (nparts, nparts)."""
    a, b = wp.tid()
    if a == b:
        return
    lo = box_lo[b]
    hi = box_hi[b]
    pen = float(0.0)
    for i in range(point_start[a], point_start[a + 1]):
        p = point_pos[i]
        if not in_box(p, lo, hi):
            continue
        s = sdf_sample(sdf_data, sdf_offset[b], sdf_dims[b], sdf_origin[b], sdf_inv_h[b], p)
        pen = wp.max(pen, -s[0])
    pen_out[a, b] = pen


def rollout(model: Model, data: Data, *, kn: float, kd: float, dt: float, nsubstep: int,
            rotation: bool, block_dim: int) -> None:
    """One planning step of every world: ``nsubstep`` implicit steps of ``dt`` seconds.

    Updates ``data.pos/rot/lin_vel/ang_vel`` in place and writes ``data.part_pen``,
    ``data.part_excess`` (both zeroed here first) and ``data.contact_count``. No host sync.
    """
    data.part_pen.zero_()
    data.part_excess.zero_()
    wp.launch_tiled(
        rollout_kernel,
        dim=[data.nworld],
        inputs=[
            model.nparts, model.sdf_data, model.sdf_offset, model.sdf_dims, model.sdf_origin,
            model.sdf_inv_h, model.box_lo, model.box_hi, model.point_pos, model.point_start,
            model.pair_deadzone, kn, kd, dt, nsubstep, int(rotation),
            data.part_state, data.com, data.mass, data.inertia, data.force, data.torque,
            data.pos, data.rot, data.lin_vel, data.ang_vel,
        ],
        outputs=[data.part_pen, data.part_excess, data.contact_count],
        block_dim=block_dim,
        device=data.pos.device,
    )


def pair_penetration(model: Model, out: wp.array) -> None:
    """Fill ``out`` (nparts, nparts) with the one-sided initial penetrations (see kernel)."""
    out.zero_()
    wp.launch(
        pair_penetration_kernel,
        dim=(model.nparts, model.nparts),
        inputs=[
            model.sdf_data, model.sdf_offset, model.sdf_dims, model.sdf_origin, model.sdf_inv_h,
            model.box_lo, model.box_hi, model.point_pos, model.point_start,
        ],
        outputs=[out],
        device=out.device,
    )


__all__ = ["ACC_LEN", "Data", "Model", "pair_penetration", "rollout"]
