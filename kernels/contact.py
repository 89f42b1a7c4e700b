"""Contact between parts, shared by every kernel that tests points against SDFs.

The contact points of a body are tested against the SDF of a part of another body (or of a
fixed part), in both directions of every pair (paper §4.1). ``points_in_sdf`` is the one loop
that does it, ``pair_contacts`` runs it both ways of a pair, and ``moving_body_contacts`` over
every pair of one moving body and a fixed part: the rollout's one-body and coupled-bodies kernels
accumulate contact forces from them, and the pose test of the geometric planners
(``kernels/collide.py``) only reads their penetrations. Which of these a call does is picked by
the type of its accumulator (``add_contact``'s overloads), so one source serves all three. Every
function takes the model as one struct (``types.MODEL_STRUCTS``).

Each point has its own limit, the depth it sits at in the assembled pose plus an allowance
(``point_limit``): a part whose CAD overlaps its neighbour at rest can move without any point
sinking deeper than where it started, where one number per pair would let every shallow point
sink to the pair's deepest.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .sdf import sdf_may_reach, sdf_sample
from .types import (
    ACC_LEN,
    BODIES_ACC_LEN,
    BODIES_DOF,
    GRID_DTYPES,
    PART_FIXED,
    PART_MOVING,
    Model,
    grid_kernel,
    vec_acc,
    vec_bodies,
    vec_bodies_acc,
)

wp.set_module_options({"enable_backward": False})

MIN_GRAD = wp.constant(1.0e-8)
"""Gradients shorter than this give no usable normal (flat SDF plateau); the contact is skipped."""
CLUSTER_SLACK = wp.constant(1.0e-3)
"""Added to a point cluster's bounding radius [unit] before its box test, so that the float32
rounding of moving its centre and of moving each point (about 1e-6 of coordinates within the
10-unit box) cannot cull a cluster one of whose points passes the per-point test."""
NO_PART = wp.constant(-1)
"""``Model.point_rest_part`` of a point that penetrates no other part at rest."""
MAX_LANES = 256
"""Most threads per world (or pose) of a tiled launch: the one-body rollout kernel's registers
per thread times 512 exceed a block's register file, so 512 lanes fail to launch."""

vec_none = wp.types.vector(length=1, dtype=wp.float32)
"""The accumulator of a call of ``points_in_sdf`` that applies no force (the pose test)."""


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
def near_box(p: wp.vec3, r: float, lo: wp.vec3, hi: wp.vec3):
    """False where no point within r of p is in the box [lo, hi] (the box grown by r contains
    the ball, so a True may still miss)."""
    return in_box(p, lo - wp.vec3(r), hi + wp.vec3(r))


@wp.func
def cluster_misses(center: wp.vec3, radius: float, com: wp.vec3, pos: wp.vec3, rot: wp.quat, wlo: wp.vec3, whi: wp.vec3,
                   scom: wp.vec3, spos: wp.vec3, srot: wp.quat, lo: wp.vec3, hi: wp.vec3):
    """True where no point of a cluster can pass the per-point box tests: its ball (centre in the
    assembled pose, radius grown by CLUSTER_SLACK), moved with its body (com, pos, rot), misses
    the world box [wlo, whi], or, taken into the assembled frame of the SDF's part (moved by
    scom, spos, srot), that part's box [lo, hi]."""
    r = radius + CLUSTER_SLACK
    pc = com + pos + wp.quat_rotate(rot, center - com)
    if not near_box(pc, r, wlo, whi):
        return True
    return not near_box(scom + wp.quat_rotate_inv(srot, pc - scom - spos), r, lo, hi)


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


@wp.struct
class Lanes:
    """How a world's (or pose's) lanes share out point clusters (``cluster_lanes``)."""

    gw: int
    """Lanes per group: one cluster's points are shared out over them."""
    sub: int
    """This lane's place in its group."""
    grp: int
    """This lane's group."""
    ngrp: int
    """Groups of the world: group ``grp`` takes clusters grp, grp + ngrp, ..."""


@wp.func
def cluster_lanes(lane: int, nlane: int, width: int):
    """How a world's lanes share out point clusters of up to ``width`` points: groups of ``gw``
    lanes, lane ``sub`` of group ``grp`` of ``ngrp``, each group one cluster at a time (on a GPU
    with width 32, a warp per cluster, so a culled cluster idles no lane of a working one).
    ``nlane`` must pass ``check_lanes``, so that the groups cover every lane exactly."""
    lanes = Lanes()
    lanes.gw = wp.min(nlane, width)
    lanes.sub = lane % lanes.gw
    lanes.grp = lane // lanes.gw
    lanes.ngrp = nlane // lanes.gw
    return lanes


def check_lanes(lanes: int, width: int) -> None:
    """Raise ValueError unless ``lanes`` threads per world (or pose) split into whole groups of
    ``cluster_lanes`` (at most ``width``, one group, or a multiple of it) and launch (at most
    ``MAX_LANES``)."""
    if lanes < 1 or (lanes > width and lanes % width != 0):
        raise ValueError(f"lanes must be 1 to {width} or a multiple of {width} (the cluster width), got {lanes}")
    if lanes > MAX_LANES:
        raise ValueError(f"lanes must be at most {MAX_LANES} (the registers of a GPU block), got {lanes}")


@wp.func
def point_limit(point_rest_part: wp.array(dtype=int), point_rest_depth: wp.array(dtype=float), i: int,
                sdf_part: int, pair_rest: float, allowance: float, rest_shift: float):
    """Depth [unit] point i may reach in ``sdf_part``'s SDF before contact acts: its own depth
    there at rest if that is the part it sits deepest in, else the pair's ``pair_rest``
    (``Model.pair_rest``), less ``rest_shift`` (the rest depths are measured below
    ``Model.contact_skin``; a call that takes depths below a thinner skin shifts them by the
    difference) and at least 0, plus ``allowance``."""
    rest = pair_rest
    if point_rest_part[i] == sdf_part:
        rest = point_rest_depth[i]
    return wp.max(rest - rest_shift, 0.0) + allowance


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
    acc[ACC_LEN - 1] += 1.0
    return acc


@wp.func
def set_body_row(jac: vec_bodies, body: int, lin: wp.vec3, ang: wp.vec3):
    """Write one body's 6 entries (linear, angular) of a contact's Jacobian row."""
    if body >= 0:
        for k in range(3):
            jac[6 * body + k] = lin[k]
            jac[6 * body + 3 + k] = ang[k]
    return jac


@wp.func
def acc_bodies_contact(acc: vec_bodies_acc, jac: vec_bodies, e: float, ddot: float, kn: float, kd: float):
    """Add one contact (Jacobian row jac, excess e) to the coupled accumulator."""
    fmag = (kn - kd * ddot) * e
    n = BODIES_DOF
    idx = n
    for r in range(n):
        acc[r] += jac[r] * fmag
        for c in range(r, n):
            acc[idx] += jac[r] * jac[c]
            idx += 1
    acc[BODIES_ACC_LEN - 1] += 1.0
    return acc


@wp.func
def add_contact(acc: vec_acc, n: wp.vec3, p: wp.vec3, po: int, cwo: wp.vec3, ps: int, cws: wp.vec3,
                vel: vec_bodies, e: float, kn: float, kd: float, turn: float):
    """One moving body (slot 0, velocity ``vel[0:6]``): the contact of point p (world) with
    normal n (out of the SDF's part) pushes the points' body along +n, the SDF's along -n; the
    other side is fixed (slot -1)."""
    nb = n
    r = p - cwo
    if ps == 0:
        nb = -n
        r = p - cws
    v = wp.vec3(vel[0], vel[1], vel[2])
    w = wp.vec3(vel[3], vel[4], vel[5])
    return acc_contact(acc, nb, r, e, wp.dot(nb, v + wp.cross(w, r)), kn, kd)


@wp.func
def add_contact(acc: vec_bodies_acc, n: wp.vec3, p: wp.vec3, po: int, cwo: wp.vec3, ps: int, cws: wp.vec3,  # noqa: F811 (overload)
                vel: vec_bodies, e: float, kn: float, kd: float, turn: float):
    """Coupled bodies: the contact's Jacobian row over both bodies' velocities (slot -1 is
    fixed); ``turn`` 0 drops the angular entries."""
    jac = vec_bodies()
    jac = set_body_row(jac, po, n, wp.cross(p - cwo, n) * turn)
    jac = set_body_row(jac, ps, -n, -wp.cross(p - cws, n) * turn)
    return acc_bodies_contact(acc, jac, e, wp.dot(jac, vel), kn, kd)


@wp.func
def add_contact(acc: vec_none, n: wp.vec3, p: wp.vec3, po: int, cwo: wp.vec3, ps: int, cws: wp.vec3,  # noqa: F811 (overload)
                vel: vec_bodies, e: float, kn: float, kd: float, turn: float):
    """The pose test: no force, only the penetrations."""
    return acc


STAND_ACC_LEN = 46
"""Length of the stand accumulator (``kernels/stability.py``): the contact wrench (6), the contacts' share of the 6 x 6
system row by row (36), the contact count (1), and the friction law's constants as the caller
sets them (k_t, mu, h: 3), so that the shared point loop needs no signature of its own."""
ACC_WRENCH = 0
ACC_MATRIX = 6
ACC_COUNT = 42
ACC_KT = 43
ACC_MU = 44
ACC_DT = 45
vec_stand = wp.types.vector(length=STAND_ACC_LEN, dtype=wp.float32)

MIN_SLIP = wp.constant(1.0e-9)
"""Tangential speeds below this [unit/s] are treated as sticking: the friction damping is k_t."""


@wp.func
def add_outer(acc: vec_stand, lin: wp.vec3, ang: wp.vec3, weight: float):
    """acc's matrix += weight * a a^T with a = [lin; ang]."""
    a = vec_bodies()
    for k in range(3):
        a[k] = lin[k]
        a[3 + k] = ang[k]
    for i in range(6):
        for j in range(6):
            acc[ACC_MATRIX + 6 * i + j] += weight * a[i] * a[j]
    return acc


@wp.func
def add_wrench(acc: vec_stand, lin: wp.vec3, ang: wp.vec3, weight: float):
    """acc's wrench += weight * [lin; ang]."""
    for k in range(3):
        acc[ACC_WRENCH + k] += weight * lin[k]
        acc[ACC_WRENCH + 3 + k] += weight * ang[k]
    return acc


@wp.func
def tangent_basis(n: wp.vec3):
    """Two unit vectors orthogonal to the unit vector n and to each other."""
    t1 = wp.cross(n, wp.vec3(1.0, 0.0, 0.0))
    if wp.length(t1) < 0.5:
        t1 = wp.cross(n, wp.vec3(0.0, 1.0, 0.0))
    t1 = wp.normalize(t1)
    return t1, wp.cross(n, t1)


@wp.func
def add_contact(acc: vec_stand, n: wp.vec3, p: wp.vec3, po: int, cwo: wp.vec3, ps: int, cws: wp.vec3,  # noqa: F811 (overload)
                vel: vec_bodies, e: float, kn: float, kd: float, turn: float):
    """A stand's contact: body slot 0 (velocity ``vel[0:6]``) is the free part being solved, on
    either side; slot 1 (``vel[6:12]``) is another free part, whose velocity is known; slot -1
    is held. The normal force ``(kn - kd ddot) e`` and ASAP's friction act on slot 0; the
    friction's damping is linearised, and the other side's motion enters the right-hand side."""
    nb = n
    r = p - cwo
    ro = p - cws
    other = ps
    if ps == 0:
        nb = -n
        r = p - cws
        ro = p - cwo
        other = po
    u1 = wp.vec3(0.0)
    if other == 1:
        u1 = wp.vec3(vel[6], vel[7], vel[8]) + wp.cross(wp.vec3(vel[9], vel[10], vel[11]), ro)
    u = wp.vec3(vel[0], vel[1], vel[2]) + wp.cross(wp.vec3(vel[3], vel[4], vel[5]), r) - u1
    ddot = wp.dot(nb, u)
    fn = wp.max((kn - kd * ddot) * e, 0.0)
    h = acc[ACC_DT]
    acc = add_wrench(acc, nb, wp.cross(r, nb), fn)
    acc = add_outer(acc, nb, wp.cross(r, nb), h * h * kn)
    slip = wp.length(u - nb * ddot)
    c = acc[ACC_KT]
    if c * slip > acc[ACC_MU] * fn:
        c = acc[ACC_MU] * fn / wp.max(slip, MIN_SLIP)
    t1, t2 = tangent_basis(nb)
    acc = add_outer(acc, t1, wp.cross(r, t1), h * c)
    acc = add_outer(acc, t2, wp.cross(r, t2), h * c)
    acc = add_wrench(acc, t1, wp.cross(r, t1), c * wp.dot(t1, u1))
    acc = add_wrench(acc, t2, wp.cross(r, t2), c * wp.dot(t2, u1))
    acc[ACC_COUNT] += 1.0
    return acc


@wp.func
def points_in_sdf(
    acc: Any, pen: float, exc: float, model: Any, lanes: Lanes, point_part: int, sdf_part: int,
    allowance: float, skin: float, rest_shift: float,
    # the points' body: slot (-1 fixed), centre of mass, displacement, rotation
    po: int, co: wp.vec3, xo: wp.vec3, qo: wp.quat,
    # the SDF part's body: slot (-1 fixed), centre of mass, displacement, rotation; the part's world box
    ps: int, cs: wp.vec3, xs: wp.vec3, qs: wp.quat, wlo: wp.vec3, whi: wp.vec3,
    vel: vec_bodies, kn: float, kd: float, turn: float,
):
    """One direction of a pair: the points of part ``point_part`` (assembled frame) of one body
    against the SDF of part ``sdf_part`` of another body (or a fixed part), the clusters shared
    out as ``lanes`` says. A fixed side has slot -1, zero displacement, the identity rotation and
    (so that its points are not moved by round-off) a zero centre.

    Depths are taken ``skin`` [unit] below the surface (``Model.contact_skin`` in the rollout):
    a point's depth is skin - SDF, so contact acts that far before the SDF's own surface, where
    the grid's interpolation error (worst in a corner) would hide a true penetration; the rest
    depths, measured below the model's skin, are shifted by ``rest_shift`` = the model's skin
    less this one.

    A point's allowance is ``allowance`` plus the pair's ``Model.pair_slack``.

    Returns the accumulator with every contact beyond its point's limit (``point_limit``) added
    (``add_contact``: the contact normal n points out of the SDF's part), the deepest
    penetration ``pen`` of the SDF's own surface [unit] and the deepest excess over a point's
    limit ``exc`` [unit], each the larger of the value passed in and this call's."""
    pair_rest = model.pair_rest[point_part, sdf_part]
    limit_add = allowance + model.pair_slack[point_part, sdf_part]
    offset = model.sdf_offset[sdf_part]
    dims = model.sdf_dims[sdf_part]
    origin = model.sdf_origin[sdf_part]
    inv_h = model.sdf_inv_h[sdf_part]
    cull_offset = model.sdf_cull_offset[sdf_part]
    lo = model.box_lo[sdf_part]
    hi = model.box_hi[sdf_part]
    cwo = co + xo
    cws = cs + xs
    for k in range(model.cluster_start[point_part] + lanes.grp, model.cluster_start[point_part + 1], lanes.ngrp):
        if cluster_misses(model.cluster_center[k], model.cluster_radius[k], co, xo, qo, wlo, whi, cs, xs, qs, lo, hi):
            continue
        for i in range(model.cluster_point[k] + lanes.sub, model.cluster_point[k + 1], lanes.gw):
            p = cwo + wp.quat_rotate(qo, model.point_pos[i] - co)
            if not in_box(p, wlo, whi):
                continue
            yl = cs + wp.quat_rotate_inv(qs, p - cws)
            if not in_box(yl, lo, hi):
                continue
            if not sdf_may_reach(model.sdf_cull, cull_offset, dims, origin, inv_h, yl, skin):
                continue
            s = sdf_sample(model.sdf_data, offset, dims, origin, inv_h, yl)
            depth = skin - s[0]
            if depth <= 0.0:
                continue
            pen = wp.max(pen, -s[0])
            e = depth - point_limit(model.point_rest_part, model.point_rest_depth, i, sdf_part, pair_rest, limit_add,
                                    rest_shift)
            if e <= 0.0:
                continue
            exc = wp.max(exc, e)
            g = wp.quat_rotate(qs, wp.vec3(s[1], s[2], s[3]))
            gl = wp.length(g)
            if gl < MIN_GRAD:
                continue
            acc = add_contact(acc, g / gl, p, po, cwo, ps, cws, vel, e, kn, kd, turn)
    return acc, pen, exc


@wp.func
def pair_contacts(
    acc: Any, model: Any, lanes: Lanes, allowance: float, skin: float, rest_shift: float,
    # part a, its body's slot (-1 fixed), centre of mass, displacement and rotation, its world box
    pa: int, ba: int, ca: wp.vec3, xa: wp.vec3, qa: wp.quat, alo: wp.vec3, ahi: wp.vec3,
    # the same of part b
    pb: int, bb: int, cb: wp.vec3, xb: wp.vec3, qb: wp.quat, blo: wp.vec3, bhi: wp.vec3,
    vel: vec_bodies, kn: float, kd: float, turn: float,
):
    """Both directions of the pair (a, b), as ``points_in_sdf``: a's points in b's SDF, then b's
    in a's. Returns the accumulator, the pair's deepest penetration and its deepest excess [unit]."""
    acc, pen, exc = points_in_sdf(acc, 0.0, 0.0, model, lanes, pa, pb, allowance, skin, rest_shift,
                                  ba, ca, xa, qa, bb, cb, xb, qb, blo, bhi, vel, kn, kd, turn)
    return points_in_sdf(acc, pen, exc, model, lanes, pb, pa, allowance, skin, rest_shift,
                         bb, cb, xb, qb, ba, ca, xa, qa, alo, ahi, vel, kn, kd, turn)


@wp.func
def moving_body_contacts(
    acc: Any, model: Any, lanes: Lanes, state: wp.array2d(dtype=int), state_row: int, first: int, count: int,
    allowance: float, skin: float, rest_shift: float, c: wp.vec3, x: wp.vec3, q: wp.quat,
    vel: vec_bodies, kn: float, kd: float, turn: float,
    pen_out: wp.array2d(dtype=float), excess_out: wp.array2d(dtype=float), out_row: int,
):
    """Every pair of a part of the one moving body (at displacement x and rotation q about its
    centre of mass c) and a fixed part whose boxes meet, as ``pair_contacts``, among the
    ``count`` parts ``first ..`` of the model (one assembly's): part ``first + j`` has state
    ``state[state_row, j]``. Writes fixed part ``first + j``'s deepest penetration and excess into
    column j of row ``out_row`` of ``pen_out`` and ``excess_out`` (atomic max). Returns the
    accumulator and the deepest excess over every pair [unit]."""
    zero = wp.vec3(0.0)  # the pose of a fixed part
    still = wp.quat_identity()
    worst = float(0.0)
    for a in range(count):
        if state[state_row, a] != PART_MOVING:
            continue
        mp = first + a
        mwlo, mwhi = moved_box(model.box_lo[mp], model.box_hi[mp], c, x, q)
        for b in range(count):
            if state[state_row, b] != PART_FIXED:
                continue
            fp = first + b
            flo = model.box_lo[fp]
            fhi = model.box_hi[fp]
            if not box_overlap(mwlo, mwhi, flo, fhi):
                continue
            acc, pen, exc = pair_contacts(acc, model, lanes, allowance, skin, rest_shift,
                                          mp, 0, c, x, q, mwlo, mwhi, fp, -1, zero, zero, still, flo, fhi,
                                          vel, kn, kd, turn)
            if pen > 0.0:
                wp.atomic_max(pen_out, out_row, b, pen)
            if exc > 0.0:
                wp.atomic_max(excess_out, out_row, b, exc)
                worst = wp.max(worst, exc)
    return acc, worst


def _rest_depth_kernel(grid) -> wp.Kernel:
    """The assembled pose's per-point penetration kernel, reading ``grid`` nodes."""

    def rest_depth_kernel(
        model: int,  # typed by grid_kernel
        point_part: wp.array(dtype=int),
        pair_pen_out: wp.array2d(dtype=float),
    ):
        """Per point: the part whose SDF it sits deepest in at rest, and that depth below the
        skin (skin - SDF, as ``points_in_sdf``); per pair (a, b): the deepest penetration of a's
        points into b's surface, and the deepest skin depth of those whose deepest part is not b.
        Launch with dim = npoints, the pair arrays zeroed."""
        i = wp.tid()
        a = point_part[i]
        p = model.point_pos[i]
        skin = model.contact_skin
        best = NO_PART
        deepest = float(0.0)
        for sweep in range(2):
            for b in range(model.nparts):
                if b == a or not in_box(p, model.box_lo[b], model.box_hi[b]):
                    continue
                offset = model.sdf_offset[b]
                dims = model.sdf_dims[b]
                origin = model.sdf_origin[b]
                inv_h = model.sdf_inv_h[b]
                if not sdf_may_reach(model.sdf_cull, model.sdf_cull_offset[b], dims, origin, inv_h, p, skin):
                    continue
                s = sdf_sample(model.sdf_data, offset, dims, origin, inv_h, p)[0]
                depth = skin - s
                if depth <= 0.0:
                    continue
                if sweep == 0:
                    if s < 0.0:
                        wp.atomic_max(pair_pen_out, a, b, -s)
                    if depth > deepest:
                        deepest = depth
                        best = b
                elif b != best:
                    wp.atomic_max(model.pair_rest, a, b, depth)
        model.point_rest_part[i] = best
        model.point_rest_depth[i] = deepest

    return grid_kernel(rest_depth_kernel, "rest_depth_kernel", grid)


REST_DEPTH_KERNELS = {grid: _rest_depth_kernel(grid) for grid in GRID_DTYPES.values()}
"""The rest-depth kernel by the grids' storage type."""


def rest_depths(model: Model, point_part: wp.array, pair_pen_out: wp.array) -> None:
    """Measure the assembled pose: fill ``model.point_rest_part``, ``model.point_rest_depth`` and
    ``model.pair_rest`` (see ``Model``; depths below the skin), and ``pair_pen_out`` (nparts,
    nparts) with the deepest penetration of part a's points into part b's SDF [unit]. ``point_part``: (npoints,) int, the
    part owning each point."""
    pair_pen_out.zero_()
    model.pair_rest.zero_()
    if model.point_pos.shape[0] == 0:
        return
    wp.launch(REST_DEPTH_KERNELS[model.sdf_data.dtype], dim=model.point_pos.shape[0],
              inputs=[model.device(), point_part], outputs=[pair_pen_out], device=point_part.device)


__all__ = ["check_lanes", "moving_body_contacts", "pair_contacts", "points_in_sdf", "rest_depths"]
