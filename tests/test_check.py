"""Tests of the independent plan checker (asmwarp.check) on assemblies built in code."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import trimesh

from asmwarp.assembly import InputError, assembly_from_meshes
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, SimConfig
from asmwarp.plan import load_plan_assembly

MARGIN = SimConfig().collision_margin
TOL = CheckConfig().tolerance
FAST = CheckConfig(sample_edge=0.25)
"""Coarser samples keep the peg tests quick; the cube tests use the defaults."""


def _units(assembly) -> float:
    """Input units per simulation unit: the longest edge of the assembly's box over 10."""
    lo, hi = assembly.bounds()
    return float(np.max(hi - lo)) / SimConfig().box_size


def _subdivided(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.5)
    return trimesh.Trimesh(v, f)


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


@pytest.fixture(scope="module")
def peg_assembly():
    """A 4x4x3 block (z in [0, 3]) with a blind hole of radius 1 and depth 2, and a peg of radius
    0.95 (clearance 0.05) standing on the hole's bottom (z in [1, 4])."""
    block = _box([-2, -2, 0], [2, 2, 3])
    hole = trimesh.creation.cylinder(radius=1.0, height=2.2, sections=32)
    hole.apply_translation([0, 0, 3 - 1.1 + 0.1])  # z in [1, 3.2]
    block = _subdivided(trimesh.boolean.difference([block, hole], engine="manifold"))
    peg = trimesh.creation.cylinder(radius=0.95, height=3.0, sections=32)
    peg.apply_translation([0, 0, 2.5])
    peg = _subdivided(peg)
    return assembly_from_meshes("peg-in-hole", {"block": block, "peg": peg})


def _T(t=(0, 0, 0), R=None) -> list:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T.tolist()


def _step(part, frames, status="success"):
    return {
        "parts": [part],
        "status": status,
        "frames": [{part: f} for f in frames],
        "actions": [],
        "depth": 1,
        "nodes_expanded": 1,
        "sim_steps": len(frames),
        "max_penetration": 0.0,
    }


def _plan(parts, steps, status="success", units=1.0):
    return {
        "schema": "asmwarp.plan/1",
        "assembly": {"name": "test", "source": "inline", "units_per_sim_unit": units},
        "parts": parts,
        "status": status,
        "planner": "hand",
        "config": {"sim": {"collision_margin": MARGIN}},
        "seed": 0,
        "device": "cpu",
        "time_s": 0.0,
        "disassembly": steps,
    }


def _lift_frames(n, dz=0.2):
    return [_T((0, 0, dz * i)) for i in range(n)]


# --- peg in hole -----------------------------------------------------------------------------


def test_lift_out_is_valid(peg_assembly):
    plan = _plan(["block", "peg"], [_step("peg", _lift_frames(12))])  # up to z + 2.2: clear
    json.dumps(plan)  # a plan is plain JSON
    rep = check_plan(plan, peg_assembly, FAST)
    assert rep.valid, rep.format()
    (s,) = rep.steps
    assert s.separated and s.separation_required
    assert s.frames_checked == 12
    assert s.poses_checked > 0  # the motion between frames was checked too
    assert rep.max_penetration < 1e-6
    assert s.threshold["block"] == pytest.approx((MARGIN + TOL) * _units(peg_assembly), abs=1e-6)
    json.dumps(rep.to_dict())
    assert "VALID" in rep.format()


def test_lift_stopped_early_is_not_separated(peg_assembly):
    plan = _plan(["block", "peg"], [_step("peg", _lift_frames(6))])  # z + 1.0: still in the hole
    rep = check_plan(plan, peg_assembly, FAST)
    assert not rep.valid
    (s,) = rep.steps
    assert s.separated is False
    assert rep.max_penetration < 1e-6
    assert any("not disassembled" in p for p in s.problems), s.problems
    assert "INVALID" in rep.format()


def test_partial_failed_step_needs_no_separation(peg_assembly):
    plan = _plan(["block", "peg"], [_step("peg", _lift_frames(6), status="failure")], status="failure")
    rep = check_plan(plan, peg_assembly, FAST)
    assert rep.valid, rep.format()
    assert rep.steps[0].separated is False and not rep.steps[0].separation_required
    # ... but a plan claiming success with a failed step is not valid
    plan["status"] = "success"
    rep = check_plan(plan, peg_assembly, FAST)
    assert not rep.valid
    assert any("plan status is success" in p for p in rep.problems)


def test_sideways_through_wall_is_invalid(peg_assembly):
    frames = [_T((0.2 * i, 0, 0)) for i in range(6)]
    plan = _plan(["block", "peg"], [_step("peg", frames, status="failure")], status="failure")
    rep = check_plan(plan, peg_assembly, FAST)
    assert not rep.valid
    (s,) = rep.steps
    # the peg's 0.05 clearance is used up a quarter of the way to frame 1, and the motion is
    # checked closely enough there that the first violation is within one motion step of its limit
    allowance = (MARGIN + TOL) * _units(peg_assembly)
    fv = s.first_violation
    assert fv["frame"] == 0 and 0.25 < fv["s"] < 0.3 and fv["other"] == "block"
    assert allowance < fv["penetration"] < allowance + CheckConfig().motion_step * _units(peg_assembly) + 1e-4
    assert s.max_frame == 5 and s.max_part == "block"
    assert any("between frames 0 and 1" in p and "'block'" in p and "penetrates" in p for p in s.problems), s.problems


def _one_frame_problem(assembly, frames, part="peg", parts=("block", "peg")):
    plan = _plan(list(parts), [_step(part, frames, status="failure")], status="failure")
    rep = check_plan(plan, assembly, FAST)
    assert not rep.valid
    return rep


def test_non_rigid_matrix(peg_assembly):
    frames = _lift_frames(3)
    frames[1] = (np.diag([1.0, 1.0, 1.2, 1.0]) @ np.array(frames[1])).tolist()  # a stretch
    rep = _one_frame_problem(peg_assembly, frames)
    assert any("frame 1" in p and "not rigid" in p for p in rep.problems), rep.problems
    assert rep.steps[0].frames_checked == 2
    # a reflection is orthonormal but not a rotation
    frames = _lift_frames(3)
    frames[2] = _T((0, 0, 0.4), R=np.diag([1.0, 1.0, -1.0]))
    rep = _one_frame_problem(peg_assembly, frames)
    assert any("frame 2" in p and "det" in p for p in rep.problems), rep.problems


def test_missing_part_in_frame(peg_assembly):
    step = _step("peg", _lift_frames(4), status="failure")
    step["frames"][2] = {}
    rep = check_plan(_plan(["block", "peg"], [step], status="failure"), peg_assembly, FAST)
    assert not rep.valid
    assert any("frame 2: no matrix for moving part 'peg'" in p for p in rep.problems), rep.problems


def test_frame0_not_identity(peg_assembly):
    frames = [_T((0, 0, 0.1 + 0.2 * i)) for i in range(3)]
    rep = _one_frame_problem(peg_assembly, frames)
    assert any("frame 0 is not the identity" in p for p in rep.problems), rep.problems


def test_unknown_part_and_double_removal(peg_assembly):
    rep = _one_frame_problem(peg_assembly, _lift_frames(2), part="bolt")
    assert any("unknown part id 'bolt'" in p for p in rep.problems), rep.problems
    plan = _plan(["block", "peg"], [_step("peg", _lift_frames(12)), _step("peg", _lift_frames(12))])
    rep = check_plan(plan, peg_assembly, FAST)
    assert not rep.valid
    assert any("'peg' is removed more than once" in p for p in rep.problems), rep.problems


# --- closed-form penetration -----------------------------------------------------------------


@pytest.fixture(scope="module")
def cubes():
    """A 2-cube on [-1, 1]^3 (fixed) and a unit cube centred at (2, 0, 0) (moving)."""
    return assembly_from_meshes("cubes", {"big": _box([-1, -1, -1], [1, 1, 1]), "unit": _box([1.5, -0.5, -0.5], [2.5, 0.5, 0.5])})


def _rz180_about(c) -> np.ndarray:
    """(3, 3) half turn about z, and the translation that makes it one about the point c."""
    R = np.diag([-1.0, -1.0, 1.0])
    return R, np.asarray(c, float) - R @ np.asarray(c, float)


def test_cube_penetration_depth(cubes):
    """Exact depths: a face moved d into the big cube penetrates by d, also after a half turn."""
    d1, d2 = 0.1, 0.25
    R, t = _rz180_about((2, 0, 0))  # the unit cube's centre: a half turn sweeps it within 0.71 of it
    frames = [
        _T(),
        _T(t, R=R),  # turned in place, 0.5 clear of the big cube throughout
        _T(t + np.array([-0.5 - d2, 0, 0]), R=R),  # then its face d2 deep into the big cube
        _T((0.3, 0, 0)),  # and back out, turned back, 0.8 clear
    ]
    plan = _plan(["big", "unit"], [_step("unit", frames, status="failure")], status="failure")
    rep = check_plan(plan, cubes)
    s = rep.steps[0]
    assert s.max_penetration == pytest.approx(d2, abs=1e-4)
    assert s.max_frame == 2 and s.max_part == "big"
    assert s.first_violation["frame"] == 1 and 0.0 < s.first_violation["s"] < 1.0
    plan = _plan(["big", "unit"], [_step("unit", [_T(), _T((-0.5 - d1, 0, 0))], status="failure")], status="failure")
    s = check_plan(plan, cubes).steps[0]
    assert s.max_penetration == pytest.approx(d1, abs=1e-4) and s.max_frame == 1
    assert s.first_violation["frame"] == 0  # reached on the way in
    assert rep.points_per_part["unit"] > len(cubes.parts[1].mesh.vertices)


def test_jump_through_a_wall_between_frames(cubes):
    """Both saved frames are clear of the big cube; the straight line between them runs through it."""
    plan = _plan(["big", "unit"], [_step("unit", [_T(), _T((-4.0, 0, 0)), _T((-4.0, 0, 3.0))])])
    rep = check_plan(plan, cubes)
    s = rep.steps[0]
    assert not rep.valid
    assert s.first_violation["frame"] == 0 and 0.0 < s.first_violation["s"] < 0.5
    assert any("between frames 0 and 1" in p for p in s.problems), s.problems
    # the same motion saved densely, so that it goes round the cube, is valid
    around = [_T(), _T((0, 0, 1.5)), _T((-4.0, 0, 1.5)), _T((-4.0, 0, 3.0))]
    assert check_plan(_plan(["big", "unit"], [_step("unit", around)]), cubes).valid


def test_plan_cannot_loosen_its_own_check(cubes):
    """A plan that states a large margin and scale is judged by the assembly and the config."""
    frames = [_T(), _T((-0.5 - 0.1, 0, 0))]
    plan = _plan(["big", "unit"], [_step("unit", frames, status="failure")], status="failure", units=100.0)
    plan["config"]["sim"]["collision_margin"] = 1.0
    rep = check_plan(plan, cubes)
    assert not rep.valid
    assert rep.units_per_sim_unit == pytest.approx(_units(cubes)) and rep.collision_margin == MARGIN
    assert any("collision_margin 1 is not used" in n for n in rep.notes), rep.notes
    assert any("states 100 input units" in n for n in rep.notes), rep.notes
    # the check's own configuration is what may change it
    assert check_plan(plan, cubes, sim=SimConfig(collision_margin=0.5)).valid


def test_units_scale_threshold(cubes):
    """The allowance is in simulation units: the same motion of an assembly scaled 10x is judged alike."""
    big = assembly_from_meshes("cubes10", {p.id: p.mesh.copy().apply_scale(10.0) for p in cubes.parts})
    for asm, scale in ((cubes, 1.0), (big, 10.0)):
        allowance = (MARGIN + TOL) * _units(asm)
        ok = [_T(), _T((scale * -0.5 - 0.9 * allowance, 0, 0))]
        bad = [_T(), _T((scale * -0.5 - 1.2 * allowance, 0, 0))]
        rep = check_plan(_plan(["big", "unit"], [_step("unit", ok, status="failure")], status="failure"), asm)
        assert rep.valid, rep.format()
        assert rep.steps[0].threshold["big"] == pytest.approx(allowance)
        assert not check_plan(_plan(["big", "unit"], [_step("unit", bad, status="failure")], status="failure"), asm).valid


# --- adaptive threshold ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def overlapping():
    """Two boxes overlapping by 0.02 along x (the small one's -x face is 0.02 inside the big one)."""
    big = _box([0, 0, 0], [1, 1, 1])
    small = _box([0.98, 0.2, 0.2], [1.98, 0.8, 0.8])
    return assembly_from_meshes("overlap", {"base": big, "slider": small})


def test_initial_overlap_not_deepened_is_valid(overlapping):
    # pull straight out along +x: every point of the overlap gets shallower
    frames = [_T((0.1 * i, 0, 0)) for i in range(6)]
    plan = _plan(["base", "slider"], [_step("slider", frames)])
    rep = check_plan(plan, overlapping)
    s = rep.steps[0]
    assert s.initial_penetration["base"] == pytest.approx(0.02, abs=1e-4)
    assert s.threshold["base"] == pytest.approx(0.02 + (MARGIN + TOL) * _units(overlapping), abs=1e-4)
    assert rep.valid, rep.format()
    assert s.separated
    # sliding along the face keeps the pair's depth, but the base's points that the slider's
    # overlapping layer moves onto sink from 0 to 0.02: not within their own limits
    slide = [_T((0, 0.05 * i, 0)) for i in range(4)] + [_T((0.1 * i, 0.15, 0)) for i in range(1, 6)]
    rep = check_plan(_plan(["base", "slider"], [_step("slider", slide)]), overlapping)
    assert not rep.valid and rep.steps[0].max_penetration == pytest.approx(0.02, abs=1e-3)
    assert rep.steps[0].first_violation["frame"] == 0


def test_initial_overlap_deepened_is_invalid(overlapping):
    frames = [_T(), _T((-0.02, 0, 0)), _T((-0.05, 0, 0))]
    plan = _plan(["base", "slider"], [_step("slider", frames, status="failure")], status="failure")
    rep = check_plan(plan, overlapping)
    s = rep.steps[0]
    assert not rep.valid
    assert s.max_penetration == pytest.approx(0.07, abs=1e-3)
    # deeper than 0.02 + the allowance an eighth of the way to frame 1
    allowance = (MARGIN + TOL) * _units(overlapping)
    assert s.first_violation["frame"] == 0 and s.first_violation["other"] == "base"
    assert s.first_violation["s"] == pytest.approx(allowance / 0.02, abs=0.15)


def test_overlap_at_rest_spreads_to_no_other_point():
    """A slider whose -x face overlaps the base by 0.02 only where it hangs over the base's edge:
    sliding it along y keeps the pair's deepest point at 0.02 (the paper's pair threshold holds),
    but points that started outside sink 0.02 deep, which the per-point limit refuses."""
    base = _box([0, 0, 0], [1, 1, 1])
    slider = _box([0.98, 0.9, 0.2], [1.98, 1.9, 0.8])  # overlaps base on y in [0.9, 1]
    asm = assembly_from_meshes("overhang", {"base": base, "slider": slider})
    plan = _plan(["base", "slider"], [_step("slider", [_T(), _T((0, -0.3, 0))], status="failure")], status="failure")
    rep = check_plan(plan, asm)
    s = rep.steps[0]
    assert s.initial_penetration["base"] == pytest.approx(0.02, abs=1e-3)
    assert s.max_penetration == pytest.approx(0.02, abs=1e-3)  # within the pair's threshold ...
    assert s.max_penetration < s.threshold["base"]
    assert not rep.valid and s.first_violation["frame"] == 0  # ... but not within each point's
    # sliding the other way, out over the edge, deepens nothing
    plan = _plan(["base", "slider"], [_step("slider", [_T(), _T((0, 0.3, 0))], status="failure")], status="failure")
    assert check_plan(plan, asm).valid


def test_successful_sequence_must_remove_all_but_the_base(cubes):
    base = _box([-1, -1, -1], [1, 1, 1])
    parts = {"base": base, "a": _box([1.5, -0.5, -0.5], [2.5, 0.5, 0.5]), "b": _box([-2.5, -0.5, -0.5], [-1.5, 0.5, 0.5])}
    asm = assembly_from_meshes("three", parts)
    away = [_T((0.0, 0.0, 3.0 * i)) for i in range(3)]
    plan = _plan(list(parts), [_step("a", away)])
    plan["sequence"] = {"planner": "prog-queue", "status": "success"}
    rep = check_plan(plan, asm)
    assert not rep.valid
    assert any("2 parts were never removed (b, base)" in p for p in rep.problems), rep.problems
    plan["disassembly"].append(_step("b", away))
    assert check_plan(plan, asm).valid


# --- assembly steps and loading ----------------------------------------------------------------


def test_assembly_steps(peg_assembly):
    frames = _lift_frames(12)
    plan = _plan(["block", "peg"], [_step("peg", frames)])
    plan["assembly_steps"] = [_step("block", [_T()]), _step("peg", frames[::-1])]
    rep = check_plan(plan, peg_assembly, FAST)
    assert rep.valid, rep.format()
    assert [s.kind for s in rep.steps] == ["disassembly", "assembly", "assembly"]
    # an assembly path that pushes the peg through the wall on its way in
    bad = [_T((0.2 * i, 0, 0)) for i in range(5, -1, -1)]
    plan["assembly_steps"] = [_step("block", [_T()]), _step("peg", bad)]
    rep = check_plan(plan, peg_assembly, FAST)
    assert not rep.valid
    assert rep.steps[2].max_part == "block" and rep.steps[2].max_frame == 0


def test_load_plan_assembly(tmp_path, cubes):
    with pytest.raises(InputError, match="does not exist"):
        load_plan_assembly({"assembly": {"name": "x", "source": str(tmp_path / "nope")}})
    with pytest.raises(InputError):
        load_plan_assembly({"assembly": {"name": "x"}})
    cubes.save(tmp_path / "cubes")
    asm = load_plan_assembly({"assembly": {"name": "x", "source": str(tmp_path / "cubes")}})
    assert asm.part_ids == ["big", "unit"]
    asm = load_plan_assembly({"assembly": {"name": "x", "source": "inline"}}, override=tmp_path / "cubes")
    assert asm.part_ids == ["big", "unit"]
    plan = _plan(["big", "unit"], [_step("unit", [_T(), _T((-0.5 - 0.1, 0, 0))], status="failure")], status="failure")
    rep = check_plan(copy.deepcopy(plan), asm)
    assert rep.steps[0].max_penetration == pytest.approx(0.1, abs=1e-4)
