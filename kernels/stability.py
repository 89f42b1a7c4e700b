"""Stability of sub-assemblies under gravity (the check of ASAP, Tian et al., ICRA 2024): many
candidate worlds advanced together in one launch.

A *stand* is one candidate world: each part of the scene is absent, held (``PART_FIXED``: welded
to the world, as a gripper holds it) or free (``PART_MOVING``), every free part a rigid body of
its own. Its gravity ``g`` and its ground plane (unit normal ``u``, the plane ``u . x = h0``) are
given in the scene's assembled frame, so that a ground pose turns gravity and the ground, not the
parts' grids.

Contact between parts is the path planner's (``kernels/contact.py``: ``pair_contacts``, both ways
of every pair, each point limited at its depth at rest), with friction added by the accumulator
this module defines: ASAP's regularised Coulomb law, a tangential force ``-k_t v_t`` on each
contact, capped at ``mu |f_n|``. Each free part's contact points also meet the ground, at depth
``h0 - u . p``, with the same law.

Integration is backward Euler per body (the paper's BDF1): the normal stiffness and the friction
damping are linearised into the body's 6 x 6 system ``(M + h^2 k_n sum a a^T + h c sum t t^T) v'
= M v + h (F + m g)``, the other bodies' velocities taken as known. The free parts are solved one
after another within a step (Gauss-Seidel), each against the others as they have moved so far.
One thread advances one stand through every step, so that no host sync is needed.

The parts are first let settle for ``settle`` steps (a part drawn a clearance above its seat
drops onto it). From then on the kernel reports, per stand and part, the largest displacement any
of its points reached from where it settled (the bound ``|x| + 2 |sin(theta / 2)| r`` of a body
moved by x and turned by theta, r the part's radius about its centre of mass), and which parts,
and the ground, it touched in the first window of steps after settling and when last. A stand
ends early once a part has fallen, or once every part has come to rest.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .contact import (
    ACC_COUNT,
    ACC_DT,
    ACC_KT,
    ACC_MATRIX,
    ACC_MU,
    Lanes,
    add_contact,
    box_overlap,
    cluster_lanes,
    moved_box,
    pair_contacts,
    set_body_row,
    vec_stand,
)
from .rollout import integrate_rotation
from .threads import run_slabs
from .types import GRID_DTYPES, PART_ABSENT, PART_MOVING, Model, grid_kernel, vec_bodies

wp.set_module_options({"enable_backward": False})

@wp.func
def ground_contacts(acc: vec_stand, model: Any, part: int, c: wp.vec3, x: wp.vec3, q: wp.quat,
                    vel: vec_bodies, up: wp.vec3, h0: float, kn: float, kd: float):
    """The contacts of ``part``'s points (its body at displacement x, rotation q about c) with the
    ground plane ``up . p = h0``: depth ``h0 - up . p``, normal ``up``, the ground held."""
    cw = c + x
    for k in range(model.cluster_start[part], model.cluster_start[part + 1]):
        centre = cw + wp.quat_rotate(q, model.cluster_center[k] - c)
        if wp.dot(up, centre) - model.cluster_radius[k] > h0:
            continue
        for i in range(model.cluster_point[k], model.cluster_point[k + 1]):
            p = cw + wp.quat_rotate(q, model.point_pos[i] - c)
            e = h0 - wp.dot(up, p)
            if e > 0.0:
                acc = add_contact(acc, up, p, 0, cw, -1, wp.vec3(0.0), vel, e, kn, kd, 1.0)
    return acc


@wp.func
def solve_body(acc: vec_stand, m: float, iw: wp.mat33, v: wp.vec3, w: wp.vec3, g: wp.vec3, h: float):
    """Backward Euler velocities (v', w') of one body of mass m and world inertia iw from its
    accumulated contacts and gravity g, by the 3 x 3 Schur complement."""
    a11 = wp.identity(3, dtype=float) * m
    a12 = wp.mat33()
    a21 = wp.mat33()
    a22 = iw
    for i in range(3):
        for j in range(3):
            a11[i, j] += acc[ACC_MATRIX + 6 * i + j]
            a12[i, j] = acc[ACC_MATRIX + 6 * i + 3 + j]
            a21[i, j] = acc[ACC_MATRIX + 6 * (3 + i) + j]
            a22[i, j] += acc[ACC_MATRIX + 6 * (3 + i) + 3 + j]
    b1 = v * m + (wp.vec3(acc[0], acc[1], acc[2]) + g * m) * h
    b2 = iw * w + wp.vec3(acc[3], acc[4], acc[5]) * h
    a11i = wp.inverse(a11)
    schur = a22 - a21 * a11i * a12
    w_new = wp.inverse(schur) * (b2 - a21 * (a11i * b1))
    return a11i * (b1 - a12 * w_new), w_new


@wp.func
def world_inertia(ib: wp.mat33, q: wp.quat):
    rm = wp.quat_to_matrix(q)
    return rm * ib * wp.transpose(rm)


@wp.func
def record_touch(touch_start: wp.array3d(dtype=int), touch_last: wp.array3d(dtype=int), wid: int, b: int, o: int,
                 step: int, settle: int, window: int):
    """Column b touches column o at ``step``: mark it in ``touch_start`` if the step is one of the
    ``window`` from ``settle`` on, and keep ``step + 1`` in ``touch_last``."""
    if step >= settle and step < settle + window:
        touch_start[wid, b, o] = 1
    touch_last[wid, b, o] = step + 1


@wp.func
def others_contacts(acc: vec_stand, model: Any, lanes: Lanes, wid: int, b: int, first: int, count: int,
                    state: wp.array2d(dtype=int), com: wp.array(dtype=wp.vec3), pos: wp.array2d(dtype=wp.vec3),
                    rot: wp.array2d(dtype=wp.quat), lin_vel: wp.array2d(dtype=wp.vec3),
                    ang_vel: wp.array2d(dtype=wp.vec3), vel: vec_bodies, kn: float, kd: float, allowance: float,
                    touch_start: wp.array3d(dtype=int), touch_last: wp.array3d(dtype=int), step: int, settle: int,
                    window: int):
    """Stand ``wid``'s free column b (velocity ``vel[0:6]``) against every other part present
    whose box meets its box, held or free (``pair_contacts``, a free one as slot 1 with its
    velocity in ``vel[6:12]``), the touches recorded (``record_touch``)."""
    bp = first + b
    cb = com[bp]
    xb = pos[wid, b]
    qb = rot[wid, b]
    blo, bhi = moved_box(model.box_lo[bp], model.box_hi[bp], cb, xb, qb)
    for o in range(count):
        so = state[wid, o]
        if o == b or so == PART_ABSENT:
            continue
        op = first + o
        slot = int(-1)
        co = wp.vec3(0.0)
        xo = wp.vec3(0.0)
        qo = wp.quat_identity()
        if so == PART_MOVING:
            slot = 1
            co = com[op]
            xo = pos[wid, o]
            qo = rot[wid, o]
            vel = set_body_row(vel, 1, lin_vel[wid, o], ang_vel[wid, o])
        olo, ohi = moved_box(model.box_lo[op], model.box_hi[op], co, xo, qo)
        if not box_overlap(blo, bhi, olo, ohi):
            continue
        before = acc[ACC_COUNT]
        acc, pen, exc = pair_contacts(acc, model, lanes, allowance, model.contact_skin, 0.0,
                                      bp, 0, cb, xb, qb, blo, bhi, op, slot, co, xo, qo, olo, ohi, vel, kn, kd, 1.0)
        if acc[ACC_COUNT] > before:
            record_touch(touch_start, touch_last, wid, b, o, step, settle, window)
    return acc


@wp.func
def integrate_body(acc: vec_stand, m: float, ib: wp.mat33, r: float, g: wp.vec3, dt: float, wid: int, b: int,
                   pos: wp.array2d(dtype=wp.vec3), rot: wp.array2d(dtype=wp.quat), lin_vel: wp.array2d(dtype=wp.vec3),
                   ang_vel: wp.array2d(dtype=wp.vec3), moved: wp.array2d(dtype=float), ref_pos: wp.array2d(dtype=wp.vec3),
                   ref_rot: wp.array2d(dtype=wp.quat), measure: int):
    """One backward-Euler step of column b of stand ``wid`` (mass m, body inertia ib, radius r)
    from its accumulated contacts and gravity g, written back; returns its largest displacement
    from its settled pose (``ref_pos``/``ref_rot``) so far, taken only where ``measure``, and the
    speed bound of its points [unit, unit/s]."""
    q = rot[wid, b]
    v, w = solve_body(acc, m, world_inertia(ib, q), lin_vel[wid, b], ang_vel[wid, b], g, dt)
    q = integrate_rotation(q, w, dt)
    x = pos[wid, b] + v * dt
    pos[wid, b] = x
    rot[wid, b] = q
    lin_vel[wid, b] = v
    ang_vel[wid, b] = w
    most = moved[wid, b]
    if measure != 0:
        turn = q * wp.quat_inverse(ref_rot[wid, b])
        most = wp.max(most, wp.length(x - ref_pos[wid, b]) + 2.0 * wp.length(wp.vec3(turn[0], turn[1], turn[2])) * r)
        moved[wid, b] = most
    return most, wp.length(v) + wp.length(w) * r


@wp.func
def count_quiet(fast: float, rest_speed: float, quiet: int, calm: float, window: int):
    """The steps a stand has been quiet for, and the speed its quiet spell started at, after a
    step whose fastest point moved at ``fast``: quiet while slower than ``rest_speed``; a spell
    that would reach ``window`` steps while faster than it began (slow but speeding up: tipping
    off a balance) begins again instead."""
    if fast >= rest_speed:
        return 0, calm
    if quiet == 0 or (quiet + 1 >= window and fast > calm):
        return 1, fast
    return quiet + 1, calm


def _stand_kernel(grid) -> wp.Kernel:
    """The stand kernel, reading ``grid`` nodes."""

    def stand_kernel(
        model: int,  # typed by grid_kernel
        world0: int,
        state: wp.array2d(dtype=int), part_first: wp.array(dtype=int), part_count: wp.array(dtype=int),
        com: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), inertia: wp.array(dtype=wp.mat33),
        radius: wp.array(dtype=float),
        gravity: wp.array(dtype=wp.vec3), up: wp.array(dtype=wp.vec3), height: wp.array(dtype=float),
        pos: wp.array2d(dtype=wp.vec3), rot: wp.array2d(dtype=wp.quat),
        lin_vel: wp.array2d(dtype=wp.vec3), ang_vel: wp.array2d(dtype=wp.vec3),
        moved: wp.array2d(dtype=float), touch_start: wp.array3d(dtype=int), touch_last: wp.array3d(dtype=int),
        steps_run: wp.array(dtype=int), ref_pos: wp.array2d(dtype=wp.vec3), ref_rot: wp.array2d(dtype=wp.quat),
        kn: float, kd: float, kt: float, mu: float, dt: float, nsubstep: int, settle: int, window: int,
        allowance: float, fall_limit: float, rest_speed: float,
    ):
        """Advance stand ``world0 + tid`` by ``nsubstep`` steps of ``dt``. Column j of a stand is the
        model's part ``part_first + j`` (``com``, ``mass``, ``inertia``, ``radius`` are per model
        part); ``pos`` .. ``ang_vel`` and ``moved`` are per stand and column, updated in place;
        ``ref_pos``/``ref_rot`` take each free part's pose at step ``settle``, and ``moved`` the
        largest displacement from it after; ``touch_start`` (stand, column, column or ncol for the
        ground) is set to 1 for every contact a free part has in the ``window`` steps from
        ``settle``, ``touch_last`` to the last step (from 1)
        it had it, and ``steps_run`` to the steps the stand ran: a contact is the end's if it was
        seen in its last ``window`` steps (a window, not one step, so that a resting contact that
        flickers is not read as lost). A stand stops once a part has moved more than
        ``fall_limit`` [unit] (it has fallen), or once, two windows after settling, every free part's points
        have moved slower than ``rest_speed`` [unit/s] for a window and no faster at its end than
        at its start (it has settled; a part tipping off a balance is slow but speeding up)."""
        wid = wp.tid() + world0
        first = part_first[wid]
        count = part_count[wid]
        ground = touch_start.shape[2] - 1
        lanes = cluster_lanes(0, 1, model.cluster_width)
        fell = int(0)
        quiet = int(0)
        ran = int(0)
        calm = float(0.0)  # the speed a quiet window started at
        for step in range(nsubstep):
            if fell != 0 or (step >= settle + 2 * window and quiet >= window):
                break
            ran = step + 1
            fast = float(0.0)
            for b in range(count):
                if state[wid, b] != PART_MOVING:
                    continue
                bp = first + b
                cb = com[bp]
                xb = pos[wid, b]
                qb = rot[wid, b]
                if step == settle:  # settled: displacements count from here
                    ref_pos[wid, b] = xb
                    ref_rot[wid, b] = qb
                vel = set_body_row(vec_bodies(), 0, lin_vel[wid, b], ang_vel[wid, b])
                acc = vec_stand()
                acc[ACC_KT] = kt
                acc[ACC_MU] = mu
                acc[ACC_DT] = dt
                acc = others_contacts(acc, model, lanes, wid, b, first, count, state, com, pos, rot, lin_vel, ang_vel,
                                      vel, kn, kd, allowance, touch_start, touch_last, step, settle, window)
                before = acc[ACC_COUNT]
                acc = ground_contacts(acc, model, bp, cb, xb, qb, vel, up[wid], height[wid], kn, kd)
                if acc[ACC_COUNT] > before:
                    record_touch(touch_start, touch_last, wid, b, ground, step, settle, window)
                mb, speed = integrate_body(acc, mass[bp], inertia[bp], radius[bp], gravity[wid], dt, wid, b,
                                           pos, rot, lin_vel, ang_vel, moved, ref_pos, ref_rot,
                                           wp.where(step >= settle, 1, 0))
                if mb > fall_limit:
                    fell = 1
                fast = wp.max(fast, speed)
            quiet, calm = count_quiet(fast, rest_speed, quiet, calm, window)
        steps_run[wid] = ran

    return grid_kernel(stand_kernel, "stand_kernel", grid)


STAND_KERNELS = {grid: _stand_kernel(grid) for grid in GRID_DTYPES.values()}
"""The stand kernel by the grids' storage type."""


def settle_stands(model: Model, arrays: dict, *, kn: float, kd: float, kt: float, mu: float, dt: float,
                  nsubstep: int, settle: int, window: int, allowance: float, fall_limit: float, rest_speed: float,
                  threads: int = 1) -> None:
    """Advance every stand of ``arrays`` (the kernel's arrays by argument name: ``state`` (S,
    ncol) ... ``steps_run`` (S,); see ``stand_kernel``) by at most ``nsubstep`` steps of ``dt``
    [s], one thread a stand. ``moved`` and the touch arrays must be zeroed by the caller.
    On the CPU ``threads`` > 1 shares the stands out over that many host threads; a stand's
    result does not depend on it."""
    names = ("state", "part_first", "part_count", "com", "mass", "inertia", "radius", "gravity", "up", "height",
             "pos", "rot", "lin_vel", "ang_vel", "moved", "touch_start", "touch_last", "steps_run", "ref_pos", "ref_rot")
    device = arrays["state"].device
    kernel = STAND_KERNELS[model.sdf_data.dtype]
    nstand = arrays["state"].shape[0]

    def launch(a: int, b: int) -> None:
        wp.launch(kernel, dim=b - a, inputs=[model.device(), a, *[arrays[n] for n in names],
                                             kn, kd, kt, mu, dt, nsubstep, settle, window, allowance, fall_limit,
                                             rest_speed],
                  device=device)

    if nstand == 0:
        return
    if device.is_cpu and threads > 1:
        run_slabs(kernel, device, nstand, threads, launch)
    else:
        launch(0, nstand)


__all__ = ["settle_stands"]
