"""Checks of ``fixtures.interlock_turn_lift``, the 3-part interlocking assembly (paper §6.4, Fig. 9):
valid solids without overlap, every single part and every rigid pair locally blocked, and the known
simultaneous motion (``fixtures.interlock_solution``) valid.

The reference is the independent plan checker (``asmwarp.check.check_plan``: exact mesh distances,
no SDF) and, for overlaps, ``asmwarp.overlap.refuse_overlaps`` on the simulator's scene. Motions
are given to the checker as plan steps of two frames (the assembled state, then the moved pose):
a step reports a violation when a pair penetrates beyond its threshold, max(initial, 0) +
(collision margin + tolerance).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
import trimesh

from asmwarp import fixtures as fx
from asmwarp.actions import action_set
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, SearchConfig, SimConfig

STEP = 0.3
"""Translation of the blocking checks [unit]; six times the default clearance."""
ANGLE_DEG = 10.0
"""Rotation of the blocking checks [degree]."""
FAST = CheckConfig()
"""Fewer surface samples for the many blocking motions (every one penetrates by 0.05 or more)."""
MOVING_SETS = [("base",), ("turner",), ("lifter",), ("turner", "lifter"), ("base", "turner"), ("base", "lifter")]
"""Every single part and every rigid pair (the third part fixed)."""


@lru_cache(maxsize=None)
def get():
    return fx.interlock_turn_lift()


def _plan(asm, steps, status="failure") -> dict:
    return {
        "schema": "asmwarp.plan/1",
        "assembly": {"name": asm.name, "source": "inline", "units_per_sim_unit": 1.0},
        "parts": list(asm.part_ids),
        "status": status,
        "planner": "hand",
        "config": {"sim": {"collision_margin": SimConfig().collision_margin}},
        "seed": 0,
        "device": "cpu",
        "time_s": 0.0,
        "disassembly": steps,
    }


def _step(parts, frames, status="failure") -> dict:
    """A disassembly step moving ``parts``; ``frames`` is a list of {part: (4, 4)}. A "failure"
    step removes nothing, so the steps of one plan are independent."""
    return {
        "parts": list(parts),
        "status": status,
        "frames": [{p: np.asarray(f[p]).tolist() for p in parts} for f in frames],
        "actions": [],
        "depth": 1,
        "nodes_expanded": 1,
        "sim_steps": len(frames),
        "max_penetration": 0.0,
    }


def _motions(centre: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The 6 axis translations by STEP and the 6 rotations by ANGLE_DEG about the x, y, z axes
    through ``centre``, as (label, 4x4)."""
    out = []
    for i, name in enumerate("xyz"):
        for sign in (1.0, -1.0):
            v = np.zeros(3)
            v[i] = sign * STEP
            out.append((f"{'+' if sign > 0 else '-'}{name}", trimesh.transformations.translation_matrix(v)))
    for i, name in enumerate("xyz"):
        for sign in (1.0, -1.0):
            axis = np.zeros(3)
            axis[i] = sign
            out.append((f"rot {'+' if sign > 0 else '-'}{name}",
                        trimesh.transformations.rotation_matrix(math.radians(ANGLE_DEG), axis, centre)))
    return out


def _centre_of_mass(asm, parts) -> np.ndarray:
    meshes = [asm.parts[asm.index(p)].mesh for p in parts]
    volume = sum(m.volume for m in meshes)
    return sum(m.volume * np.asarray(m.center_mass) for m in meshes) / volume


# ---------------------------------------------------------------------------------------------
# 1. solids and overlaps
# ---------------------------------------------------------------------------------------------


def test_parts_are_valid_solids():
    """Three watertight, outward-wound parts with positive volume, edges <= MAX_EDGE, a moderate
    triangle count, inside the box (also under any rotation: the diagonal is below BOX_SIZE)."""
    asm = get()
    assert sorted(asm.part_ids) == ["base", "lifter", "turner"]
    faces = 0
    for p in asm.parts:
        m = p.mesh
        assert m.is_watertight and m.is_winding_consistent and m.is_volume, p.id
        assert m.volume > 0, p.id
        assert m.edges_unique_length.max() <= fx.MAX_EDGE + 1e-9, p.id
        faces += len(m.faces)
    assert 3000 <= faces <= 15000
    lo, hi = asm.bounds()
    assert np.all(hi - lo <= fx.BOX_SIZE)
    assert np.linalg.norm(hi - lo) < fx.BOX_SIZE
    assert np.allclose((lo + hi) / 2, 0.0, atol=1e-6)


def test_no_overlap_in_simulation_scene():
    """The simulator's scene accepts the assembly (no pair overlaps beyond the limit) and sees no
    initial penetration: every contact has a clearance gap."""
    from asmwarp.overlap import refuse_overlaps
    from asmwarp.simulation import Scene

    scene = Scene.build(get(), device="cpu")
    refuse_overlaps(scene)
    assert float(np.max(scene.initial_penetration)) <= scene.sim.collision_margin


def test_checker_sees_no_initial_penetration():
    """The exact checker agrees: the assembled state penetrates nowhere, so every blocking
    threshold below is the bare allowance (margin + tolerance)."""
    asm = get()
    eye = {p: np.eye(4) for p in asm.part_ids}
    report = check_plan(_plan(asm, [_step([p], [eye, eye]) for p in asm.part_ids]), asm, FAST)
    assert report.valid, report.problems
    for sc in report.steps:
        assert all(v <= 1e-9 for v in sc.initial_penetration.values()), sc.initial_penetration


# ---------------------------------------------------------------------------------------------
# 2. local blocking
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("moving", MOVING_SETS, ids=["+".join(s) for s in MOVING_SETS])
def test_locally_blocked(moving):
    """Every axis translation by STEP and every rotation by ANGLE_DEG about the axes through the
    moving set's centre of mass (the set moving as one rigid body, the rest fixed) penetrates
    something beyond the checker's threshold."""
    asm = get()
    motions = _motions(_centre_of_mass(asm, moving))
    eye = {p: np.eye(4) for p in moving}
    steps = [_step(moving, [eye, {p: T for p in moving}]) for _, T in motions]
    report = check_plan(_plan(asm, steps), asm, FAST)
    free = [label for (label, _), sc in zip(motions, report.steps) if sc.violations == 0]
    assert not free, f"{'+'.join(moving)} can move locally: {free}"
    for sc in report.steps:
        # the assembled state itself is fine: the violation comes on the way to frame 1
        fv = sc.first_violation
        assert (fv["frame"], fv["s"] > 0.0) in ((0, True), (1, False))


# ---------------------------------------------------------------------------------------------
# 3. the known solution
# ---------------------------------------------------------------------------------------------


def test_meta_describes_the_interlock():
    asm = get()
    lock = asm.meta["interlock"]
    assert lock["members"] == ["turner", "lifter"] and lock["base"] == "base"
    assert lock["turn_axis"] == [0.0, 0.0, 1.0] and lock["turn_deg"] == 90.0
    assert np.allclose(lock["turn_point"][:2], 0.0)
    # the coupling: a turn by turn_deg lifts the lifter by lift
    assert math.isclose(-math.radians(lock["turn_deg"]) / lock["twist_rate"], lock["lift"])
    assert set(lock["paths"]) == {"turner", "lifter"}
    assert asm.meta["removal"]["parts"] == ["turner", "lifter"] and asm.meta["removal"]["path"] == []
    labels = {a.label for a in action_set(SearchConfig(), rotation=True)}
    assert lock["actions"] == {"turner": "torque +z", "lifter": "+z"}
    assert set(lock["actions"].values()) <= labels


def test_solution_frames():
    """The solution's shape: identity first; at the end of phase 1 the turner has turned by
    turn_deg about the axis and the lifter risen by lift without turning; then both rise."""
    asm = get()
    lock = asm.meta["interlock"]
    frames = fx.interlock_solution(asm, frames=6)
    assert len(frames) == 13
    assert all(np.allclose(T, np.eye(4)) for T in frames[0].values())
    mid = frames[6]
    turn = trimesh.transformations.rotation_matrix(math.radians(lock["turn_deg"]), lock["turn_axis"], lock["turn_point"])
    assert np.allclose(mid["turner"], turn)
    assert np.allclose(mid["lifter"][:3, :3], np.eye(3)) and np.allclose(mid["lifter"][:3, 3], [0, 0, lock["lift"]])
    assert np.allclose(frames[-1]["turner"][:3, 3] - mid["turner"][:3, 3], [0, 0, lock["travel"]])
    assert np.allclose(frames[-1]["lifter"][:3, 3], [0, 0, lock["lift"] + lock["travel"]])


def test_known_solution_passes_check_plan():
    """Turner and lifter moving together along ``interlock_solution`` (the turn with the coupled
    lift, then both up) penetrate nothing and end disassembled."""
    asm = get()
    frames = fx.interlock_solution(asm, frames=12)
    report = check_plan(_plan(asm, [_step(["turner", "lifter"], frames, "success")], "success"), asm)
    assert report.valid, report.problems
    sc = report.steps[0]
    assert sc.frames_checked == sc.frames == len(frames) == 25
    assert sc.violations == 0 and sc.separated is True


def test_rotated_copy_keeps_its_solution():
    """``fixtures.rotated`` carries the interlock's axis, point and paths into the rotated frame:
    the solution read from the rotated copy is the original's conjugated by the rotation, and it
    passes the check on the rotated parts."""
    asm = get()
    rot = fx.rotated(asm, np.random.default_rng(5))
    lock = rot.meta["interlock"]
    R, centre = np.asarray(rot.meta["rotation"]), np.asarray(rot.meta["rotation_centre"])
    to_rotated = np.eye(4)
    to_rotated[:3, :3], to_rotated[:3, 3] = R, centre - R @ centre
    assert np.allclose(lock["turn_axis"], R @ asm.meta["interlock"]["turn_axis"])
    assert "actions" not in lock
    frames = fx.interlock_solution(rot, frames=12)
    for original, moved in zip(fx.interlock_solution(asm, frames=12), frames):
        for pid, T in original.items():
            assert np.allclose(moved[pid], to_rotated @ T @ np.linalg.inv(to_rotated), atol=1e-9)
    report = check_plan(_plan(rot, [_step(["turner", "lifter"], frames, "success")], "success"), rot)
    assert report.valid, report.problems
    assert report.steps[0].violations == 0 and report.steps[0].separated is True


# ---------------------------------------------------------------------------------------------
# 4. the action signs
# ---------------------------------------------------------------------------------------------


def test_actions_match_the_turn_that_lifts():
    """A small piece of the coupled motion with the recorded signs (the turner turning about +z,
    the lifter rising) is free; with either sign flipped it is blocked."""
    asm = get()
    lock = asm.meta["interlock"]
    angle = math.radians(ANGLE_DEG)
    rise = lock["lift"] * ANGLE_DEG / lock["turn_deg"]
    assert lock["actions"]["turner"] == "torque +z" and lock["actions"]["lifter"] == "+z"

    def pose(turn_sign, lift_sign):
        return {"turner": trimesh.transformations.rotation_matrix(turn_sign * angle, lock["turn_axis"], lock["turn_point"]),
                "lifter": trimesh.transformations.translation_matrix([0.0, 0.0, lift_sign * rise])}

    eye = {p: np.eye(4) for p in ("turner", "lifter")}
    signs = [(1, 1), (-1, 1), (1, -1), (-1, -1)]
    steps = [_step(["turner", "lifter"], [eye, pose(*s)]) for s in signs]
    report = check_plan(_plan(asm, steps), asm, FAST)
    violations = {s: sc.violations for s, sc in zip(signs, report.steps)}
    assert violations[(1, 1)] == 0, violations
    assert all(violations[s] > 0 for s in signs[1:]), violations
