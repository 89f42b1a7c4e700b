"""Stability under gravity (``asmwarp.stability``) and gravity-aware sequences
(``asmwarp.gravity_sequence``) against closed-form answers: free fall under backward Euler,
blocks that stand or tip by where their centre of mass lies, pegs that rest or fall, a tower
whose top must be held, a box's resting face, and a product whose beam must be held while its
counterweight is placed.
"""

from __future__ import annotations

import copy
import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from asmwarp import fixtures
from asmwarp.assembly import assembly_from_meshes
from asmwarp.check import check_plan
from asmwarp.config import GravityConfig, PlanConfig, SequenceConfig
from asmwarp.fixtures import box_solid, cylinder_solid, to_trimesh
from asmwarp.gravity_sequence import plan_gravity, stability_record
from asmwarp.simulation import Scene
from asmwarp.stability import GROUND, Stand, Stander, least_held, resting_poses, up_rotation

UP = np.eye(3)


def box(lo, hi) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=np.subtract(hi, lo))
    m.apply_translation(np.add(lo, hi) / 2.0)
    return m


def scene_of(device: str, **meshes) -> Scene:
    return Scene.build(assembly_from_meshes("stand", meshes), device=device)


@pytest.fixture(scope="module")
def tower(device):
    """Three 4 x 4 x 2 blocks stacked: a at the bottom, b, c on top."""
    return Stander(scene_of(device, a=box((0, 0, 0), (4, 4, 2)), b=box((0, 0, 2), (4, 4, 4)),
                            c=box((0, 0, 4), (4, 4, 6))))


@pytest.mark.parametrize("dt", [1.0e-3, 5.0e-4])
def test_free_fall_is_backward_euler(tower, dt):
    """A block held up by nothing falls g h^2 n (n + 1) / 2 in n steps of h from rest, and is
    judged disconnected (it touches nothing)."""
    config = GravityConfig(duration=0.1, contact_window=0.01, settle_time=0.0)  # displacement from rest
    stander = Stander(tower.scene, config, judge=True)
    n = int(round(config.duration / dt))
    standing = stander.settle([Stand((0, 2), (0,), UP)], dt=dt)[0]
    expected = config.gravity * dt * dt * n * (n + 1) / 2.0
    assert expected < stander.limit  # the run is not cut short
    assert standing.moved[2] == pytest.approx(expected, rel=1e-4)
    assert standing.disconnected == (2,) and standing.fallen == (2,)


def test_a_stack_stands_and_a_batch_is_each_stand_alone(tower):
    """The tower stands on the ground with nothing held, each block touching the ones beside it
    and sinking into the one below by the contact's dead zone (``Model.contact_allowance``; the
    ground has none) and no more: from the pose as drawn (no settling time) block k sinks k dead
    zones, and from where it settled it does not move. Stands simulated in one batch give what
    each gives alone, bit for bit."""
    stands = [Stand((0, 1, 2), (), UP), Stand((0, 2), (), UP), Stand((0, 1), (0,), UP)]
    batch = tower.settle(stands)
    whole = batch[0]
    assert whole.stable and max(whole.moved.values()) < 1e-4
    drawn = Stander(tower.scene, GravityConfig(settle_time=0.0)).settle(stands[:1])[0]
    sink = tower.model.contact_allowance
    assert drawn.stable and drawn.moved[0] < 2e-4
    for k in (1, 2):
        assert drawn.moved[k] == pytest.approx(k * sink, abs=2e-4)
    assert set(whole.touching[0]) == {1, GROUND} and set(whole.touching[1]) == {0, 2} and whole.touching[2] == (1,)
    for stand, together in zip(stands, batch):
        alone = tower.settle([stand])[0]
        assert alone.moved == together.moved and alone.fallen == together.fallen


def test_removing_the_middle_block_leaves_the_top_to_hold(tower):
    """Without b, c hangs in the air: it falls unless held, and holding a does not help."""
    hold = least_held(tower, [((0, 2), [UP])], limit=2)[0]
    assert hold.held == (2,) and hold.grippers == 1 and not hold.greedy
    none = least_held(tower, [((0, 2), [UP])], limit=0)[0]
    assert none.held is None and none.standing.fallen == (2,)


@pytest.mark.parametrize("overhang, stands", [(0.25, True), (0.75, False)])
def test_an_overhanging_block_stands_while_its_centre_is_over_the_support(device, overhang, stands):
    """A 4-long block on a 4-long support, shifted by a fraction of its length: at 25% its centre
    of mass is over the support and it stays; at 75% it is past the edge and it tips."""
    shift = 4.0 * overhang
    stander = Stander(scene_of(device, support=box((0, 0, 0), (4, 4, 2)), top=box((shift, 0, 2), (shift + 4, 4, 3))))
    standing = stander.settle([Stand((0, 1), (), UP)])[0]
    assert standing.stable is stands
    if not stands:
        assert stander.scene.part_ids.index("top") in standing.fallen


def _peg_and_block(device, through: bool) -> Stander:
    """A peg of radius 0.6 in a hole of the same radius along z: a blind hole whose floor it
    rests on, or a through hole in a block on two feet, the peg hanging in it."""
    hole = cylinder_solid(0.6, 1.0, 4.0)
    block = box_solid((-2, -2, 0), (2, 2, 3))
    if through:
        block = (box_solid((-2, -2, 1), (2, 2, 3)) + box_solid((-2, -2, 0), (-1, 2, 1))
                 + box_solid((1, -2, 0), (2, 2, 1)))
        hole = cylinder_solid(0.6, 0.5, 4.0)
    peg = cylinder_solid(0.6, 1.0 if not through else 1.5, 4.0)
    return Stander(scene_of(device, block=to_trimesh(block - hole), peg=to_trimesh(peg)), GravityConfig(friction=0.0))


@pytest.mark.parametrize("through", [False, True])
def test_a_peg_rests_in_a_blind_hole_and_falls_through_a_through_hole(device, through):
    """Gravity along the hole: the peg stands on a blind hole's floor with nothing held; in a
    frictionless through hole it falls, and only holding the peg keeps it."""
    stander = _peg_and_block(device, through)
    peg = stander.scene.part_ids.index("peg")
    hold = least_held(stander, [((0, 1), [UP])], limit=1)[0]
    if through:
        assert hold.held == (peg,)
        assert peg in stander.settle([Stand((0, 1), (), UP)])[0].fallen
    else:
        assert hold.held == () and hold.standing.max_displacement < stander.limit


def test_a_box_rests_on_its_largest_face(device):
    """A 1 x 2 x 3 box (a < b < c along x, y, z) rests on its 2 x 3 face: its x axis turns
    vertical and its centre lies a / 2 = 0.5 above the ground (the plan's ground pose, input
    units)."""
    stander = Stander(scene_of(device, brick=box((0, 0, 0), (1, 2, 3))))
    pose = resting_poses(stander.scene, (0,), 1)[0]
    assert abs(abs(pose[2, 0]) - 1.0) < 1e-9
    hold = least_held(stander, [((0,), [pose])], limit=0)[0]
    assert hold.held == () and hold.standing.stable
    ground = np.asarray(stability_record(stander.scene, hold, pose)["ground_pose"])
    centre = ground @ np.array([0.5, 1.0, 1.5, 1.0])
    assert centre[2] == pytest.approx(0.5, abs=1e-6)


def test_up_rotation_turns_each_axis_up():
    for up in ("+x", "-x", "+y", "-y", "+z", "-z"):
        axis = np.zeros(3)
        axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
        rot = up_rotation(up)
        assert np.allclose(rot @ axis, [0, 0, 1]) and np.allclose(rot @ rot.T, np.eye(3))


@pytest.fixture(scope="module")
def counterweight_plan(device):
    asm = fixtures.counterweight()
    scene = Scene.build(asm, device=device)
    plan = plan_gravity(asm, scene=scene, config=PlanConfig(), seq=SequenceConfig(path_time=60, sequence_time=300),
                        gravity=GravityConfig(), rotation=False, rng=np.random.default_rng(0), seed=0,
                        base_part="slab")
    return asm, plan


def test_the_beam_is_held_while_its_counterweight_is_placed(counterweight_plan):
    """The counterweight must come off before the beam; without it the beam tips about the slab's
    edge. So the plan places the beam with nothing held, then holds it while the weight goes on
    (2 grippers), and the finished product stands alone; the independent check agrees."""
    asm, plan = counterweight_plan
    assert plan["status"] == "success" and plan["check"]["valid"], plan.get("check")
    steps = {tuple(s["parts"]): s["stability"] for s in plan["assembly_steps"]}
    assert [s["parts"] for s in plan["assembly_steps"]] == [["beam"], ["weight"]]
    assert steps[("beam",)]["held"] == [] and steps[("weight",)]["held"] == asm.meta["gravity"]["held"]["weight"]
    assert plan["max_grippers"] == 2 and steps[("weight",)]["grippers"] == 2
    assert plan["gravity"]["final"]["held"] == [] and plan["gravity"]["final"]["stable"]


def test_the_check_rejects_a_step_that_falls(counterweight_plan):
    """The same plan claiming that nothing need be held: the check simulates the stand again and
    finds the beam falling; and a plan that needs more grippers than the checker allows."""
    asm, plan = counterweight_plan
    bad = copy.deepcopy(plan)
    for step in bad["disassembly"] + bad["assembly_steps"]:
        step["stability"]["held"] = []
    bad["max_grippers"] = 1
    report = check_plan(bad, asm)
    assert not report.valid
    assert any("weight" in p and "does not stand" in p and "beam" in p for p in report.problems)
    tight = check_plan(plan, asm, gravity=dataclasses.replace(GravityConfig(), max_grippers=1))
    assert any("needs 2 grippers" in p for p in tight.problems)


def test_cli_plans_with_gravity_and_refuses_bad_options(tmp_path):
    out = tmp_path / "plan.json"
    run = subprocess.run([sys.executable, "-m", "asmwarp.cli", "plan", "builtin:counterweight", "--gravity",
                          "--base-part", "slab", "--device", "cpu", "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "placing weight: hold beam" in run.stdout and out.exists()
    bad = subprocess.run([sys.executable, "-m", "asmwarp.cli", "plan", "builtin:counterweight", "--gravity",
                          "--base-part", "nope", "--device", "cpu", "--out", str(tmp_path / "x.json")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "nope" in bad.stderr and not (tmp_path / "x.json").exists()
    lone = subprocess.run([sys.executable, "-m", "asmwarp.cli", "plan", "builtin:counterweight", "--max-grippers",
                           "2", "--device", "cpu", "--out", str(tmp_path / "y.json")], capture_output=True, text=True)
    assert lone.returncode == 2 and "--gravity" in lone.stderr


def test_the_sheet_and_the_usd_mark_the_held_part(counterweight_plan, tmp_path):
    """The instruction sheet says to hold the beam while the weight goes on, paints it the hold
    colour, and says which way is up; the USD marks it held over that step's time range only and
    lays the ground plane under the slab (z = -1.5 in the centred input frame)."""
    import colorsys

    from asmwarp.instructions import InstructionsConfig, instruction_sheet, render_steps

    asm, plan = counterweight_plan
    sheet = instruction_sheet(plan, asm)
    steps = {tuple(s.parts): s for s in sheet.steps}
    assert steps[("weight",)].held == ["beam"] and "Hold beam" in steps[("weight",)].hold_note
    assert steps[("beam",)].held == [] and steps[("beam",)].hold_note == ""
    assert "+Z axis up and slab clamped" in sheet.standing
    picture = np.asarray(render_steps(plan, asm, sheet)[1], np.float64).reshape(-1, 3) / 255.0
    hue = colorsys.rgb_to_hsv(*InstructionsConfig().held_color)[0]
    hsv = np.array([colorsys.rgb_to_hsv(*p) for p in picture[::7]])
    assert np.mean((np.abs(hsv[:, 0] - hue) < 0.02) & (hsv[:, 1] > 0.5)) > 0.02
    usd = pytest.importorskip("pxr.Usd")
    from asmwarp.usd_export import export_usd

    stage = usd.Stage.Open(str(export_usd(plan, asm, tmp_path / "plan.usda")))
    held = stage.GetPrimAtPath("/Assembly/Parts/beam").GetAttribute("asmwarp:held")
    data = stage.GetRootLayer().customLayerData["asmwarp"]["steps"]
    weight_in = next(v for v in data.values() if v["phase"] == "assembly" and list(v["parts"]) == ["weight"])
    beam_in = next(v for v in data.values() if v["phase"] == "assembly" and list(v["parts"]) == ["beam"])
    assert held.Get(weight_in["start"]) and held.Get(weight_in["end"]) and not held.Get(beam_in["end"])
    points = np.asarray(stage.GetPrimAtPath("/Assembly/Ground").GetAttribute("points").Get())
    assert np.allclose(points[:, 2], -1.5, atol=1e-5)


def test_a_gravity_plan_follows_the_schema(counterweight_plan):
    jsonschema = pytest.importorskip("jsonschema")
    import json
    from importlib import resources

    schema = json.loads(resources.files("asmwarp").joinpath("schemas/plan.schema.json").read_text())
    jsonschema.validate(counterweight_plan[1], schema)
