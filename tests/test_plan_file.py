"""The typed plan (``asmwarp.plan``): a plan the planner wrote comes back from ``Plan`` as the
same JSON, its frames as the same matrices; a malformed file is refused once, with the file and
the reason named; a pose is judged rigid or not by its exact entries."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asmwarp import fixtures
from asmwarp.errors import InputError
from asmwarp.plan import RIGID_TOLERANCE, Plan, Step, parse_matrix
from asmwarp.sequence import plan_assembly
from asmwarp.status import Status


@pytest.fixture(scope="module")
def written():
    """A plan with removals and assembly steps (the lid and pegs of ``box_with_lid``), as its
    file's JSON text."""
    asm = fixtures.box_with_lid()
    plan = plan_assembly(asm, rng=np.random.default_rng(0), seed=0, device="cpu", assemble=True)
    assert plan["status"] == Status.SUCCESS and plan["assembly_steps"]
    return asm, json.dumps(plan)


def test_a_written_plan_comes_back_as_the_same_json(written, tmp_path):
    asm, text = written
    d = json.loads(text)
    plan = Plan.from_dict(d)
    assert json.dumps(plan.to_dict(), sort_keys=True) == json.dumps(d, sort_keys=True)
    again = Plan.read(plan.write(tmp_path / "plan.json"))
    assert json.dumps(again.to_dict(), sort_keys=True) == json.dumps(d, sort_keys=True)
    assert [f.name for f in tmp_path.iterdir()] == ["plan.json"]


def test_typed_fields_hold_the_files_values(written):
    asm, text = written
    d = json.loads(text)
    plan = Plan.from_dict(d)
    assert plan.status is Status.SUCCESS and plan.parts == asm.part_ids
    assert [s.parts for s in plan.disassembly] == [s["parts"] for s in d["disassembly"]]
    for step, raw in zip(plan.disassembly + plan.assembly_steps, d["disassembly"] + d["assembly_steps"], strict=True):
        assert isinstance(step.status, Status) and step.status == raw["status"]
        assert len(step.frames) == len(raw["frames"])
        for frame, raw_frame in zip(step.frames, raw["frames"], strict=True):
            for pid, matrix in frame.items():
                assert matrix.shape == (4, 4) and np.array_equal(matrix, np.asarray(raw_frame[pid]))
    assert plan.extra["sequence"]["order"] == d["sequence"]["order"]
    assert plan.load_assembly().part_ids == asm.part_ids  # builtin:box_with_lid


def test_malformed_plans_are_refused_naming_the_file_and_the_reason(written, tmp_path):
    _, text = written
    stretch = np.diag([1.0, 1.0, 1.0 + 10 * RIGID_TOLERANCE, 1.0]).tolist()
    cases = {
        "schema": (lambda d: d.update(schema="other"), "is not an asmwarp plan"),
        "status": (lambda d: d.update(status="done"), "has status 'done', not one of success"),
        "no parts": (lambda d: d["disassembly"][1].pop("parts"), "disassembly step 2 has no list of moving part ids"),
        "step status": (lambda d: d["assembly_steps"][0].update(status="ok"), "assembly step 1 has status 'ok'"),
        "missing pose": (lambda d: d["disassembly"][0]["frames"][1].clear(),
                         "disassembly step 1 frame 1 has no pose of moving part(s) lid"),
        "stretch": (lambda d: d["disassembly"][0]["frames"][2].update(lid=stretch),
                    "disassembly step 1 frame 2 part 'lid': the pose is not a rigid transform (not rigid: rotation"),
        "action": (lambda d: d["disassembly"][0]["actions"][0].update(end_frame=1.5),
                   "disassembly step 1 action 0 has no integer start_frame and end_frame"),
        "steps": (lambda d: d.update(disassembly={}), "has no list 'disassembly' of steps"),
    }
    for name, (corrupt, reason) in cases.items():
        d = json.loads(text)
        corrupt(d)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(d))
        with pytest.raises(InputError) as err:
            Plan.read(path)
        assert str(err.value).startswith(str(path)) and reason in str(err.value), (name, str(err.value))


def test_a_plan_without_assembly_steps_says_so():
    plan = Plan.from_dict({"schema": "asmwarp.plan/1", "assembly": {"name": "x", "source": "builtin:peg_in_hole"},
                           "parts": [], "status": "failure", "disassembly": []})
    assert plan.steps("disassembly") == [] and plan.assembly_steps is None
    with pytest.raises(InputError, match="has no list 'assembly_steps' of steps"):
        plan.steps("assembly")


def test_parse_matrix_judges_rigidity_by_the_tolerance():
    turn = np.eye(4)
    turn[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    turn[:3, 3] = (1.0, 2.0, 3.0)
    matrix, reason = parse_matrix(turn.tolist())
    assert reason == "" and np.array_equal(matrix, turn)
    within = np.eye(4)
    within[0, 0] += 0.4 * RIGID_TOLERANCE  # |R^T R - I| = 0.8 tolerance
    assert parse_matrix(within)[1] == ""
    beyond = np.eye(4)
    beyond[0, 0] += RIGID_TOLERANCE  # |R^T R - I| = 2 tolerances
    assert parse_matrix(beyond)[1].startswith("is not a rigid transform (not rigid: rotation is not orthonormal")
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    assert parse_matrix(mirror)[1] == "is not a rigid transform (not rigid: det R = -1, not +1, a reflection)"
    assert parse_matrix(np.eye(3))[1] == "has shape (3, 3), not 4x4"
    assert parse_matrix([[np.nan] * 4] * 4)[1] == "has NaN or infinite entries"
    assert parse_matrix("eye")[1] == "is not a 4x4 array of numbers"


def test_a_step_states_success_by_its_status():
    step = Step(parts=["a"], status=Status.ALREADY_FREE, frames=[], actions=[], depth=0, nodes_expanded=0,
                sim_steps=0, max_penetration=0.0)
    assert step.success and not Step(**{**step.__dict__, "status": Status.EXHAUSTED}).success
    assert step.to_dict() == {"parts": ["a"], "status": "already_free", "frames": [], "actions": [], "depth": 0,
                              "nodes_expanded": 0, "sim_steps": 0, "max_penetration": 0.0,
                              "penetration_threshold": {}}
    # the search's diagnosis is written for a step that did not succeed only
    seen = {"directions_tried": ["+z"], "depth_reached": 2, "blocking": {"+z": ["b"]}}
    assert "blocking" not in Step(**{**step.__dict__, **seen}).to_dict()
    failed = Step(**{**step.__dict__, **seen, "status": Status.EXHAUSTED}).to_dict()
    assert {k: failed[k] for k in seen} == seen
