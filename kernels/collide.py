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

from .contact import check_lanes, cluster_lanes, moving_body_contacts, vec_none
from .types import GRID_DTYPES, Model, grid_kernel, vec_bodies

wp.set_module_options({"enable_backward": False})


def _pose_penetration_kernel(grid) -> wp.Kernel:
    """The pose test's kernel, reading ``grid`` nodes (``grid_kernel``)."""

    def pose_penetration_kernel(
        model: int,  # typed by grid_kernel
        nlane: int,
        prefix: int,
        part_state_in: wp.array2d(dtype=int),
        allowance: float,
        com_in: wp.vec3,
        pos_in: wp.array(dtype=wp.vec3),
        rot_in: wp.array(dtype=wp.quat),
        pen_out: wp.array2d(dtype=float),
        excess_out: wp.array2d(dtype=float),
        first_invalid_out: wp.array(dtype=int),
    ):
        """Penetrations of every pose (``pose_penetration``; ``part_state_in`` is its one row).
        Launch with dim = (npose, nlane), pen and excess zeroed and first_invalid set to npose."""
        poseid, lane = wp.tid()
        if prefix != 0 and first_invalid_out[0] < poseid:
            return
        lanes = cluster_lanes(lane, nlane, model.cluster_width)
        # no force (vec_none), only the penetrations, below no skin
        acc, worst = moving_body_contacts(vec_none(), model, lanes, part_state_in, 0, 0, model.nparts, allowance, 0.0,
                                          model.contact_skin, com_in, pos_in[poseid], rot_in[poseid],
                                          vec_bodies(), 0.0, 0.0, 0.0, pen_out, excess_out, poseid)
        if worst > 0.0:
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
    wp.launch(POSE_PENETRATION_KERNELS[model.sdf_data.dtype], dim=(npose, lanes),
              inputs=[model.device(), lanes, int(prefix), part_state.reshape((1, part_state.shape[0])), allowance,
                      com, pos, rot],
              outputs=[pen_out, excess_out, first_invalid_out], device=pos.device)


__all__ = ["pose_penetration"]
