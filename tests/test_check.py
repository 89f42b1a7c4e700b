"""Tests of the independent plan checker (asmwarp.check) on assemblies built in code."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import trimesh

from asmwarp.assembly import InputError, assembly_from_meshes
from asmwarp.check import check_plan, load_plan_assembly
from asmwarp.config import CheckConfig

MARGIN = 0.01
TOL = CheckConfig().tolerance
FAST = CheckConfig(surface_samples=1500)
"""Fewer samples keep the peg tests quick; the cube tests use the defaults."""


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
    assert rep.max_penetration < 1e-6
    assert s.threshold["block"] == pytest.approx(MARGIN + TOL, abs=1e-6)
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
    assert s.first_violation["frame"] == 1 and s.first_violation["other"] == "block"
    assert s.first_violation["penetration"] == pytest.approx(0.15, abs=0.02)
    assert s.max_frame == 5 and s.max_part == "block"
    assert any("frame 1" in p and "'block'" in p and "penetrates" in p for p in s.problems), s.problems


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


def test_cube_penetration_depth(cubes):
    d1, d2 = 0.1, 0.25
    rz180 = np.diag([-1.0, -1.0, 1.0])
    frames = [
        _T(),
        _T((-0.5 - d1, 0, 0)),  # unit cube on [1 - d1, 2 - d1] x ...: face d1 deep into big
        _T((0.5 + d2, 0, 0), R=rz180),  # rotated to [-2.5, -1.5], then moved in by d2 from -x
        _T((-0.5 + 0.3, 0, 0)),  # 0.3 clear of the big cube
    ]
    plan = _plan(["big", "unit"], [_step("unit", frames, status="failure")], status="failure")
    rep = check_plan(plan, cubes)
    s = rep.steps[0]
    assert s.max_penetration == pytest.approx(d2, abs=1e-4)
    assert s.max_frame == 2 and s.max_part == "big"
    assert s.first_violation["frame"] == 1
    assert s.first_violation["penetration"] == pytest.approx(d1, abs=1e-4)
    assert s.violations == 2
    assert rep.points_per_part["unit"] > CheckConfig().surface_samples


def test_units_scale_threshold(cubes):
    """The allowance scales with units_per_sim_unit: 0.1 deep is fine at 10 input units per sim unit."""
    frames = [_T(), _T((-0.5 - 0.1, 0, 0))]
    plan = _plan(["big", "unit"], [_step("unit", frames, status="failure")], status="failure", units=10.0)
    rep = check_plan(plan, cubes)
    assert rep.valid, rep.format()
    assert rep.steps[0].threshold["big"] == pytest.approx(10 * (MARGIN + TOL))


# --- adaptive threshold ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def overlapping():
    """Two boxes overlapping by 0.02 along x (the small one's -x face is 0.02 inside the big one)."""
    big = _box([0, 0, 0], [1, 1, 1])
    small = _box([0.98, 0.2, 0.2], [1.98, 0.8, 0.8])
    return assembly_from_meshes("overlap", {"base": big, "slider": small})


def test_initial_overlap_not_deepened_is_valid(overlapping):
    # slide along the face (same depth), then pull out along +x
    frames = [_T((0, 0.05 * i, 0)) for i in range(4)] + [_T((0.1 * i, 0.15, 0)) for i in range(1, 6)]
    plan = _plan(["base", "slider"], [_step("slider", frames)])
    rep = check_plan(plan, overlapping)
    s = rep.steps[0]
    assert s.initial_penetration["base"] == pytest.approx(0.02, abs=1e-4)
    assert s.threshold["base"] == pytest.approx(0.02 + MARGIN + TOL, abs=1e-4)
    assert rep.valid, rep.format()
    assert s.separated


def test_initial_overlap_deepened_is_invalid(overlapping):
    frames = [_T(), _T((-0.02, 0, 0)), _T((-0.05, 0, 0))]  # 0.04 is within 0.02 + 0.0225
    plan = _plan(["base", "slider"], [_step("slider", frames, status="failure")], status="failure")
    rep = check_plan(plan, overlapping)
    s = rep.steps[0]
    assert not rep.valid
    assert s.max_penetration == pytest.approx(0.07, abs=1e-3)
    assert s.first_violation["frame"] == 2 and s.first_violation["other"] == "base"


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
