"""The geometric baselines (paper App. C): the batched pose-collision kernel against exact
penetration depths, and every planner's removal paths re-checked by the independent checker."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp import fixtures
from asmwarp.assembly import assembly_from_meshes
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, PlanConfig, SearchConfig
from asmwarp.disassembly import StrictGate, plan_part_removal, removal_plan, removal_result
from asmwarp.geometric import Collider
from asmwarp.planners import run_planner
from asmwarp.search import Budget, RemovalProblem
from asmwarp.simulation import Scene
from asmwarp.status import Status

CHECK = CheckConfig()
"""Fewer surface samples than the default keep the exact checks quick; still every frame."""
GEOMETRIC = ["rrt", "rrt-connect", "birrt", "trrt", "matevec-trrt"]
OWN = ["trrt", "matevec-trrt"]
"""The planners implemented here (not OMPL's), deterministic per seed."""
SDF_TOLERANCE = CheckConfig().tolerance
"""The SDF's trilinear error near edges, which the checker allows too [unit]."""


def plan(asm, part, scene, planner, *, device, seed=0, max_time=60.0, config=PlanConfig()):
    result = plan_part_removal(asm, part, planner=planner, config=config, rng=np.random.default_rng(seed),
                               device=device, scene=scene, max_time=max_time)
    plan_dict = removal_plan(asm, [result], planner=planner, config=config, seed=seed, device=device,
                             time_s=result.time_s, scene=scene)
    return result, plan_dict


@pytest.fixture(scope="module")
def boxes(device):
    """A 4-cube at the origin and a 2-cube 2 units beside it along +x (input units)."""
    big = trimesh.creation.box((4.0, 4.0, 4.0))
    small = trimesh.creation.box((2.0, 2.0, 2.0))
    small.apply_translation((5.0, 0.0, 0.0))
    asm = assembly_from_meshes("boxes", {"big": big, "small": small})
    scene = Scene.build(asm, device=device)
    return asm, scene, RemovalProblem(scene, (asm.index("small"),), (), SearchConfig(), rotation=True)


@pytest.fixture(scope="module")
def peg(device):
    asm = fixtures.peg_in_hole()
    return asm, Scene.build(asm, device=device)


@pytest.fixture(scope="module")
def channel(device):
    asm = fixtures.l_channel()
    return asm, Scene.build(asm, device=device)


def test_pose_penetration_is_the_overlap_of_two_boxes(boxes):
    """Sliding the small box into the big one by d along -x: the deepest point is the middle of
    its leading face, d inside the big box's face (and the big face as deep inside the small)."""
    asm, scene, problem = boxes
    gap = 2.0 * scene.scale  # between the faces [unit]
    depth = np.array([-0.2, 0.0, 0.004, 0.0055, 0.06])
    pos = np.zeros((len(depth), 3))
    pos[:, 0] = -(gap + depth)
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (len(depth), 1))
    collider = Collider(problem)
    pen = collider.penetration(pos, rot)
    big, small = asm.index("big"), asm.index("small")
    np.testing.assert_allclose(pen[:, big], np.maximum(depth, 0.0), atol=1e-4)
    assert np.all(pen[:, small] == 0.0)  # the moving part is not a fixed part
    # valid up to half the margin (SearchConfig.geometric_margin_fraction) beyond no initial
    # overlap, with no contact skin (the pose test's depths are the SDF's): 0.004 is, 0.0055 is
    # not; in order
    limit = SearchConfig().geometric_margin_fraction * scene.sim.collision_margin
    assert depth[2] < limit < depth[3]
    assert collider.valid_prefix(pos, rot) == 3
    assert collider.valid_prefix(pos[::-1], rot[::-1]) == 0


def test_pose_penetration_of_a_turned_box_matches_exact_distances(boxes):
    """Turned and shifted into the big box: both directions against trimesh's exact signed
    distances of the same contact points."""
    asm, scene, problem = boxes
    big, small = asm.index("big"), asm.index("small")
    rng = np.random.default_rng(3)
    rots = Rotation.random(4, random_state=rng)
    gap = 2.0 * scene.scale
    pos = np.column_stack([-(gap + rng.uniform(0.0, 0.4, 4)), rng.uniform(-0.5, 0.5, 4), rng.uniform(-0.5, 0.5, 4)])
    pen = Collider(problem).penetration(pos, rots.as_quat())[:, big]
    b_big, b_small = scene.bodies[big], scene.bodies[small]
    mesh_big = trimesh.Trimesh(b_big.vertices, b_big.faces, process=False)
    mesh_small = trimesh.Trimesh(b_small.vertices, b_small.faces, process=False)
    com = problem.com
    expected = []
    for p, r in zip(pos, rots):
        moved = com + p + r.apply(b_small.points - com)  # the small box's points, placed
        back = com + r.inv().apply(b_big.points - com - p)  # the big box's points, in the small's frame
        near = np.linalg.norm(back - b_small.vertices.mean(axis=0), axis=1) < np.linalg.norm(mesh_small.extents)
        depth = max(trimesh.proximity.signed_distance(mesh_big, moved).max(),
                    trimesh.proximity.signed_distance(mesh_small, back[near]).max(initial=0.0))
        expected.append(max(depth, 0.0))  # trimesh: positive inside
    assert max(expected) > 0.1  # the poses do overlap
    np.testing.assert_allclose(pen, expected, atol=SDF_TOLERANCE)


@pytest.fixture(scope="module")
def wide_peg(device):
    """The peg with five times the clearance in a third as deep a hole. For OMPL's planners the
    default peg (0.05 clearance, 3 deep) is a narrow passage that their uniform samples cross
    within the 60 s budget or not depending on OMPL's per-process seed (so on which tests ran
    before); our own planners leave along the mating vector or the box exit at once."""
    asm = fixtures.peg_in_hole(clearance=0.25, depth=1.0)
    return asm, Scene.build(asm, device=device)


@pytest.mark.parametrize("planner", GEOMETRIC)
def test_planner_takes_the_peg_out(request, planner, device):
    """Every baseline's path is re-checked by the independent checker; OMPL's get the wide peg."""
    asm, scene = request.getfixturevalue("peg" if planner in OWN else "wide_peg")
    result, plan_dict = plan(asm, "peg", scene, planner, device=device)
    assert result.status == Status.SUCCESS, result.status
    assert result.actions and all(a["kind"] == "path" for a in result.actions)
    assert result.actions[-1]["end_frame"] == len(result.frames) - 1
    assert 0.0 <= result.max_penetration <= max(result.penetration_threshold.values())
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


def test_matevec_pulls_the_peg_straight_up(peg, device):
    jsonschema = pytest.importorskip("jsonschema")
    from asmwarp.io import SCHEMA_FILE

    asm, scene = peg
    result, plan_dict = plan(asm, "peg", scene, "matevec-trrt", device=device)
    assert result.status == Status.SUCCESS
    assert result.depth == 1 and result.directions_tried[-1].startswith("mating")
    np.testing.assert_allclose(result.actions[0]["axis"], [0.0, 0.0, 1.0], atol=1e-9)
    frames = np.array([f["peg"] for f in result.frames])
    np.testing.assert_allclose(frames[:, :3, :3], np.broadcast_to(np.eye(3), frames[:, :3, :3].shape), atol=1e-9)
    np.testing.assert_allclose(frames[:, :2, 3], 0.0, atol=1e-9)
    assert np.all(np.diff(frames[:, 2, 3]) > 0.0)
    jsonschema.validate(json.loads(json.dumps(plan_dict)), json.loads(SCHEMA_FILE.read_text()))


def test_matevec_falls_back_to_trrt_in_the_l_channel(channel, device):
    """No straight line frees the slider (fixtures.l_channel): the T-RRT fallback does. T-RRT
    stalls on about one seed in four here (the node at the channel's far end draws most samples,
    and its extensions hit the wall), so off the CPU, where seed 0's tree is not reproduced bit
    for bit, the first of a few seeds that succeeds is checked."""
    asm, scene = channel
    for seed in [0] if device == "cpu" else range(4):
        result, plan_dict = plan(asm, "slider", scene, "matevec-trrt", device=device, seed=seed, max_time=30.0)
        if result.status == Status.SUCCESS:
            break
    assert result.status == Status.SUCCESS
    *vectors, fallback = result.directions_tried
    assert fallback == "trrt" and len(vectors) >= 6 and all(v.startswith("mating") for v in vectors)
    assert result.depth > 1
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


@pytest.mark.parametrize("planner", OWN)
def test_own_planners_lift_the_peg_in_se3(peg, planner, device):
    """With rotation the first straight line (a mating vector, or T-RRT's first goal extension)
    still lifts the peg out, unturned."""
    asm, scene = peg
    result = plan_part_removal(asm, "peg", rotation=True, planner=planner, rng=np.random.default_rng(0),
                               device=device, scene=scene, max_time=60.0)
    assert result.status == Status.SUCCESS and result.depth == 1
    frames = np.array([f["peg"] for f in result.frames])
    np.testing.assert_allclose(frames[:, :3, :3], np.broadcast_to(np.eye(3), frames[:, :3, :3].shape), atol=1e-9)


@pytest.mark.parametrize("planner", ["rrt", "rrt-connect"])
def test_ompl_planners_search_se3(peg, planner, device):
    """A short SE(3) search of the peg: whatever branch it ends on is valid frame by frame."""
    asm, scene = peg
    config = PlanConfig(search=SearchConfig(max_expansions=300))
    result = plan_part_removal(asm, "peg", rotation=True, planner=planner, config=config,
                               rng=np.random.default_rng(0), device=device, scene=scene)
    assert result.status in (Status.SUCCESS, Status.TIMEOUT)
    assert result.nodes_expanded >= 300
    plan_dict = removal_plan(asm, [result], planner=planner, config=config, seed=0, device=device,
                             time_s=result.time_s, scene=scene)
    assert check_plan(plan_dict, asm, CHECK).steps[0].violations == 0


@pytest.mark.parametrize("planner", [*OWN, "birrt"])
def test_a_rejected_candidate_gives_way_to_another(request, planner, device):
    """The strict gate turns the first candidate down, as it does a path that grazes a part
    between the collider's samples: MV+T-RRT goes on to its next line, BiRRT to its path before
    shortcuts, and every planner runs again within its budget. What is reported passed the real
    gate and the independent checker, and counts the one rejection."""
    asm, scene = request.getfixturevalue("peg" if planner in OWN else "wide_peg")
    gate = StrictGate(scene)
    problem = gate.problem((asm.index("peg"),), (), SearchConfig(), rotation=False)
    judge, calls = problem.accept, []

    def accept(segments, deadline=None):
        calls.append(len(segments))
        return (False, 0) if len(calls) == 1 else judge(segments, deadline)

    problem.accept = accept
    path = run_planner(planner, problem, np.random.default_rng(0), Budget(seconds=60.0))
    assert path.status == Status.SUCCESS and path.verified
    assert path.rejected == 1 and len(calls) >= 2
    result = removal_result(scene, problem, path)
    plan_dict = removal_plan(asm, [result], planner=planner, config=PlanConfig(), seed=0, device=device,
                             time_s=result.time_s, scene=scene)
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


@pytest.mark.parametrize("planner", OWN)
def test_same_seed_gives_the_same_path(channel, planner, device):
    if device != "cpu":
        pytest.skip("bit-for-bit determinism is promised on the CPU only")
    asm, scene = channel
    a, _ = plan(asm, "slider", scene, planner, device=device, seed=1)
    b, _ = plan(asm, "slider", scene, planner, device=device, seed=1)
    assert a.status == b.status == Status.SUCCESS
    assert len(a.frames) == len(b.frames)
    for fa, fb in zip(a.frames, b.frames):
        np.testing.assert_array_equal(fa["slider"], fb["slider"])


@pytest.mark.parametrize("budget", ["time", "expansions"])
@pytest.mark.parametrize("planner", GEOMETRIC)
def test_tiny_budget_times_out(channel, planner, budget, device):
    """A millisecond, or two tree extensions (OMPL stops through its termination condition)."""
    asm, scene = channel
    if budget == "time":
        result, plan_dict = plan(asm, "slider", scene, planner, device=device, max_time=1e-3)
    else:
        config = PlanConfig(search=SearchConfig(max_expansions=2))
        result, plan_dict = plan(asm, "slider", scene, planner, device=device, config=config)
        # RRT-Connect's connect step extends until it is blocked before OMPL asks the budget again
        assert result.nodes_expanded >= 2 if planner in ("rrt-connect", "birrt") else result.nodes_expanded == 2
    assert result.status == Status.TIMEOUT
    assert plan_dict["status"] == "timeout"
    assert check_plan(plan_dict, asm, CHECK).steps[0].violations == 0  # a partial path is still valid
