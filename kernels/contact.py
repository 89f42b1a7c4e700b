"""Contact between parts, shared by every kernel that tests points against SDFs.

The contact points of a body are tested against the SDF of a part of another body (or of a
fixed part), in both directions of every pair (paper §4.1). ``points_in_sdf`` is the one loop
that does it: the rollout's one-body and coupled-bodies kernels accumulate contact forces from
it, and the pose test of the geometric planners (``kernels/collide.py``) only reads its
penetrations. Which of these a call does is picked by the type of its accumulator
(``add_contact``'s overloads), so one source serves all three.

Each point has its own limit, the depth it sits at in the assembled pose plus an allowance
(``point_limit``): a part whose CAD overlaps its neighbour at rest can move without any point
sinking deeper than where it started, where one number per pair would let every shallow point
sink to the pair's deepest.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .sdf import sdf_may_reach, sdf_sample
from .types import ACC_LEN, BODIES_ACC_LEN, BODIES_DOF, GRID_DTYPES, Model, grid_kernel, vec_acc, vec_bodies, vec_bodies_acc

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


@wp.func
def cluster_lanes(lane: int, nlane: int, width: int):
    """How a world's lanes share out point clusters of up to ``width`` points: groups of ``gw``
    lanes, lane ``sub`` of group ``grp`` of ``ngrp``, each group one cluster at a time (on a GPU
    with width 32, a warp per cluster, so a culled cluster idles no lane of a working one).
    ``nlane`` must pass ``check_lanes``, so that the groups cover every lane exactly."""
    gw = wp.min(nlane, width)
    return gw, lane % gw, lane // gw, nlane // gw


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


@wp.func
def points_in_sdf(
    acc: Any, pen: float, exc: float, gw: int, sub: int, grp: int, ngrp: int,
    point_pos: wp.array(dtype=wp.vec3), cluster_center: wp.array(dtype=wp.vec3), cluster_radius: wp.array(dtype=float),
    cluster_point: wp.array(dtype=int), first: int, last: int,
    point_rest_part: wp.array(dtype=int), point_rest_depth: wp.array(dtype=float), pair_rest: float, allowance: float,
    skin: float, rest_shift: float,
    # the points' body: slot (-1 fixed), centre of mass, displacement, rotation
    po: int, co: wp.vec3, xo: wp.vec3, qo: wp.quat,
    # the SDF's part: index, slot (-1 fixed), centre of mass, displacement, rotation, world box, grid
    sdf_part: int, ps: int, cs: wp.vec3, xs: wp.vec3, qs: wp.quat, wlo: wp.vec3, whi: wp.vec3,
    sdf_data: wp.array(dtype=Any), offset: int, dims: wp.vec3i, origin: wp.vec3, inv_h: wp.vec3,
    sdf_cull: wp.array(dtype=float), cull_offset: int, lo: wp.vec3, hi: wp.vec3,
    vel: vec_bodies, kn: float, kd: float, turn: float,
):
    """One direction of a pair: the points of clusters ``first..last-1`` (assembled frame) of one
    body against the SDF of part ``sdf_part`` of another body (or a fixed part), the clusters
    shared out as ``cluster_lanes`` says. A fixed side has slot -1, zero displacement, the
    identity rotation and (so that its points are not moved by round-off) a zero centre.

    Depths are taken ``skin`` [unit] below the surface (``Model.contact_skin`` in the rollout):
    a point's depth is skin - SDF, so contact acts that far before the SDF's own surface, where
    the grid's interpolation error (worst in a corner) would hide a true penetration; the rest
    depths, measured below the model's skin, are shifted by ``rest_shift`` = the model's skin
    less this one.

    Returns the accumulator with every contact beyond its point's limit (``point_limit``) added
    (``add_contact``: the contact normal n points out of the SDF's part), the deepest
    penetration ``pen`` of the SDF's own surface [unit] and the deepest excess over a point's
    limit ``exc`` [unit], each the larger of the value passed in and this call's."""
    cwo = co + xo
    cws = cs + xs
    for k in range(first + grp, last, ngrp):
        if cluster_misses(cluster_center[k], cluster_radius[k], co, xo, qo, wlo, whi, cs, xs, qs, lo, hi):
            continue
        for i in range(cluster_point[k] + sub, cluster_point[k + 1], gw):
            p = cwo + wp.quat_rotate(qo, point_pos[i] - co)
            if not in_box(p, wlo, whi):
                continue
            yl = cs + wp.quat_rotate_inv(qs, p - cws)
            if not in_box(yl, lo, hi):
                continue
            if not sdf_may_reach(sdf_cull, cull_offset, dims, origin, inv_h, yl, skin):
                continue
            s = sdf_sample(sdf_data, offset, dims, origin, inv_h, yl)
            depth = skin - s[0]
            if depth <= 0.0:
                continue
            pen = wp.max(pen, -s[0])
            e = depth - point_limit(point_rest_part, point_rest_depth, i, sdf_part, pair_rest, allowance, rest_shift)
            if e <= 0.0:
                continue
            exc = wp.max(exc, e)
            g = wp.quat_rotate(qs, wp.vec3(s[1], s[2], s[3]))
            gl = wp.length(g)
            if gl < MIN_GRAD:
                continue
            acc = add_contact(acc, g / gl, p, po, cwo, ps, cws, vel, e, kn, kd, turn)
    return acc, pen, exc


def _rest_depth_kernel(grid) -> wp.Kernel:
    """The assembled pose's per-point penetration kernel, reading ``grid`` nodes."""

    def rest_depth_kernel(
        # Model:
        nparts: int,
        sdf_data: wp.array,  # of `grid` nodes: typed by grid_kernel
        sdf_offset: wp.array(dtype=int),
        sdf_dims: wp.array(dtype=wp.vec3i),
        sdf_origin: wp.array(dtype=wp.vec3),
        sdf_inv_h: wp.array(dtype=wp.vec3),
        sdf_cull: wp.array(dtype=float),
        sdf_cull_offset: wp.array(dtype=int),
        box_lo: wp.array(dtype=wp.vec3),
        box_hi: wp.array(dtype=wp.vec3),
        point_pos: wp.array(dtype=wp.vec3),
        # In:
        point_part: wp.array(dtype=int),
        skin: float,
        # Out:
        rest_part_out: wp.array(dtype=int),
        rest_depth_out: wp.array(dtype=float),
        pair_pen_out: wp.array2d(dtype=float),
        pair_rest_out: wp.array2d(dtype=float),
    ):
        """Per point: the part whose SDF it sits deepest in at rest, and that depth below the
        skin (skin - SDF, as ``points_in_sdf``); per pair (a, b): the deepest penetration of a's
        points into b's surface, and the deepest skin depth of those whose deepest part is not b.
        Launch with dim = npoints, the pair arrays zeroed."""
        i = wp.tid()
        a = point_part[i]
        p = point_pos[i]
        best = NO_PART
        deepest = float(0.0)
        for sweep in range(2):
            for b in range(nparts):
                if b == a or not in_box(p, box_lo[b], box_hi[b]):
                    continue
                if not sdf_may_reach(sdf_cull, sdf_cull_offset[b], sdf_dims[b], sdf_origin[b], sdf_inv_h[b], p, skin):
                    continue
                s = sdf_sample(sdf_data, sdf_offset[b], sdf_dims[b], sdf_origin[b], sdf_inv_h[b], p)[0]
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
                    wp.atomic_max(pair_rest_out, a, b, depth)
        rest_part_out[i] = best
        rest_depth_out[i] = deepest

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
    wp.launch(
        REST_DEPTH_KERNELS[model.sdf_data.dtype],
        dim=model.point_pos.shape[0],
        inputs=[
            model.nparts, model.sdf_data, model.sdf_offset, model.sdf_dims, model.sdf_origin, model.sdf_inv_h,
            model.sdf_cull, model.sdf_cull_offset, model.box_lo, model.box_hi, model.point_pos, point_part,
            model.contact_skin,
        ],
        outputs=[model.point_rest_part, model.point_rest_depth, pair_pen_out, model.pair_rest],
        device=point_part.device,
    )


__all__ = ["check_lanes", "points_in_sdf", "rest_depths"]
