"""Interlocking moves (paper §6.4): the coupled two-body kernel against closed-form motion and
against the single-body kernel, and the joint-action search's building blocks.

Every test shares the one rollout kernel module (both kernels live in it), so nothing here
compiles a kernel of its own.
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
import trimesh

from asmwarp import fixtures
from asmwarp.actions import action_set
from asmwarp.assembly import assembly_from_meshes
from asmwarp.config import PlanConfig, SearchConfig, SimConfig
from asmwarp.interlock import HOLD, InterlockProblem, joint_actions
from asmwarp.similarity import StateIndex
from asmwarp.simulation import BatchSim, BodySpec, Scene, WorldSpec

from test_fixtures import rotation_angle

FORCE = 100.0
TORQUE = 300.0


def free_flight(n: int, accel: float, dt: float) -> float:
    """Backward Euler from rest under constant acceleration: x_n = a dt^2 n (n + 1) / 2."""
    return accel * dt * dt * n * (n + 1) / 2.0


def _box(lo, hi) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=np.subtract(hi, lo))
    m.apply_translation(np.add(lo, hi) / 2.0)
    return m


@pytest.fixture(scope="module")
def blocks(device):
    """Two blocks side by side along x (gap 0.02, under the collision margin) and a far one."""
    meshes = {"a": _box((-2.0, -1.0, -1.0), (0.0, 1.0, 1.0)), "b": _box((0.02, -1.0, -1.0), (2.02, 1.0, 1.0)),
              "c": _box((5.0, 5.0, 5.0), (7.0, 7.0, 7.0))}
    return Scene.build(assembly_from_meshes("blocks", meshes), device=device)


@pytest.fixture(scope="module")
def peg(device):
    return Scene.build(fixtures.peg_in_hole(), device=device)


def _ids(scene, *names):
    return [scene.part_ids.index(n) for n in names]


def test_two_free_bodies_each_move_in_free_flight(blocks):
    """Pulled apart, the two bodies never touch: each follows its own closed-form motion, a
    force on one and a torque about a principal axis on the other."""
    a, b, c = _ids(blocks, "a", "b", "c")
    sim = BatchSim(blocks, 2, rotation=True, bodies=2)
    sim.load([WorldSpec(moving=(a,), force=(-FORCE, 0.0, 0.0), others=(BodySpec((b,), force=(FORCE, 0.0, 0.0)),)),
              WorldSpec(moving=(c,), torque=(0.0, 0.0, TORQUE), others=(BodySpec((b,), force=(0.0, FORCE, 0.0)),))])
    r = sim.step()
    cfg = blocks.sim
    d = free_flight(cfg.substeps, FORCE / cfg.body_mass, cfg.dt)
    np.testing.assert_allclose(r.pos[0], [[-d, 0.0, 0.0], [d, 0.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(r.rot[0], [[0.0, 0.0, 0.0, 1.0]] * 2, atol=1e-6)
    theta = free_flight(cfg.substeps, TORQUE, cfg.dt)  # the action is an angular acceleration
    np.testing.assert_allclose(r.rot[1, 0], [0.0, 0.0, np.sin(theta / 2), np.cos(theta / 2)], atol=1e-5)
    np.testing.assert_allclose(r.pos[1], [[0.0, 0.0, 0.0], [0.0, d, 0.0]], atol=1e-5)
    assert np.all(r.contact_count == 0)


def test_one_body_pushing_another_conserves_momentum(blocks):
    """A pushes B: the contact forces between the two are internal, so the mass-weighted mean
    displacement is the free flight of the pair's total mass under the applied force, exactly
    (the coupled backward-Euler solve conserves momentum). B is pushed along, and nothing
    sinks in beyond the contact's small compliance."""
    a, b = _ids(blocks, "a", "b")
    sim = BatchSim(blocks, 1, rotation=True, bodies=2)
    sim.load([WorldSpec(moving=(a,), force=(FORCE, 0.0, 0.0), others=(BodySpec((b,)),))])
    cfg = blocks.sim
    for _ in range(3):
        r = sim.step(zero_velocity=False)
    mean = r.pos[0].mean(axis=0)
    expected = free_flight(cfg.substeps * 3, FORCE / (2 * cfg.body_mass), cfg.dt)
    np.testing.assert_allclose(mean, [expected, 0.0, 0.0], rtol=1e-3, atol=1e-5)
    assert r.pos[0, 1, 0] > 0.5 * expected  # B moved with A
    gap = 0.02 + r.pos[0, 1, 0] - r.pos[0, 0, 0]
    assert -blocks.sim.collision_margin < gap < 0.02
    assert r.part_excess[0, a] > 0.0 and r.part_excess[0, b] > 0.0  # each saw the other


def test_one_body_world_matches_the_single_body_kernel(peg):
    """With its second slot empty, the coupled kernel is the single-body one: the peg pushed in
    the six directions (free along +z, blocked otherwise) ends at the same poses, and every one
    of the twelve actions reaches the same first saved state (0.01 s). Over a whole step the
    torques are compared no further: a peg turned against its hole's wall rattles, and the two
    kernels' float32 sums, taken in another order, part faster than the contacts' stiffness
    lets them settle. For the same reason the blocked pushes are compared with no dead zone:
    with one, a peg pushed into the wall sinks into it and drifts sideways along it, and the
    sums' order parts the two kernels' drift by 3.5e-4 units over the step."""
    peg = Scene.build(peg.assembly, sim=SimConfig(dead_zone_fraction=0.0), device=peg.device)
    moving = (peg.part_ids.index("peg"),)
    worlds = [WorldSpec(moving=moving, force=a.force, torque=a.torque)
              for a in action_set(SearchConfig(), rotation=True)]
    ref = BatchSim(peg, len(worlds), rotation=True)
    ref.load(worlds)
    one = ref.step()
    two = BatchSim(peg, len(worlds), rotation=True, bodies=2)
    two.load(worlds)
    got = two.step()
    forces = [k for k, w in enumerate(worlds) if not any(w.torque)]
    assert len(forces) == 6
    np.testing.assert_allclose(got.pos[forces, 0], one.pos[forces], atol=2e-4)
    np.testing.assert_allclose(np.abs(np.sum(got.rot[forces, 0] * one.rot[forces], axis=1)), 1.0, atol=1e-5)
    np.testing.assert_allclose(got.traj_pos[:, 0, 0], one.traj_pos[:, 0], atol=1e-5)
    np.testing.assert_allclose(np.abs(np.sum(got.traj_rot[:, 0, 0] * one.traj_rot[:, 0], axis=1)), 1.0, atol=1e-6)
    np.testing.assert_array_equal(got.traj_excess > 0, one.traj_excess > 0)
    np.testing.assert_allclose(got.pos[:, 1], 0.0, atol=0.0)
    np.testing.assert_array_equal(got.part_excess > 0, one.part_excess > 0)
    assert one.pos[0, 2] > 0.4  # +z is free: the comparison covers a moving and a blocked push


def test_joint_actions_leave_out_the_rigid_pushes():
    cfg = SearchConfig()
    names = ("a", "b")
    both = joint_actions(cfg, names, [True, True], rotation=True)
    assert len(both) == 12 * 12 - 6  # less the 6 pushes that give both parts the same force
    assert all(not (j.actions[0] == j.actions[1] and j.actions[0].kind == "force") for j in both)
    assert len(joint_actions(cfg, names, [True, True], rotation=False)) == 6 * 6 - 6
    one = joint_actions(cfg, names, [False, True], rotation=True)
    assert len(one) == 12 and all(j.actions[0] is HOLD for j in one)
    entry = both[0].to_dict()
    assert entry["kind"] == "joint" and set(entry["members"]) == set(names)


def test_joint_states_are_similar_only_when_every_body_is():
    index = StateIndex(0.05, 0.5, rotation=True)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    index.add(np.zeros((2, 3)), q, owner=0)
    assert index.similar(np.array([[0.01, 0.0, 0.0], [0.0, 0.03, 0.0]]), q)
    assert not index.similar(np.array([[0.01, 0.0, 0.0], [0.0, 0.3, 0.0]]), q)
    turned = q.copy()
    turned[1] = [0.0, 0.0, np.sin(0.6), np.cos(0.6)]  # the second body turned by 1.2 rad
    assert not index.similar(np.zeros((2, 3)), turned)


def test_interlock_problem_sees_each_member_against_the_rest(blocks):
    """Each member is out when its own hull clears the parts still present (the other member
    does not count), and its poses are its own."""
    a, b, c = _ids(blocks, "a", "b", "c")
    prob = InterlockProblem(blocks, (a, b), (), SearchConfig(), rotation=False)
    assert prob.fixed == (c,)
    start = np.zeros((2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    assert prob.out(*start) == [True, True]  # the far block blocks neither
    pos = np.array([[0.0, 0.0, 0.0], [4.0, 5.0, 5.0]])  # b moved into c
    assert prob.out(pos, start[1]) == [True, False]
    poses = prob.part_poses(pos, start[1])
    np.testing.assert_allclose(poses[b][:3, 3], pos[1])
    np.testing.assert_allclose(poses[a], np.eye(4))
    with pytest.raises(ValueError, match="takes 2 parts"):
        InterlockProblem(blocks, (a,), (), SearchConfig(), rotation=False)


COARSE_EDGE = 1.5
"""Contact-point spacing of the interlock test [unit], and in the contact band 0.5: a few
thousand points, so the 138-way joint search fits in minutes on one CPU core."""
BAND_EDGE = 0.5


@pytest.fixture(scope="module")
def turn_lift(device):
    asm = fixtures.interlock_turn_lift()
    config = PlanConfig(sim=SimConfig(max_edge=COARSE_EDGE, contact_edge=BAND_EDGE))
    return asm, config, Scene.build(asm, sim=config.sim, device=device)


@pytest.mark.slow
def test_three_part_interlock_turns_one_part_while_the_other_lifts(turn_lift):
    """The paper's Fig. 9 in code: neither the turner nor the lifter comes out alone or as one
    rigid body (tests/test_interlock_fixture.py). The sequence planner, after the single parts
    and the rigid pair fail, tries the pair as an interlocking move: the joint search turns the
    turner while the lifter rises off its twisted shaft, until the bayonet's lugs meet their
    stops under the slots, and the turner then lifts out. The base stays. The plan, with its
    reversed assembly step, passes the schema and the independent checker."""
    from asmwarp.check import check_plan
    from asmwarp.config import SequenceConfig
    from asmwarp.io import SCHEMA_FILE
    from asmwarp.sequence import plan_assembly

    asm, config, scene = turn_lift
    plan = plan_assembly(asm, rotation=True, config=config, seq=SequenceConfig(interlock=True),
                         rng=np.random.default_rng(0), seed=0, device=scene.device, scene=scene)
    assert plan["status"] == "success"
    assert [sorted(s["parts"]) for s in plan["disassembly"]] == [["lifter", "turner"]]
    assert plan["sequence"]["remaining"] == ["base"]
    first = plan["disassembly"][0]["actions"][0]
    assert first["kind"] == "joint"
    assert first["members"]["lifter"]["label"] == "+z"
    assert first["members"]["turner"]["label"] in ("torque +z", "torque -z")
    turned = np.degrees(rotation_angle(plan["disassembly"][0]["frames"][first["end_frame"]]["turner"]))
    assert 80.0 < turned < 100.0  # the lugs stopped at their slots, about 90 degrees on
    jsonschema.validate(json.loads(json.dumps(plan, default=float)), json.loads(SCHEMA_FILE.read_text()))
    report = check_plan(plan, asm)
    assert report.valid, report.format()
    assert len(report.steps) == 2  # the removal and its reversed assembly step
