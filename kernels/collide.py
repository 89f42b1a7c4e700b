"""Batched collision test of candidate poses: the geometric planners' state validity (App. C).

For each of N poses of one moving rigid body, the contact points of every moving part are
tested against each fixed part's SDF, and the fixed part's points against the moving part's
SDF, as in the rollout (``kernels/rollout.py``) but without dynamics: one pose, no substeps.
Per pose and fixed part the kernel reports the deepest penetration, and the deepest excess of a
point over its own limit (its depth at rest plus an allowance, ``kernels/contact.py``), so that
a pose is valid when its excess row is zero, and the index of the first invalid pose. Depths are
the SDF's own (no contact skin): the allowance the caller passes keeps its own share of the
margin for the grid's error (``SearchConfig.geometric_margin_fraction``). The poses of an edge are its states in order, and only
its valid prefix matters: with ``prefix`` set, a pose after one already found invalid is skipped
(its rows stay zero). A CPU launch runs its threads in order, so there the skip is exact and an
edge costs only up to its first collision; on a GPU poses run together and few are skipped.

A pose is applied about the body's centre of mass, as ``Data.pos``/``Data.rot``: a point x0 of
the moving body is at ``com + pos + rot * (x0 - com)``.
"""

from __future__ import annotations

import warp as wp

from .contact import box_overlap, check_lanes, cluster_lanes, moved_box, points_in_sdf, vec_none
from .types import GRID_DTYPES, PART_FIXED, PART_MOVING, Model, grid_kernel, vec_bodies

wp.set_module_options({"enable_backward": False})


def _pose_penetration_kernel(grid) -> wp.Kernel:
    """The pose test's kernel, reading ``grid`` nodes (``grid_kernel``)."""

    def pose_penetration_kernel(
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
        cluster_center: wp.array(dtype=wp.vec3),
        cluster_radius: wp.array(dtype=float),
        cluster_start: wp.array(dtype=int),
        cluster_point: wp.array(dtype=int),
        cluster_width: int,
        point_rest_part: wp.array(dtype=int),
        point_rest_depth: wp.array(dtype=float),
        pair_rest: wp.array2d(dtype=float),
        contact_skin: float,
        # In:
        nlane: int,
        prefix: int,
        part_state_in: wp.array(dtype=int),
        allowance: float,
        com_in: wp.vec3,
        pos_in: wp.array(dtype=wp.vec3),
        rot_in: wp.array(dtype=wp.quat),
        # Out:
        pen_out: wp.array2d(dtype=float),
        excess_out: wp.array2d(dtype=float),
        first_invalid_out: wp.array(dtype=int),
    ):
        """Penetrations of every pose. Launch with dim = (npose, nlane), pen and excess zeroed and
        first_invalid set to npose."""
        poseid, lane = wp.tid()
        if prefix != 0 and first_invalid_out[0] < poseid:
            return
        c = com_in
        x = pos_in[poseid]
        q = rot_in[poseid]
        gw, sub, grp, ngrp = cluster_lanes(lane, nlane, cluster_width)
        zero = wp.vec3(0.0)  # the pose of a fixed part
        still = wp.quat_identity()
        acc = vec_none()  # no force: only the penetrations
        vel = vec_bodies()
        for mp in range(nparts):
            if part_state_in[mp] != PART_MOVING:
                continue
            mlo = box_lo[mp]
            mhi = box_hi[mp]
            mwlo, mwhi = moved_box(mlo, mhi, c, x, q)
            for fp in range(nparts):
                if part_state_in[fp] != PART_FIXED:
                    continue
                flo = box_lo[fp]
                fhi = box_hi[fp]
                if not box_overlap(mwlo, mwhi, flo, fhi):
                    continue
                pen = float(0.0)
                exc = float(0.0)
                # moving points in the fixed part's SDF (the fixed part is in the assembled frame)
                acc, pen, exc = points_in_sdf(
                    acc, pen, exc, gw, sub, grp, ngrp, point_pos, cluster_center, cluster_radius, cluster_point,
                    cluster_start[mp], cluster_start[mp + 1],
                    point_rest_part, point_rest_depth, pair_rest[mp, fp], allowance, 0.0, contact_skin,
                    0, c, x, q, fp, -1, zero, zero, still, flo, fhi,
                    sdf_data, sdf_offset[fp], sdf_dims[fp], sdf_origin[fp], sdf_inv_h[fp],
                    sdf_cull, sdf_cull_offset[fp], flo, fhi,
                    vel, 0.0, 0.0, 0.0)
                # fixed points in the moving part's SDF (sampled in the moving part's assembled frame)
                acc, pen, exc = points_in_sdf(
                    acc, pen, exc, gw, sub, grp, ngrp, point_pos, cluster_center, cluster_radius, cluster_point,
                    cluster_start[fp], cluster_start[fp + 1],
                    point_rest_part, point_rest_depth, pair_rest[fp, mp], allowance, 0.0, contact_skin,
                    -1, zero, zero, still, mp, 0, c, x, q, mwlo, mwhi,
                    sdf_data, sdf_offset[mp], sdf_dims[mp], sdf_origin[mp], sdf_inv_h[mp],
                    sdf_cull, sdf_cull_offset[mp], mlo, mhi,
                    vel, 0.0, 0.0, 0.0)
                if pen > 0.0:
                    wp.atomic_max(pen_out, poseid, fp, pen)
                if exc > 0.0:
                    wp.atomic_max(excess_out, poseid, fp, exc)
                    wp.atomic_min(first_invalid_out, 0, poseid)

    return grid_kernel(pose_penetration_kernel, "pose_penetration_kernel", grid)


POSE_PENETRATION_KERNELS = {grid: _pose_penetration_kernel(grid) for grid in GRID_DTYPES.values()}
"""The pose test's kernel by the grids' storage type."""


def pose_penetration(model: Model, part_state: wp.array, allowance: float, com: wp.vec3, pos: wp.array,
                     rot: wp.array, pen_out: wp.array, excess_out: wp.array, first_invalid_out: wp.array, *,
                     lanes: int, prefix: bool) -> None:
    """Deepest penetration per pose and fixed part, the deepest excess of a point over its limit,
    and the first pose where a point exceeds its limit.

    Args:
        model: the scene's static data.
        part_state: (nparts,) int, PART_ABSENT / PART_FIXED / PART_MOVING, shared by all poses.
        allowance: penetration a point may reach beyond its depth at rest [unit]
            (``kernels.contact.point_limit``).
        com: the moving body's centre of mass in the assembled pose [unit].
        pos: (npose,) vec3, centre-of-mass displacement of each pose [unit].
        rot: (npose,) quat, rotation about the centre of mass, xyzw.
        pen_out: (npose, nparts) float out: deepest penetration into (or of) each fixed part
            [unit], >= 0 (zeroed here first).
        excess_out: (npose, nparts) float out: deepest penetration of a point beyond its limit
            [unit], >= 0; > 0 means the pose collides (zeroed here first).
        first_invalid_out: (1,) int out: index of the first pose with an excess, npose if none.
        lanes: threads per pose sharing out its point clusters (``cluster_lanes``; 1 on the CPU,
            where a launch runs on one thread; a block's worth on a GPU).
        prefix: skip the poses after the first invalid one (their rows are then unspecified).
    """
    check_lanes(lanes, model.cluster_width)
    npose = pos.shape[0]
    pen_out.zero_()
    excess_out.zero_()
    first_invalid_out.fill_(npose)
    if npose == 0:
        return
    wp.launch(
        POSE_PENETRATION_KERNELS[model.sdf_data.dtype],
        dim=(npose, lanes),
        inputs=[
            model.nparts, model.sdf_data, model.sdf_offset, model.sdf_dims, model.sdf_origin,
            model.sdf_inv_h, model.sdf_cull, model.sdf_cull_offset, model.box_lo, model.box_hi, model.point_pos,
            model.cluster_center, model.cluster_radius, model.cluster_start, model.cluster_point, model.cluster_width,
            model.point_rest_part, model.point_rest_depth, model.pair_rest, model.contact_skin,
            lanes, int(prefix), part_state, allowance, com, pos, rot,
        ],
        outputs=[pen_out, excess_out, first_invalid_out],
        device=pos.device,
    )


__all__ = ["pose_penetration"]
