"""Sequence planning (paper Alg. 2, §6.4) on multi-part assemblies built in code; every plan is
re-checked by the independent checker and its order checked against the fixture's ground truth."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh

from asmwarp import fixtures
from asmwarp.assembly import assembly_from_meshes, load_assembly
from asmwarp.bfs import PlannerBfs
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, PlanConfig, SequenceConfig
from asmwarp.search import Budget, RemovalProblem
from asmwarp.sequence import blocking_cycles, plan_assembly, plan_sequence, sequence_plan
from asmwarp.simulation import Scene
from asmwarp.status import Status

CHECK = CheckConfig()
SEQ = SequenceConfig(path_time=60.0, sequence_time=600.0)


@pytest.fixture(scope="module")
def scenes(device):
    names = ("box_with_lid", "pinned_plate", "stack")
    return {n: (a := fixtures.builtin(n), Scene.build(a, device=device)) for n in names}


def respects_truth(order: list[str], truth: dict) -> bool:
    """Every part comes after the parts the fixture says must go first."""
    pos = {p: k for k, p in enumerate(order)}
    return all(pos[b] < pos[p] for p, before in truth["precedence"].items() if p in pos for b in before)


def plan(asm, scene, device, **kw):
    result = plan_sequence(asm, rng=np.random.default_rng(kw.pop("seed", 0)), device=device, scene=scene,
                           seq=kw.pop("seq", SEQ), **kw)
    return result, sequence_plan(asm, result, config=PlanConfig(), seed=0, device=device, scene=scene)


@pytest.fixture(scope="module")
def planned(scenes, device):
    """prog-queue's plan of each fixture, made once."""
    return {name: plan(asm, scene, device) for name, (asm, scene) in scenes.items()}


@pytest.mark.parametrize("name", ["box_with_lid", "pinned_plate", "stack"])
def test_prog_queue_finds_a_valid_order(scenes, planned, name):
    asm, _ = scenes[name]
    truth = asm.meta["sequence"]
    result, plan_dict = planned[name]
    assert result.status == "success", result.reasons
    assert result.remaining == [truth["base"]]
    assert sorted(result.order) == sorted(p for p in asm.part_ids if p != truth["base"])
    assert respects_truth(result.order, truth), result.order
    # the precedence graph found from contacts names true blockers only
    for part, before in result.precedence.items():
        assert set(before) <= set(truth["precedence"][part]), (part, before)
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()
    assert plan_dict["sequence"]["order"] == result.order


def test_lid_first_then_pegs(planned):
    result, _ = planned["box_with_lid"]
    assert result.order[0] == "lid"
    assert all(result.precedence[p] == ["lid"] for p in result.order[1:])


def test_plate_only_after_the_cap_and_the_pins(planned):
    result, _ = planned["pinned_plate"]
    order = result.order
    assert order.index("plate") > max(order.index("cap"), order.index("pin0"), order.index("pin1"))
    assert "cap" in result.blocked_by["plate"]


@pytest.mark.parametrize("planner", ["queue", "random"])
def test_baselines_find_valid_orders(scenes, device, planner):
    asm, scene = scenes["box_with_lid"]
    result, plan_dict = plan(asm, scene, device, seq_planner=planner, seed=3)
    assert result.status == "success"
    assert respects_truth(result.order, asm.meta["sequence"])
    assert check_plan(plan_dict, asm, CHECK).valid


def test_same_seed_gives_the_same_sequence(scenes, device):
    asm, scene = scenes["box_with_lid"]
    a, _ = plan(asm, scene, device, seq_planner="random", seed=11)
    b, _ = plan(asm, scene, device, seq_planner="random", seed=11)
    assert a.order == b.order
    if device == "cpu":
        for sa, sb in zip(a.steps, b.steps):
            np.testing.assert_array_equal(sa.frames[-1][sa.parts[0]], sb.frames[-1][sb.parts[0]])


def test_a_beam_lattice_comes_apart_layer_by_layer(device):
    """Cross-halved beams (``fixtures.beam_lattice``), three layers of one: each beam only after
    the one above it, and the plan passes the check. The probes are spent only where a removal
    touched: the first probes all three and takes the top; the middle one, which the top pushed
    back on, is probed again and comes out; the bottom one, held by the middle one and the plate
    alone, waits until the middle one is gone (not re-probed after the top's removal): 3 + 1 + 1
    path searches in 3 probes."""
    asm = fixtures.beam_lattice(layers=3, beams=1)
    scene = Scene.build(asm, device=device)
    result, plan_dict = plan(asm, scene, device)
    assert result.status == "success" and result.order == ["L2_b0", "L1_b0", "L0_b0"]
    assert respects_truth(result.order, asm.meta["sequence"])
    assert result.probes == 3 and result.attempts == 5
    assert check_plan(plan_dict, asm, CHECK).valid


def test_a_shuffled_queue_takes_parts_in_the_generators_order(device):
    """``queue_order='shuffled'`` (the official code's queue): the parts enter the queue in the
    order the plan's generator draws from the smallest-first one. On a peg board every peg comes
    out in the first batched probe, in queue order, and the plate after them, so the removal
    order is that draw; the same seed gives it again, and the plan passes the check."""
    asm = fixtures.peg_board(pegs=3, cols=3)
    scene = Scene.build(asm, device=device)
    base = asm.meta["sequence"]["base"]
    by_volume = sorted((abs(float(b.mass)), b.id) for b in scene.bodies)
    queue = [pid for _, pid in by_volume if pid != base]
    seed = 3
    drawn = [queue[k] for k in np.random.default_rng(seed).permutation(len(queue))]
    expected = [p for p in drawn if p != "plate"] + ["plate"]
    seq = SequenceConfig(path_time=60.0, sequence_time=600.0, queue_order="shuffled")
    result, plan_dict = plan(asm, scene, device, seq=seq, seed=seed)
    assert result.status == "success" and result.order == expected
    assert expected != [p for p in queue if p != "plate"] + ["plate"]  # the draw is not the volume order
    assert plan_dict["sequence"]["queue_order"] == "shuffled"
    assert check_plan(plan_dict, asm, CHECK).valid
    again, _ = plan(asm, scene, device, seq=seq, seed=seed)
    assert again.order == expected
    volume, _ = plan(asm, scene, device, seed=seed)
    assert volume.order == [p for p in queue if p != "plate"] + ["plate"]


@pytest.mark.parametrize("name", ["pinned_plate", "stack", "box_with_lid"])
def test_batched_probe_matches_the_part_by_part_loop(scenes, name):
    """All parts' depth-1 pushes in one batch of worlds find the same removable set as one
    search per part."""
    asm, scene = scenes[name]
    cfg = PlanConfig().search
    base = asm.meta["sequence"]["base"]
    parts = [i for i, p in enumerate(asm.part_ids) if p != base]
    problems = [RemovalProblem(scene, (i,), (), cfg, rotation=False) for i in parts]
    batched = PlannerBfs().run_many(problems, Budget(seconds=60), max_depth=1)
    single = [PlannerBfs().run(p, np.random.default_rng(0), Budget(seconds=60), max_depth=1) for p in problems]
    out_batched = {asm.part_ids[i] for i, r in zip(parts, batched) if r.status == Status.SUCCESS}
    out_single = {asm.part_ids[i] for i, r in zip(parts, single) if r.status == Status.SUCCESS}
    assert out_batched == out_single
    truth = asm.meta["sequence"]["precedence"]
    assert out_batched == {p for p in asm.part_ids if p != base and not truth[p]}
    for a, b in zip(batched, single):
        assert a.blocking == b.blocking


def test_unbatched_prog_queue_gives_the_same_order(scenes, planned, device):
    asm, scene = scenes["stack"]
    a, _ = planned["stack"]
    b, _ = plan(asm, scene, device, seq=SequenceConfig(path_time=60.0, batched_probe=False))
    assert a.order == b.order


def keyed_pair_in_a_tube(clearance: float = 0.05):
    """A 4-part assembly whose keyed pair (a, b) can only leave its tube together: the key stops
    either half moving alone, the tube stops them coming apart. A cap closes one end."""

    def box(ext, centre):
        b = trimesh.creation.box(ext)
        b.apply_translation(centre)
        return b

    def fine(m):
        v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, 0.5)
        return trimesh.Trimesh(v, f)

    c = clearance
    union = lambda parts: trimesh.boolean.union(parts, engine="manifold")  # noqa: E731
    minus = lambda a, b: trimesh.boolean.difference([a, b], engine="manifold")  # noqa: E731
    tube = minus(box((6.0, 3.0 + 2 * c, 3.0 + 2 * c), (0, 0, 0)), box((7.0, 2.0 + 2 * c, 2.0 + 2 * c), (0, 0, 0)))
    a = union([box((4.0, 2.0, 1.0 - c / 2), (0, 0, -0.5 - c / 4)), box((0.8, 0.8, 0.5), (0, 0, 0.25 - c / 2))])
    b = minus(box((4.0, 2.0, 1.0 - c / 2), (0, 0, 0.5 + c / 4)), box((0.8 + 2 * c, 0.8 + 2 * c, 0.5 + c), (0, 0, 0.25)))
    cap = box((0.5, 3.0, 3.0), (-3.0 - 0.25 - c, 0, 0))
    return assembly_from_meshes("keyed_tube", {"tube": fine(tube), "a": fine(a), "b": fine(b), "cap": fine(cap)})


@pytest.fixture(scope="module")
def keyed(device):
    asm = keyed_pair_in_a_tube()
    return asm, Scene.build(asm, device=device)


def test_sub_assembly_is_removed_as_one_group_move(keyed, device):
    asm, scene = keyed
    result, plan_dict = plan(asm, scene, device, seq=SequenceConfig(path_time=30.0))
    assert result.status == "success", result.reasons
    groups = [sorted(s.parts) for s in result.steps]
    assert ["a", "b"] in groups
    assert result.remaining == ["tube"]
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


def test_a_stopped_plan_keeps_its_removals_and_says_why(keyed, device):
    asm, scene = keyed
    result, plan_dict = plan(asm, scene, device, seq=SequenceConfig(path_time=30.0, max_group=1))
    assert result.status == "failure"
    assert result.order == ["cap"]
    assert sorted(result.remaining) == ["a", "b", "tube"]
    assert set(result.reasons) == {"a", "b"}
    assert "b" in result.blocked_by["a"] and "a" in result.blocked_by["b"]
    assert result.cycles == [["a", "b"]]  # the pair holds itself: named as a blocking cycle
    assert plan_dict["sequence"]["blocking_cycles"] == [["a", "b"]]
    assert plan_dict["status"] == "failure" and plan_dict["sequence"]["remaining"] == result.remaining
    assert check_plan(plan_dict, asm, CHECK).steps[0].valid


def test_a_frame_comes_apart_as_the_group_its_blocking_graph_closes(device):
    """Two legs and two rails joined by mortise and tenon, standing in a wall: no part, pair or
    triple moves (past the enumeration's three parts), but the four are closed under blocking
    along -y and come out together there, valid under the strict check."""
    asm = fixtures.mortise_frame()
    truth = asm.meta["group_removal"]
    result, plan_dict = plan(asm, Scene.build(asm, device=device), device)
    assert result.status == "success", result.reasons
    assert [sorted(s.parts) for s in result.steps] == [truth["parts"]]
    assert result.steps[0].actions[0]["label"] == "-y" and result.remaining == ["wall"]
    assert SEQ.max_group < len(truth["parts"])
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


def test_parts_named_rigid_move_as_one_body(tmp_path, capsys):
    """A servo drawn as two boxes that overlap by half a box (refused as they are) on a base:
    with --rigid 'servo_*' the two are one body, lifted off together, and the plan says so and
    passes the strict check."""
    from asmwarp.cli import EXIT_BAD_INPUT, EXIT_OK, main

    base = trimesh.creation.box(bounds=[[-4.0, -4.0, -2.0], [4.0, 4.0, 0.0]])
    body = trimesh.creation.box(bounds=[[-2.0, -2.0, 0.05], [2.0, 2.0, 2.0]])
    plug = trimesh.creation.box(bounds=[[1.0, -1.0, 0.5], [3.0, 1.0, 1.5]])  # half inside the body
    folder = tmp_path / "servo"
    assembly_from_meshes("servo", {"base": base, "servo_body": body, "servo_plug": plug}).save(folder)
    out = tmp_path / "plan.json"
    argv = ["plan", str(folder), "--device", "cpu", "--no-assembly", "--quiet", "--out", str(out)]
    assert main(argv) == EXIT_BAD_INPUT
    overlap = re.search(r"'servo_body' and 'servo_plug' overlap by ([0-9.]+)%", capsys.readouterr().err)
    assert float(overlap.group(1)) == pytest.approx(50.0, abs=2.0)  # sampled: half the plug's volume
    assert main(argv + ["--rigid", "servo_*"]) == EXIT_OK
    plan = json.loads(out.read_text())
    assert [s["parts"] for s in plan["disassembly"]] == [["servo_body", "servo_plug"]]
    assert plan["sequence"]["rigid_groups"] == [{"name": "servo_*", "parts": ["servo_body", "servo_plug"],
                                                 "why": "named by --rigid 'servo_*'"}]
    assert "rigid: servo_* = servo_body+servo_plug, moved as one body" in capsys.readouterr().out
    report = check_plan(plan, load_assembly(folder), CHECK)
    assert report.valid, report.format()
    assert main(argv + ["--rigid", "motor_*"]) == EXIT_BAD_INPUT
    assert "--rigid 'motor_*' matches no two or more part ids" in capsys.readouterr().err


def test_blocking_cycles_are_the_strongly_connected_components():
    blocked_by = {"a": ["b"], "b": ["c"], "c": ["a", "base"], "d": ["a"], "e": ["f", "gone"], "f": ["e"]}
    parts = ["a", "b", "c", "d", "e", "f", "base"]
    assert blocking_cycles(blocked_by, parts) == [["a", "b", "c"], ["e", "f"]]
    assert blocking_cycles(blocked_by, ["a", "b", "d"]) == []  # c gone: no cycle is left
    assert blocking_cycles({}, parts) == []


def test_assembly_by_disassembly_connects_start_poses(scenes, planned, device):
    """Alg. 3: each part travels from its start pose (a grid beside the box) along an RRT-Connect
    path, then its reversed removal, into the assembled pose; the checker validates every frame
    against the parts already placed."""
    from asmwarp.reverse import default_start_poses

    asm, scene = scenes["box_with_lid"]
    result, _ = planned["box_with_lid"]
    plan_dict = sequence_plan(asm, result, config=PlanConfig(), seed=0, device=device, scene=scene, assemble=True)
    steps = plan_dict["assembly_steps"]
    assert [s["parts"] for s in steps] == [[p] for p in reversed(result.order)]  # pegs, then the lid
    starts = default_start_poses(asm, result.order)
    lo, hi = asm.bounds()
    for s in steps:
        (pid,) = s["parts"]
        assert s["status"] == "success"
        np.testing.assert_allclose(s["frames"][0][pid], starts[pid], atol=1e-9)
        np.testing.assert_allclose(s["frames"][-1][pid], np.eye(4), atol=1e-9)
        start_box = trimesh.transform_points(asm.parts[asm.index(pid)].mesh.bounds, starts[pid])
        assert start_box[0][0] > hi[0] or start_box[1][0] < lo[0] or start_box[0][1] > hi[1] or start_box[1][1] < lo[1]
        assert start_box[0][2] == pytest.approx(lo[2])  # on the base's floor level
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()
    assert sum(1 for st in report.steps if st.kind == "assembly") == len(steps)
    jsonschema = pytest.importorskip("jsonschema")
    import json

    from asmwarp.io import SCHEMA_FILE

    jsonschema.validate(json.loads(json.dumps(plan_dict)), json.loads(SCHEMA_FILE.read_text()))


def test_assembly_steps_far_from_the_origin():
    """A part far from its frame's origin: the connection planner bounds the moving body's centre,
    not its frame's translation (a real STEP product in millimetres once failed this way)."""
    peg = fixtures.peg_in_hole()
    offset = np.array([100.0, -60.0, 40.0])
    far = assembly_from_meshes("far_peg", {p.id: p.mesh.copy().apply_translation(offset) for p in peg.parts})
    plan = plan_assembly(far, rng=np.random.default_rng(0), seed=0, device="cpu")
    assert plan["status"] == "success"
    (step,) = plan["assembly_steps"]
    assert step["status"] == "success" and step["actions"][0]["kind"] == "path"
    np.testing.assert_allclose(step["frames"][-1]["peg"], np.eye(4), atol=1e-9)
    assert check_plan(plan, far).valid


def test_connection_frames_are_checked_states():
    """Alg. 3's connection paths through a slot in a wall, from a start that no straight line joins
    to the goal: every frame is collision-free by an independent test (trimesh's collision manager
    on the meshes), and no vertex of the body moves more than ``frame_step`` between frames,
    measured on the vertices themselves. Frames interpolated between the states OMPL checked grazed
    the wall in 2 of 10 such paths (and a real bookcase's part once), and, framed by translation
    alone, vertices of a turning body moved 1.5 ``frame_step``."""
    from asmwarp.obstacles import Obstacles
    from asmwarp.reverse import ConnectConfig, connect

    half_w, slot_w, slot_h, thick = 2.0, 0.8, 0.2, 1.0  # wall half width; slot width, height; wall thickness
    wall = [trimesh.creation.box(bounds=b) for b in (
        [[-half_w, 0.0, -half_w], [-slot_w / 2, thick, half_w]], [[slot_w / 2, 0.0, -half_w], [half_w, thick, half_w]],
        [[-slot_w / 2, 0.0, slot_h / 2], [slot_w / 2, thick, half_w]], [[-slot_w / 2, 0.0, -half_w], [slot_w / 2, thick, -slot_h / 2]])]
    plate = trimesh.creation.box(extents=[0.7, 0.4, 0.15])  # passes the slot only flat
    world = Obstacles()
    for m in wall:
        world.place(m, np.eye(4))
    start, goal = np.eye(4), np.eye(4)
    start[:3, 3] = [1.2, -1.5, 1.0]
    goal[:3, 3] = [-1.2, 2.0, -1.0]
    radius = float(np.max(np.linalg.norm(plate.vertices, axis=1)))
    bounds = np.array([[-8.0] * 3, [8.0] * 3])  # a wide sampling box: OMPL's default check spacing is coarse
    step = 0.1
    manager = trimesh.collision.CollisionManager()
    for k, m in enumerate(wall):
        manager.add_object(f"wall{k}", m)
    for _ in range(10):
        path = connect(world.geometry(plate), radius, start, goal, world, bounds, config=ConnectConfig(), seed=0, frame_step=step)
        assert path is not None
        np.testing.assert_allclose(path[0], start, atol=1e-12)
        np.testing.assert_allclose(path[-1], goal, atol=1e-12)
        assert not any(manager.in_collision_single(plate, transform=pose) for pose in path)
        moved = [np.max(np.linalg.norm(trimesh.transform_points(plate.vertices, b) - trimesh.transform_points(plate.vertices, a), axis=1))
                 for a, b in zip(path[:-1], path[1:])]
        assert max(moved) <= step * (1.0 + 1e-9)
        assert any(0.0 < pose[1, 3] < thick for pose in path)  # it went through the slot


@pytest.fixture(scope="module")
def pinned_cover(device):
    asm = fixtures.pinned_cover()
    return asm, Scene.build(asm, device=device)


SHORT = SequenceConfig(path_time=20.0, sequence_time=120.0)


@pytest.fixture(scope="module")
def pinned_cover_sequence(pinned_cover, device):
    asm, scene = pinned_cover
    return plan_sequence(asm, rng=np.random.default_rng(0), device=device, scene=scene, seq=SHORT)


def test_batched_probe_retries_the_parts_after_a_removal(pinned_cover, pinned_cover_sequence, device):
    """Issue 30: the pins come out in the same batch as the cover's depth-1 pushes, and before
    the cover (they are smaller, so earlier in the part order). The cover's pushes, made with the
    pins in, all stalled at once; that result is stale once a pin is out, and the cover must be
    probed again, not set aside as "blocked in every direction" (which ended the sequence)."""
    asm, scene = pinned_cover
    ids = scene.part_ids
    pins = ["pin0", "pin1"]
    # the precondition: with every part in, the pins come out at depth 1 and the cover is blocked
    # by them in every direction (no push leaves the assembled state's neighbourhood)
    movers = [ids.index(p) for p in pins + ["cover"]]
    problems = [RemovalProblem(scene, (i,), (), PlanConfig().search, rotation=False) for i in movers]
    first = PlannerBfs().run_many(problems, Budget(seconds=60), max_depth=1)
    assert [r.status for r in first] == [Status.SUCCESS, Status.SUCCESS, Status.EXHAUSTED]
    assert first[2].depth_reached == 0
    assert {ids[b] for parts in first[2].blocking.values() for b in parts} == {"base", *pins}

    batched = pinned_cover_sequence
    single, _ = plan(asm, scene, device, seq=SequenceConfig(path_time=20.0, sequence_time=120.0, batched_probe=False))
    assert single.status == "success", single.reasons
    assert batched.status == "success", batched.reasons
    assert batched.order == single.order
    assert sorted(batched.order[:2]) == pins and batched.order[2] == "cover"
    assert batched.remaining == ["base"] and batched.reasons == {}
    # the first batch's contacts are kept: the cover's precedence is the fixture's truth
    assert batched.precedence == asm.meta["sequence"]["precedence"]
    assert batched.probes == 2  # the pins in the first batch, the cover in the second
    plan_dict = sequence_plan(asm, batched, config=PlanConfig(), seed=0, device=device, scene=scene)
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()


def _overlapping_pairs(meshes: dict[str, trimesh.Trimesh], poses: dict[str, np.ndarray]) -> set[frozenset]:
    """Pairs of meshes at the given poses that touch, by trimesh's collision manager (python-fcl)."""
    manager = trimesh.collision.CollisionManager()
    for name, mesh in meshes.items():
        manager.add_object(name, mesh, transform=poses[name])
    hit, names = manager.in_collision_internal(return_names=True)
    return {frozenset(pair) for pair in names} if hit else set()


@pytest.mark.parametrize("name", ["pinned_cover", "bolted_flange"])
def test_default_start_poses_touch_nothing(name):
    """Every default start pose rests on the base's floor level, clear of every assembled part and
    of every other start pose (a 13-part flange: bolts, washers and nuts of three sizes)."""
    from asmwarp.reverse import default_start_poses

    asm = getattr(fixtures, name)()
    base = asm.meta["sequence"]["base"]
    moved = [p for p in asm.part_ids if p != base]
    starts = default_start_poses(asm, moved)
    assert sorted(starts) == sorted(moved)
    meshes = {p.id: p.mesh for p in asm.parts}
    placed = {f"start:{p}": meshes[p] for p in moved} | meshes
    poses = {f"start:{p}": starts[p] for p in moved} | {p: np.eye(4) for p in asm.part_ids}
    assert {pair for pair in _overlapping_pairs(placed, poses) if any(n.startswith("start:") for n in pair)} == set()
    floor = meshes[base].bounds[0][2]
    for p in moved:
        np.testing.assert_allclose(starts[p][:3, :3], np.eye(3))  # assembled orientation
        assert meshes[p].bounds[0][2] + starts[p][2, 3] == pytest.approx(floor)


def test_pinned_cover_is_assembled_from_its_start_poses(pinned_cover, pinned_cover_sequence, device):
    """Issue 30: the cover lies on the block, so once the pins are out it is free where it lies,
    touching the block; that pose cannot be the connection's goal under the exact collision test
    (the plan ended 'failure', "no collision-free path from the start pose of cover"). The
    connection now ends a small straight move above it, and one approach frame joins the two:
    every assembly step is planned and the checker passes every frame."""
    asm, scene = pinned_cover
    result = pinned_cover_sequence
    plan_dict = sequence_plan(asm, result, config=PlanConfig(), seed=0, device=device, scene=scene, assemble=True)
    assert plan_dict["status"] == "success"
    steps = plan_dict["assembly_steps"]
    assert [s["parts"] for s in steps] == [[p] for p in reversed(result.order)]  # the cover, then the pins
    assert [s["status"] for s in steps] == ["success"] * 3
    cover = steps[0]
    assert result.steps[-1].status == Status.ALREADY_FREE  # it came out where it lay
    labels = [a["label"] for a in cover["actions"]]
    assert labels == ["rrt-connect", "approach -z"]
    approach = cover["actions"][1]
    lifted, down = (np.asarray(cover["frames"][f]["cover"]) for f in (approach["start_frame"], approach["end_frame"]))
    np.testing.assert_allclose(down, np.eye(4), atol=1e-12)
    assert lifted[2, 3] > 0.0 and np.allclose(lifted[:2, 3], 0.0) and np.allclose(lifted[:3, :3], np.eye(3))
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()
    assert [st.kind for st in report.steps].count("assembly") == 3
    jsonschema = pytest.importorskip("jsonschema")
    import json

    from asmwarp.io import SCHEMA_FILE

    jsonschema.validate(json.loads(json.dumps(plan_dict)), json.loads(SCHEMA_FILE.read_text()))


def test_a_blocked_start_pose_leaves_the_disassembly_solved(pinned_cover, pinned_cover_sequence, device):
    """A start pose inside the block: that step is 'unplanned' (its frames the reversed removal
    alone, from the disassembled pose to the assembled one, and a reason), the others are planned
    with its part in place, and the plan is 'disassembled', not 'failure'."""
    from asmwarp.reverse import default_start_poses

    asm, scene = pinned_cover
    result = pinned_cover_sequence
    starts = default_start_poses(asm, result.order)
    blocked = result.order[0]  # the first pin out, so the last one in
    starts[blocked] = np.eye(4)
    starts[blocked][2, 3] = -1.0  # its end inside the block, its head inside the cover
    plan_dict = sequence_plan(asm, result, config=PlanConfig(), seed=0, device=device, scene=scene, assemble=True,
                              start_poses=starts)
    assert plan_dict["status"] == "disassembled"
    steps = plan_dict["assembly_steps"]
    assert [(s["parts"], s["status"]) for s in steps] == [(["cover"], "success"), ([result.order[1]], "success"),
                                                         ([blocked], "unplanned")]
    unplanned = steps[2]
    assert unplanned["reason"] == "its start pose collides with base, cover"
    removal = plan_dict["disassembly"][0]
    assert removal["parts"] == [blocked] and len(removal["frames"]) > 2
    assert unplanned["frames"] == removal["frames"][::-1]
    assert [a["label"] for a in unplanned["actions"]] == [f"reverse {a['label']}" for a in removal["actions"][::-1]]
    report = check_plan(plan_dict, asm, CHECK)
    assert report.valid, report.format()
    jsonschema = pytest.importorskip("jsonschema")
    import json

    from asmwarp.io import SCHEMA_FILE

    jsonschema.validate(json.loads(json.dumps(plan_dict)), json.loads(SCHEMA_FILE.read_text()))
