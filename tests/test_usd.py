"""USD export (issue 5) and input (issue 8): every sampled pose, path and range of an exported
stage is compared against the plan it came from, and a stage read back against the assembly.

The plans are made once per module on the CPU: the export reads plan files, never a device.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation, Slerp

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom  # noqa: E402

from asmwarp import fixtures  # noqa: E402
from asmwarp.assembly import InputError, load_assembly  # noqa: E402
from asmwarp.cli import EXIT_BAD_INPUT, EXIT_OK, main  # noqa: E402
from asmwarp.config import PlanConfig, SequenceConfig  # noqa: E402
from asmwarp.plan import PHASE_KEYS  # noqa: E402
from asmwarp.usd_export import PART_ID_ATTR, UsdExportConfig, export_usd  # noqa: E402

ATOL = 1e-5
"""Pose and vertex agreement [input units]: float32 points and double transforms."""
CONFIG = UsdExportConfig()
DEVICE = "cpu"
METERS_PER_UNIT = 0.001
"""A non-default stage unit (millimetres), to see it written."""


# ---------------------------------------------------------------------------------------------
# fixtures: one plan per assembly, exported once


@pytest.fixture(scope="module")
def peg():
    """peg_in_hole and its one-step removal plan (no assembly steps)."""
    from asmwarp.disassembly import plan_part_removal, removal_plan

    asm = fixtures.builtin("peg_in_hole")
    config = PlanConfig()
    result = plan_part_removal(asm, "peg", config=config, rng=np.random.default_rng(0), device=DEVICE)
    plan = removal_plan(asm, [result], planner="bfs", config=config, seed=0, device=DEVICE, time_s=result.time_s)
    assert plan["status"] == "success"
    return asm, json.loads(json.dumps(plan))


@pytest.fixture(scope="module")
def box():
    """box_with_lid and its sequence plan with assembly steps (lid, then the two pegs)."""
    from asmwarp.sequence import plan_sequence, sequence_plan
    from asmwarp.simulation import Scene

    asm = fixtures.builtin("box_with_lid")
    scene = Scene.build(asm, device=DEVICE)
    result = plan_sequence(asm, rng=np.random.default_rng(0), device=DEVICE, scene=scene,
                           seq=SequenceConfig(path_time=60.0, sequence_time=600.0))
    plan = sequence_plan(asm, result, config=PlanConfig(), seed=0, device=DEVICE, scene=scene, assemble=True)
    assert plan["status"] == "success" and len(plan["assembly_steps"]) == 3, result.reasons
    return asm, json.loads(json.dumps(plan))


@pytest.fixture(scope="module")
def box_usd(box, tmp_path_factory):
    """The box plan as one binary stage with both time ranges."""
    asm, plan = box
    path = tmp_path_factory.mktemp("usd") / "box.usdc"
    assert export_usd(plan, asm, path, meters_per_unit=METERS_PER_UNIT) == path
    return path


def _stage(path):
    stage = Usd.Stage.Open(str(path))
    assert stage, path
    return stage


def _meta(stage) -> dict:
    return stage.GetRootLayer().customLayerData["asmwarp"]


def _part_prims(stage) -> dict:
    """Part id (from the custom attribute) -> its Xform prim."""
    out = {}
    for prim in stage.GetPrimAtPath("/Assembly/Parts").GetChildren():
        out[prim.GetAttribute(PART_ID_ATTR).Get()] = prim
    return out


def _world(prim, time) -> np.ndarray:
    """(4, 4) local-to-world of ``prim`` at ``time``, column vectors (Gf is row vectors)."""
    return np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(time))).T


def _plan_steps(plan, meta):
    """(metadata entry, plan step) per step, in playback order."""
    return [(meta["steps"][k], plan[PHASE_KEYS[meta["steps"][k]["phase"]]][meta["steps"][k]["index"]])
            for k in meta["step_keys"]]


def plan_pose(plan, meta, pid, t) -> np.ndarray:
    """The reference: the pose the plan gives ``pid`` at integer time code ``t``. A part sits at
    the first frame of its first step in the phase, follows its steps' frames, and keeps its
    last pose; a part that does not move in the phase stays at the identity."""
    phase = next(p for p, r in meta["phases"].items() if r["start"] <= t <= r["end"])
    mine = [(info, step) for info, step in _plan_steps(plan, meta) if info["phase"] == phase and pid in info["parts"]]
    if not mine:
        return np.eye(4)
    pose = mine[0][1]["frames"][0][pid]
    for info, step in mine:
        if t < info["start"]:
            break
        pose = step["frames"][min(int(t - info["start"]), len(step["frames"]) - 1)][pid]
    return np.asarray(pose)


def _compliance_errors(path) -> list[str]:
    """Errors of USD's own checker: UsdValidation's validators (usd-core >= 25.05), else the
    older UsdUtils.ComplianceChecker (usd-core 24)."""
    try:
        from pxr import UsdValidation
    except ImportError:
        from pxr import UsdUtils

        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(str(path))
        return list(checker.GetErrors()) + list(checker.GetFailedChecks())
    context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in context.Validate(_stage(path))
            if e.GetType() in (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn)]


# ---------------------------------------------------------------------------------------------
# export


def test_stage_metadata_and_part_prims(box, box_usd):
    asm, plan = box
    stage = _stage(box_usd)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(METERS_PER_UNIT)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Assembly")
    assert stage.GetTimeCodesPerSecond() == pytest.approx(CONFIG.time_codes_per_second)
    meta = _meta(stage)
    assert stage.GetStartTimeCode() == meta["phases"]["disassembly"]["start"] == 0
    assert stage.GetEndTimeCode() == meta["phases"]["assembly"]["end"]
    prims = _part_prims(stage)
    assert sorted(prims) == asm.part_ids
    colors = set()
    for part in asm.parts:
        mesh = UsdGeom.Mesh(prims[part.id].GetChild("Mesh"))
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get()), part.mesh.vertices, atol=ATOL)
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), part.mesh.faces.ravel())
        assert set(mesh.GetFaceVertexCountsAttr().Get()) == {3}
        assert len(mesh.GetNormalsAttr().Get()) == 3 * len(part.mesh.faces)
        assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.faceVarying
        assert UsdGeom.Xformable(prims[part.id]).GetXformOpOrderAttr().Get() == [
            "xformOp:translate", "xformOp:translate:pivot", "xformOp:orient", "!invert!xformOp:translate:pivot"]
        colors.add(tuple(mesh.GetDisplayColorAttr().Get()[0]))
    assert len(colors) == len(asm.parts)


def test_step_ranges_in_the_layer_metadata(box, box_usd):
    _, plan = box
    meta = _meta(_stage(box_usd))
    assert meta["format"] == "asmwarp.usd/1" and meta["order"] == "both"
    assert list(meta["step_keys"]) == [f"{phase}_{k:03d}" for phase in ("disassembly", "assembly") for k in range(3)]
    previous = None
    for info, step in _plan_steps(plan, meta):
        assert list(info["parts"]) == step["parts"] and info["status"] == step["status"]
        assert list(info["actions"]) == [a["label"] for a in step["actions"]]
        assert info["end"] - info["start"] == len(step["frames"]) - 1
        if previous is None or previous["phase"] != info["phase"]:
            assert info["start"] == meta["phases"][info["phase"]]["start"]
        else:
            assert info["start"] == previous["end"] + CONFIG.step_gap
        previous = info
    phases = meta["phases"]
    assert phases["assembly"]["start"] == phases["disassembly"]["end"] + CONFIG.phase_gap
    assert phases["assembly"]["end"] == previous["end"]


def test_sampled_poses_are_the_plan_frames(box, box_usd):
    """At every integer time code of both ranges, every part (moving or waiting) sits where the
    plan puts it."""
    asm, plan = box
    stage = _stage(box_usd)
    meta, prims = _meta(stage), _part_prims(stage)
    for phase in meta["phases"].values():
        for t in range(int(phase["start"]), int(phase["end"]) + 1):
            for pid in asm.part_ids:
                np.testing.assert_allclose(_world(prims[pid], t), plan_pose(plan, meta, pid, t), atol=ATOL,
                                           err_msg=f"{pid} at time code {t}")


def test_between_samples_usd_interpolates_linearly(box, box_usd):
    """At a fractional time code the pose is the slerp of the rotations of the two frames around
    it, and the part's centre of mass is on the straight line between its two places (inside a
    step and across the gap between ranges): the motion ``asmwarp check`` judges."""
    asm, plan = box
    stage = _stage(box_usd)
    meta, prims = _meta(stage), _part_prims(stage)
    info = meta["steps"]["assembly_001"]
    (pid,) = info["parts"]
    frames = [np.asarray(f[pid]) for f in plan["assembly_steps"][1]["frames"]]
    angles = [Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude() for a, b in zip(frames, frames[1:])]
    i = int(np.argmax(angles))
    assert angles[i] > 0.01  # the RRT-Connect path turns the peg: a real slerp
    gap_start, gap_end = meta["phases"]["disassembly"]["end"], meta["phases"]["assembly"]["start"]
    # (time code a, time code b, pose at a, pose at b, fraction of the way from a to b)
    cases = [(info["start"] + i, info["start"] + i + 1, frames[i], frames[i + 1], 0.3),
             (gap_start, gap_end, plan_pose(plan, meta, pid, gap_start), plan_pose(plan, meta, pid, gap_end), 0.5)]
    part = asm.parts[asm.index(pid)]
    com = np.asarray(part.mesh.center_mass if part.mesh.is_volume else part.mesh.convex_hull.center_mass)
    for ta, tb, a, b, s in cases:
        t = ta + s * (tb - ta)
        expected = np.eye(4)
        expected[:3, :3] = Slerp([0, 1], Rotation.from_matrix([a[:3, :3], b[:3, :3]]))([s]).as_matrix()[0]
        centre = (1 - s) * (a[:3, :3] @ com + a[:3, 3]) + s * (b[:3, :3] @ com + b[:3, 3])
        expected[:3, 3] = centre - expected[:3, :3] @ com
        np.testing.assert_allclose(_world(prims[pid], t), expected, atol=ATOL, err_msg=f"time code {t}")


def test_large_turns_interpolate_the_short_way(peg, tmp_path):
    """A hand-made step turning the peg 170, then -170 degrees about z: halfway between those two
    frames the peg is at 180 degrees (20 degrees on), not back at 0 (the long way)."""
    asm, plan = peg
    turns = [0.0, 170.0, -170.0]
    frames = []
    for k, deg in enumerate(turns):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("z", deg, degrees=True).as_matrix()
        m[:3, 3] = [0.0, 0.0, 2.0 * k]
        frames.append({"peg": m.tolist()})
    step = {**plan["disassembly"][0], "frames": frames, "actions": []}
    path = export_usd({**plan, "disassembly": [step]}, asm, tmp_path / "turn.usda")
    stage = _stage(path)  # prims live as long as their stage
    prim = _part_prims(stage)["peg"]
    half = _world(prim, 1.5)
    np.testing.assert_allclose(half[:3, :3], Rotation.from_euler("z", 180.0, degrees=True).as_matrix(), atol=ATOL)
    np.testing.assert_allclose(half[:3, 3], [0.0, 0.0, 3.0], atol=ATOL)
    quarter = _world(prim, 0.25)  # 42.5 degrees: slerp, where a normalised lerp would differ
    np.testing.assert_allclose(quarter[:3, :3], Rotation.from_euler("z", 42.5, degrees=True).as_matrix(), atol=ATOL)


def test_paths_are_the_centroid_of_each_frame(box, box_usd):
    asm, plan = box
    stage = _stage(box_usd)
    meta = _meta(stage)
    for info, step in _plan_steps(plan, meta):
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(info["path"]))
        assert curves and curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
        expected = []
        for pid in step["parts"]:
            centroid = asm.parts[asm.index(pid)].mesh.centroid
            expected += [trimesh.transform_points([centroid], np.asarray(f[pid]))[0] for f in step["frames"]]
        assert list(curves.GetCurveVertexCountsAttr().Get()) == [len(step["frames"])] * len(step["parts"])
        np.testing.assert_allclose(np.asarray(curves.GetPointsAttr().Get()), expected, atol=ATOL)


def test_camera_frames_every_pose(box, box_usd):
    """Every corner of the box around all parts at all their plan poses is in view, and a camera
    zoomed in by half again would lose some: the framing is tight."""
    asm, plan = box
    stage = _stage(box_usd)
    poses = {pid: [np.eye(4)] for pid in asm.part_ids}
    for key in PHASE_KEYS.values():
        for step in plan.get(key, []):
            for frame in step["frames"]:
                for pid, m in frame.items():
                    poses[pid].append(np.asarray(m))
    world = np.concatenate([trimesh.transform_points(asm.parts[asm.index(pid)].mesh.vertices, m)
                            for pid, ms in poses.items() for m in ms])
    corners = trimesh.bounds.corners(np.array([world.min(axis=0), world.max(axis=0)]))
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/Assembly/Camera")).GetCamera(Usd.TimeCode.Default())
    assert all(camera.frustum.Intersects(Gf.Vec3d(*c)) for c in corners)
    looking = np.asarray(camera.frustum.ComputeViewDirection())
    np.testing.assert_allclose(looking, np.asarray(CONFIG.view_direction) / np.linalg.norm(CONFIG.view_direction),
                               atol=ATOL)
    camera.focalLength = 1.5 * camera.focalLength
    assert not all(camera.frustum.Intersects(Gf.Vec3d(*c)) for c in corners)


def test_usd_checker_finds_nothing(box_usd, peg, tmp_path):
    asm, plan = peg
    text = export_usd(plan, asm, tmp_path / "peg.usda", order="disassembly")
    assert text.read_text().startswith("#usda")
    for path in (box_usd, text):
        assert _compliance_errors(path) == [], path


def test_round_trip_through_usd_input(box, tmp_path):
    """The earliest time code of a disassembly is the assembled state: reading the stage back
    gives the same part ids and vertices."""
    asm, plan = box
    path = export_usd(plan, asm, tmp_path / "box.usda", order="disassembly")
    back = load_assembly(path)
    assert back.part_ids == asm.part_ids and back.source == path
    for mine, theirs in zip(back.parts, asm.parts):
        np.testing.assert_allclose(mine.mesh.vertices, theirs.mesh.vertices, atol=ATOL)
        np.testing.assert_array_equal(mine.mesh.faces, theirs.mesh.faces)


def test_ids_that_are_not_prim_names_survive(tmp_path):
    """Part ids "0" and "1" both map to the prim name "_": the second becomes "__2", and the
    ids come back from their asmwarp:partId attribute."""
    from asmwarp.assembly import assembly_from_meshes

    asm = assembly_from_meshes("digits", {"0": trimesh.creation.box(), "1": trimesh.creation.box(
        transform=trimesh.transformations.translation_matrix([2, 0, 0]))})
    lift = np.eye(4)
    lift[2, 3] = 3.0
    step = {"parts": ["1"], "status": "success", "frames": [{"1": np.eye(4).tolist()}, {"1": lift.tolist()}],
            "actions": [{"kind": "force", "axis": [0, 0, 1], "magnitude": 1.0, "label": "+z", "start_frame": 0,
                         "end_frame": 1}], "depth": 1, "nodes_expanded": 1, "sim_steps": 1, "max_penetration": 0.0}
    plan = {"schema": "asmwarp.plan/1", "assembly": {"name": "digits", "source": "inline"}, "parts": ["0", "1"],
            "status": "success", "planner": "hand", "config": {}, "seed": 0, "device": DEVICE, "time_s": 0.0,
            "disassembly": [step]}
    path = export_usd(plan, asm, tmp_path / "digits.usda")
    stage = _stage(path)
    assert sorted(p.GetName() for p in stage.GetPrimAtPath("/Assembly/Parts").GetChildren()) == ["_", "__2"]
    np.testing.assert_allclose(_world(_part_prims(stage)["1"], 1), lift, atol=ATOL)
    back = load_assembly(path)
    assert back.part_ids == ["0", "1"]
    for mine, theirs in zip(back.parts, asm.parts):
        np.testing.assert_allclose(mine.mesh.vertices, theirs.mesh.vertices, atol=ATOL)


def test_bad_plans_raise_and_write_nothing(peg, tmp_path):
    asm, plan = peg
    out = tmp_path / "out"
    out.mkdir()
    twisted = json.loads(json.dumps(plan))
    twisted["disassembly"][0]["frames"][1]["peg"][0][0] = 2.0  # a scale, not a rotation
    cases = [
        ({"schema": "something else"}, out / "a.usda", "not an asmwarp plan"),
        ({**plan, "parts": ["peg"]}, out / "a.usda", "missing from the plan: block"),
        (twisted, out / "a.usda", "not a rigid transform"),
        (plan, out / "a.usda", "no list 'assembly_steps'"),
        (plan, out / "a.obj", "not a USD file name"),
    ]
    for bad, path, reason in cases:
        order = "assembly" if "assembly_steps" in reason else "both"
        with pytest.raises(InputError, match=reason):
            export_usd(bad, asm, path, order=order)
    with pytest.raises(InputError, match="does not exist"):
        export_usd(tmp_path / "nothing.json", asm, out / "a.usda")
    # a failed rename (the destination is a folder) leaves no temporary file behind
    (out / "taken.usda").mkdir()
    with pytest.raises(OSError):
        export_usd(plan, asm, out / "taken.usda")
    assert [p.name for p in out.iterdir()] == ["taken.usda"]


# ---------------------------------------------------------------------------------------------
# input


def _quad_cube() -> tuple[np.ndarray, np.ndarray]:
    """A unit cube: (8, 3) points and (6, 4) quads, counter-clockwise seen from outside."""
    points = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64)
    quads = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])
    return points, quads


def test_usd_meshes_become_parts_in_world_pose(tmp_path):
    """Quads are triangulated, the Xform hierarchy is applied, a left-handed mesh is rewound, and
    two meshes of one name get distinct ids."""
    points, quads = _quad_cube()
    stage = Usd.Stage.CreateNew(str(tmp_path / "two.usda"))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    world.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
    world.AddRotateZOp().Set(90.0)
    poses = {}
    for name, offset, handed in (("a", (0, 0, 0), UsdGeom.Tokens.rightHanded),
                                 ("b", (5, 0, 0), UsdGeom.Tokens.leftHanded)):
        xform = UsdGeom.Xform.Define(stage, f"/World/{name}")
        xform.AddTranslateOp().Set(Gf.Vec3d(*offset))
        mesh = UsdGeom.Mesh.Define(stage, f"/World/{name}/Mesh")
        mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in points])
        mesh.CreateFaceVertexCountsAttr([4] * len(quads))
        # a left-handed mesh lists its corners clockwise seen from outside
        wound = quads[:, ::-1] if handed == UsdGeom.Tokens.leftHanded else quads
        mesh.CreateFaceVertexIndicesAttr([int(i) for i in wound.ravel()])
        mesh.CreateOrientationAttr(handed)
        pose = trimesh.transformations.translation_matrix([1, 2, 3]) @ trimesh.transformations.rotation_matrix(
            math.pi / 2, [0, 0, 1]) @ trimesh.transformations.translation_matrix(offset)
        poses[name] = pose
    stage.Save()
    asm = load_assembly(tmp_path / "two.usda")
    assert asm.part_ids == ["Mesh", "Mesh_2"]
    for part, name in zip(asm.parts, ("a", "b")):
        assert len(part.mesh.faces) == 12 and part.mesh.is_watertight
        assert part.mesh.volume == pytest.approx(1.0)  # positive: wound outward
        np.testing.assert_allclose(part.pose, poses[name], atol=1e-12)
        expected = trimesh.transform_points(points, poses[name])
        np.testing.assert_allclose(np.sort(part.mesh.vertices, axis=0), np.sort(expected, axis=0), atol=ATOL)


def test_bad_usd_raises(tmp_path):
    corrupt = tmp_path / "corrupt.usda"
    corrupt.write_text("#usda 1.0\ndef Xform \"A\" {\n")
    with pytest.raises(InputError, match="cannot be read as USD"):
        load_assembly(corrupt)
    empty = tmp_path / "empty.usda"
    UsdGeom.Xform.Define(stage := Usd.Stage.CreateNew(str(empty)), "/A")
    stage.Save()
    with pytest.raises(InputError, match=r"has 0 mesh\(es\)"):
        load_assembly(empty)
    from asmwarp.usd_import import load_usd_assembly

    with pytest.raises(InputError, match="has no prim"):
        load_usd_assembly(empty, root="/Nowhere")


# ---------------------------------------------------------------------------------------------
# command line


def test_cli_export_usd(peg, tmp_path, capsys):
    asm, plan = peg
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(plan))
    out = tmp_path / "plan.usdc"
    assert main(["export-usd", str(plan_file), "--out", str(out), "--order", "disassembly"]) == EXIT_OK
    stage = _stage(out)
    meta = _meta(stage)
    end = int(meta["steps"]["disassembly_000"]["end"])
    np.testing.assert_allclose(_world(_part_prims(stage)["peg"], end), plan["disassembly"][0]["frames"][-1]["peg"],
                               atol=ATOL)
    for argv in (["export-usd", str(tmp_path / "missing.json"), "--out", str(tmp_path / "x.usda")],
                 ["export-usd", str(plan_file), "--out", str(tmp_path / "x.txt")],
                 ["export-usd", str(plan_file), "--out", str(tmp_path / "x.usda"), "--order", "assembly"]):
        assert main(argv) == EXIT_BAD_INPUT
    assert "asmwarp: error:" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json", "plan.usdc"]


def test_cli_plan_path_writes_usd_too(tmp_path):
    out, usd = tmp_path / "plan.json", tmp_path / "plan.usda"
    argv = ["plan-path", "builtin:peg_in_hole", "--part", "peg", "--device", DEVICE, "--out", str(out)]
    assert main(argv + ["--usd", str(tmp_path / "plan.png")]) == EXIT_BAD_INPUT
    assert list(tmp_path.iterdir()) == []  # refused before planning: nothing written
    assert main(argv + ["--usd", str(usd)]) == EXIT_OK
    plan = json.loads(out.read_text())
    stage = _stage(usd)
    meta, prims = _meta(stage), _part_prims(stage)
    for t in range(int(meta["phases"]["disassembly"]["end"]) + 1):
        for pid in ("block", "peg"):
            np.testing.assert_allclose(_world(prims[pid], t), plan_pose(plan, meta, pid, t), atol=ATOL)
