"""Path planning (paper Alg. 1 and BK-RRT) on assemblies built in code, every plan re-checked by
the independent checker (exact mesh distances, no SDF)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asmwarp import fixtures
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, GridPrecision, PlanConfig, SimConfig
from asmwarp.disassembly import plan_part_removal, removal_plan
from asmwarp.io import SCHEMA_FILE
from asmwarp.simulation import Scene
from asmwarp.status import Status

from test_fixtures import rotation_angle

CHECK = CheckConfig()
"""Fewer surface samples than the default keep the exact checks quick; still every frame."""


def plan_and_check(asm, part, *, device, rotation=False, planner="bfs", seed=0, max_time=60.0, scene=None):
    scene = scene or Scene.build(asm, device=device)
    result = plan_part_removal(asm, part, rotation=rotation, planner=planner, rng=np.random.default_rng(seed),
                               device=device, scene=scene, max_time=max_time)
    plan = removal_plan(asm, [result], planner=planner, config=PlanConfig(sim=scene.sim), seed=seed, device=device,
                        time_s=result.time_s, scene=scene)
    return result, plan


def assert_valid(plan, asm):
    report = check_plan(plan, asm, CHECK)
    assert report.valid, report.format()
    return report


@pytest.fixture(scope="module")
def peg(device):
    asm = fixtures.peg_in_hole()
    return asm, Scene.build(asm, device=device)


def test_peg_comes_out_with_one_action_along_its_axis(peg, device):
    asm, scene = peg
    result, plan = plan_and_check(asm, "peg", device=device, scene=scene)
    assert result.status == Status.SUCCESS
    assert [a["label"] for a in result.actions] == ["+z"]
    frames = np.array([f["peg"] for f in result.frames])
    np.testing.assert_allclose(frames[0], np.eye(4))
    # a pure translation straight up, in the input's units
    np.testing.assert_allclose(frames[:, :3, :3], np.broadcast_to(np.eye(3), frames[:, :3, :3].shape), atol=1e-9)
    assert np.abs(frames[-1, :2, 3]).max() < 1e-3
    assert frames[-1, 2, 3] >= asm.meta["removal"]["travel"] - asm.meta["params"]["clearance"]
    assert_valid(plan, asm)


def test_plan_file_follows_the_schema(peg, device, tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    asm, scene = peg
    _, plan = plan_and_check(asm, "peg", device=device, scene=scene)
    from asmwarp.io import atomic_write_json
    from asmwarp.plan import read_plan

    path = atomic_write_json(tmp_path / "plan.json", plan)
    loaded = read_plan(path)
    jsonschema.validate(loaded, json.loads(SCHEMA_FILE.read_text()))
    assert loaded["config"]["search"]["force"] == 100.0
    assert loaded["config"]["sim"]["contact_stiffness"] == 1e6
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_l_channel_needs_two_actions(device):
    asm = fixtures.l_channel()
    result, plan = plan_and_check(asm, "slider", device=device)
    assert result.status == Status.SUCCESS
    assert [a["label"] for a in result.actions] == ["+x", "+z"]
    assert result.depth == 2
    assert_valid(plan, asm)


def test_tilted_washer_slides_off_under_an_axis_force(device):
    asm = fixtures.washer_on_shaft()
    result, plan = plan_and_check(asm, "washer", device=device)
    assert result.status == Status.SUCCESS
    assert result.depth == 1 and result.actions[0]["label"] in ("+z", "+x")
    assert_valid(plan, asm)


@pytest.mark.parametrize("maker,part", [(fixtures.peg_in_hole, "peg"), (fixtures.washer_on_shaft, "washer")])
def test_randomly_rotated_copies(maker, part, device):
    """No removal direction along an axis: axis-aligned forces still slide the part out."""
    asm = fixtures.rotated(maker(), np.random.default_rng(7))
    direction = np.asarray(asm.meta["removal"]["direction"])
    assert np.abs(direction).max() < 0.95
    result, plan = plan_and_check(asm, part, device=device)
    assert result.status == Status.SUCCESS
    moved = result.frames[-1][part][:3, 3]
    assert moved @ direction > 0.5 * np.linalg.norm(moved)  # it left along the true direction
    assert_valid(plan, asm)


@pytest.fixture(scope="module", params=GridPrecision.values())
def bolt(request, device):
    """The bolt and nut, with grids of each storage precision: a thread's clearance is the
    tightest the fixtures have, so half-precision grids are tried where they matter most."""
    asm = fixtures.bolt_and_nut(turns=1.0)
    return asm, Scene.build(asm, sim=SimConfig(grid_precision=request.param), device=device)


def test_threaded_nut_cannot_come_off_with_forces_only(bolt, device):
    asm, scene = bolt
    result, plan = plan_and_check(asm, "nut", device=device, scene=scene, max_time=60.0)
    assert result.status in (Status.EXHAUSTED, Status.TIMEOUT)
    assert set(result.blocking) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert all(parts == ["bolt"] for parts in result.blocking.values())
    plan_dict = plan["disassembly"][0]
    assert plan_dict["directions_tried"] and "depth_reached" in plan_dict
    assert check_plan(plan, asm, CHECK).steps[0].violations == 0  # the partial path is still valid


def test_threaded_nut_unscrews_with_torques(bolt, device):
    asm, scene = bolt
    result, plan = plan_and_check(asm, "nut", device=device, scene=scene, rotation=True, max_time=120.0)
    assert result.status == Status.SUCCESS
    assert any(a["kind"] == "torque" and a["axis"][2] != 0 for a in result.actions)
    # it turned about z while rising: a screw motion (sum the frame-to-frame turns, since the
    # final matrix alone is only known modulo a full turn)
    from scipy.spatial.transform import Rotation

    mats = np.array([f["nut"][:3, :3] for f in result.frames])
    turned = sum(Rotation.from_matrix(b @ a.T).as_rotvec()[2] for a, b in zip(mats[:-1], mats[1:]))
    rise = result.frames[-1]["nut"][2, 3]
    removal = asm.meta["removal"]
    assert rise > 0.5 * removal["travel"]
    # the helix: rise = pitch * turns, within the clearance's play
    np.testing.assert_allclose(rise, removal["pitch"] * removal["handedness"] * turned / (2 * np.pi), atol=0.25)
    assert_valid(plan, asm)


def test_bk_rrt_solves_the_peg(peg, device):
    asm, scene = peg
    result, plan = plan_and_check(asm, "peg", device=device, scene=scene, planner="bk-rrt", seed=3,
                                  max_time=120.0)
    assert result.status == Status.SUCCESS
    assert_valid(plan, asm)


def test_same_seed_gives_the_same_plan(peg, device):
    if device != "cpu":
        pytest.skip("bit-for-bit determinism is promised on the CPU only")
    asm, scene = peg
    a, _ = plan_and_check(asm, "peg", device=device, scene=scene, planner="bk-rrt", seed=5, max_time=120.0)
    b, _ = plan_and_check(asm, "peg", device=device, scene=scene, planner="bk-rrt", seed=5, max_time=120.0)
    assert a.status == b.status == Status.SUCCESS
    assert len(a.frames) == len(b.frames)
    for fa, fb in zip(a.frames, b.frames):
        np.testing.assert_array_equal(fa["peg"], fb["peg"])
    c, _ = plan_and_check(asm, "peg", device=device, scene=scene, seed=5)
    d, _ = plan_and_check(asm, "peg", device=device, scene=scene, seed=5)
    np.testing.assert_array_equal(c.frames[-1]["peg"], d.frames[-1]["peg"])


def test_progressive_depth_limits_the_search(device):
    """max_depth=1 (the sequence planner's first pass) cannot free the L-channel slider."""
    asm = fixtures.l_channel()
    scene = Scene.build(asm, device=device)
    r1 = plan_part_removal(asm, "slider", rng=np.random.default_rng(0), device=device, scene=scene, max_depth=1)
    assert r1.status == Status.EXHAUSTED
    assert r1.depth_reached == 1 and r1.nodes_expanded == 1
    r2 = plan_part_removal(asm, "slider", rng=np.random.default_rng(0), device=device, scene=scene, max_depth=2)
    assert r2.status == Status.SUCCESS


def test_part_already_free(device):
    import trimesh

    from asmwarp.assembly import assembly_from_meshes

    a = trimesh.creation.box((1.0, 1.0, 1.0))
    b = trimesh.creation.box((1.0, 1.0, 1.0))
    b.apply_translation((3.0, 0.0, 0.0))
    asm = assembly_from_meshes("apart", {"a": a, "b": b})
    result = plan_part_removal(asm, "a", rng=np.random.default_rng(0), device=device)
    assert result.status == Status.ALREADY_FREE
    assert result.success and result.depth == 0


def test_twist_lock_turns_into_its_stop_then_lifts_out(device):
    """The key's free turn would go round past the slot and end where it began; the stop holds it
    in line, so BFS finds the documented two actions: a torque about z, then +z."""
    asm = fixtures.twist_lock()
    result, plan = plan_and_check(asm, "key", device=device, rotation=True)
    assert result.status == Status.SUCCESS
    back = asm.meta["removal"]["angle"]  # the turn that lines the bit up [rad]
    assert [a["label"] for a in result.actions] == ["torque +z" if back > 0 else "torque -z", "+z"]
    assert result.depth == asm.meta["removal"]["min_actions"]
    turned = rotation_angle(result.frames[result.actions[0]["end_frame"]]["key"])
    # past the line-up by at most: the stop's gap (c at the tip), then a pivot about the stop that
    # carries the shaft across the slot's play, and c of contact compliance, all over the tip radius
    c, tip = asm.meta["params"]["clearance"], asm.meta["params"]["bit_length"] / 2
    assert 0.0 <= turned - abs(back) <= (fixtures.TWIST_LOCK_SLOT_PLAY + 2.0) * c / tip
    assert_valid(plan, asm)


def test_a_rejected_candidate_sends_the_search_on(device):
    """A candidate path that the strict check refuses is no success: BFS counts it, leaves that
    branch and reports the next path that passes. Here every path whose first push is the one
    BFS tries first is refused (a real acceptor: that rule, then the independent checker). The
    square peg sits in a through hole, so it also comes out the other way: the next path exists
    on every device (in the L-channel it hung on a sideways shift within the clearance, which
    on a GPU's rounding was no new state, and the search was exhausted there)."""
    from asmwarp.assembly import assembly_from_meshes
    from asmwarp.disassembly import StrictGate, removal_result
    from asmwarp.fixtures.solids import box_solid, to_trimesh
    from asmwarp.planners import run_planner
    from asmwarp.search import Budget

    gap = 0.05  # the through hole's clearance [unit]
    plate = box_solid((-3.0, -3.0, -1.0), (3.0, 3.0, 1.0)) - box_solid((-1.0 - gap, -1.0 - gap, -2.0),
                                                                       (1.0 + gap, 1.0 + gap, 2.0))
    peg = box_solid((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    asm = assembly_from_meshes("through_peg", {"plate": to_trimesh(plate), "slider": to_trimesh(peg)})
    scene = Scene.build(asm, device=device)
    gate = StrictGate(scene)
    problem = gate.problem((asm.index("slider"),), (), PlanConfig().search, rotation=False)
    first = plan_part_removal(asm, "slider", rng=np.random.default_rng(0), device=device, scene=scene)
    assert first.status == Status.SUCCESS and first.rejected_candidates == 0
    banned = first.actions[0]["label"]
    strict = problem.accept
    problem.accept = lambda segments, deadline=None: ((False, 0) if segments[0].action.label == banned
                                                      else strict(segments, deadline))
    path = run_planner("bfs", problem, np.random.default_rng(0), Budget(seconds=120.0))
    assert path.status == Status.SUCCESS and path.verified
    assert path.rejected >= 1 and path.segments[0].action.label != banned
    result = removal_result(scene, problem, path)
    assert result.rejected_candidates == path.rejected
    plan = removal_plan(asm, [result], planner="bfs", config=PlanConfig(), seed=0, device=device,
                        time_s=0.0, scene=scene)
    assert plan["disassembly"][0]["rejected_candidates"] == path.rejected
    assert_valid(plan, asm)
    assert gate.checks >= 1


def test_a_candidate_not_judged_within_the_budget_is_no_success(device):
    """The strict check of a candidate runs within the search's budget: a check still running at
    the deadline stops, its verdict is None, and the search ends TIMEOUT with nothing reported
    (here the deadline has passed before the check starts; the real gate gives the verdict). A
    verdict already cached needs no time, so the caches are cleared first."""
    import time

    from asmwarp.check import clear_caches
    from asmwarp.disassembly import StrictGate
    from asmwarp.planners import run_planner
    from asmwarp.search import Budget

    clear_caches()
    asm = fixtures.l_channel()
    scene = Scene.build(asm, device=device)
    gate = StrictGate(scene)
    problem = gate.problem((asm.index("slider"),), (), PlanConfig().search, rotation=False)
    strict = problem.accept
    problem.accept = lambda segments, deadline=None: strict(segments, time.perf_counter() - 1.0)
    for planner in ("bfs", "bk-rrt"):
        path = run_planner(planner, problem, np.random.default_rng(0), Budget(seconds=120.0))
        assert path.status == Status.TIMEOUT and not path.verified, planner
    assert gate.checks >= 2
    problem.accept = strict  # with the budget's own deadline the same search is judged and passes
    path = run_planner("bfs", problem, np.random.default_rng(0), Budget(seconds=120.0))
    assert path.status == Status.SUCCESS and path.verified


def test_a_plan_names_the_pairs_that_overlap_at_rest(device, capsys, tmp_path):
    """A bar drawn sunk 0.05 (input units) into a cube's top: the plan lists that pair and its
    depth (the SDF's, within a fraction of a cell), names it on the command line, lifts the bar
    without deepening the overlap, and the strict check accepts it. A peg in its hole, which only
    touches, lists none."""
    import trimesh

    from asmwarp.assembly import assembly_from_meshes
    from asmwarp.cli import EXIT_OK, main

    cube = trimesh.creation.box(bounds=[[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    bar = trimesh.creation.box(bounds=[[0.0, -0.5, 0.95], [3.0, 0.5, 1.5]])
    asm = assembly_from_meshes("sunk_bar", {"cube": cube, "bar": bar})
    asm.save(tmp_path / "sunk")
    out = tmp_path / "plan.json"
    argv = ["plan-path", str(tmp_path / "sunk"), "--part", "bar", "--device", device, "--out", str(out)]
    assert main(argv) == EXIT_OK
    plan = json.loads(out.read_text())
    [pair] = plan["overlaps_at_rest"]
    assert sorted(pair["parts"]) == ["bar", "cube"] and pair["depth"] == pytest.approx(0.05, abs=1e-3)
    assert "overlap at rest: bar and cube by 0.05 (input units)" in capsys.readouterr().out
    assert plan["disassembly"][0]["actions"][0]["label"] == "+z"
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(plan, json.loads(SCHEMA_FILE.read_text()))
    assert_valid(plan, asm)
    peg = fixtures.peg_in_hole()
    scene = Scene.build(peg, device=device)
    result = plan_part_removal(peg, "peg", rng=np.random.default_rng(0), device=device, scene=scene)
    plan = removal_plan(peg, [result], planner="bfs", config=PlanConfig(), seed=0, device=device, time_s=0.0, scene=scene)
    assert plan["overlaps_at_rest"] == []


def test_stall_measure_counts_a_deflected_push_as_moving():
    """Closed form: a planning step of a +z push that a channel turns into 0.3 unit along +x and
    0.2 rad about z makes no progress along its axis, and under stall_measure 'motion' the
    larger of 0.3 over a force's free flight and 0.2 over a torque's."""
    from scipy.spatial.transform import Rotation

    from asmwarp.actions import action_set
    from asmwarp.config import SearchConfig
    from asmwarp.search import RemovalProblem

    asm = fixtures.peg_in_hole()
    scene = Scene.build(asm, device="cpu")
    up = next(a for a in action_set(SearchConfig(), rotation=False) if a.label == "+z")
    start, rest = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    turned = Rotation.from_rotvec([0.0, 0.0, 0.2]).as_quat()
    for measure in ("axis", "motion"):
        problem = RemovalProblem(scene, (asm.index("peg"),), (), SearchConfig(stall_measure=measure), rotation=False)
        moved = problem.progress(up, start, rest, np.array([0.3, 0.0, 0.0]), turned)
        free = problem.free_factor
        expected = 0.0 if measure == "axis" else max(0.3 / (100.0 * free), 0.2 / (300.0 * free))
        assert moved == pytest.approx(expected, abs=1e-12), measure
    with pytest.raises(ValueError, match="stall_measure"):
        SearchConfig(stall_measure="sideways")


def test_frames_follow_a_curved_motion():
    """The saved states of a motion whose centre runs along a circle: the frames kept are the
    step ends plus enough of the saved states that the straight chords between frames stay
    within SearchConfig.frame_tolerance of every simulated state (closed form: the sagitta of a
    chord of angle a on a circle of radius R is R (1 - cos(a / 2)))."""
    from asmwarp.disassembly import frame_indices

    R, K, steps = 2.0, 10, 3
    angles = np.linspace(0.0, 0.6 * steps, steps * K + 1)
    P = [np.array([R * np.cos(a) - R, R * np.sin(a), 0.0]) for a in angles]
    Q = [np.array([0.0, 0.0, 0.0, 1.0])] * len(P)
    T = list(np.linspace(0.0, 0.1 * steps, len(P)))
    ends = [i % K == 0 for i in range(len(P))]
    tol = PlanConfig().search.frame_tolerance
    kept = frame_indices(P, Q, T, ends, radius=1.0, tolerance=tol)
    assert set(range(0, len(P), K)) <= set(kept)
    # every state within tol of the chord between the frames around it
    for a, b in zip(kept[:-1], kept[1:]):
        for j in range(a + 1, b):
            d = np.cross(P[b] - P[a], P[a] - P[j])
            assert np.linalg.norm(d) / np.linalg.norm(P[b] - P[a]) <= tol + 1e-12
    # a step-end chord (angle 0.6) sags R (1 - cos 0.3) = 0.089 > tol, a saved one (0.06) 9e-4 < tol
    assert R * (1 - np.cos(0.3)) > tol > R * (1 - np.cos(0.03))
    assert len(kept) == len(P)
    # a straight push that speeds up needs no saved state between its step ends
    P = [np.array([0.0, 0.0, 0.5 * (i / K) ** 2]) for i in range(len(P))]
    assert frame_indices(P, Q, T, ends, radius=1.0, tolerance=tol) == list(range(0, len(P), K))
