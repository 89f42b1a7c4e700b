"""Geometry checks of the built-in fixtures (asmwarp.fixtures): validity, clearances, and that
the documented removal works while the obvious wrong motions are blocked.

Collision is exact triangle-mesh intersection (python-fcl); where it reports contact, the depth
is measured with trimesh's signed distance (positive inside) of sampled surface points of each
part against the other.
"""

from __future__ import annotations

import math
from functools import lru_cache

import fcl
import numpy as np
import pytest
import trimesh

from asmwarp import fixtures as fx

NAMES = ["peg_in_hole", "l_channel", "washer_on_shaft", "bolt_and_nut"]
PENETRATES = 0.01
"""A motion is blocked when it drives the parts this deep into each other [unit]."""


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


@lru_cache(maxsize=None)
def get(name: str):
    return fx.builtin(name)


def _obj(mesh: trimesh.Trimesh) -> fcl.CollisionObject:
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    bvh.endModel()
    return fcl.CollisionObject(bvh)


class Pair:
    """A fixed part and a moving part; poses are (4, 4) transforms of the moving part."""

    def __init__(self, fixed: trimesh.Trimesh, moving: trimesh.Trimesh, samples: int = 2000):
        self.fixed, self.moving = fixed, moving
        self.o_fixed, self.o_moving = _obj(fixed), _obj(moving)
        rng = np.random.default_rng(0)
        self.p_fixed = np.vstack([fixed.vertices, trimesh.sample.sample_surface(fixed, samples, seed=rng)[0]])
        self.p_moving = np.vstack([moving.vertices, trimesh.sample.sample_surface(moving, samples, seed=rng)[0]])

    def _set(self, pose):
        self.o_moving.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))

    def collides(self, pose) -> bool:
        self._set(pose)
        return fcl.collide(self.o_fixed, self.o_moving, fcl.CollisionRequest(), fcl.CollisionResult()) > 0

    def distance(self, pose=np.eye(4)) -> float:
        self._set(pose)
        return fcl.distance(self.o_fixed, self.o_moving, fcl.DistanceRequest(), fcl.DistanceResult())

    def penetration(self, pose) -> float:
        """Deepest sampled surface point of either part inside the other (0 when apart) [unit]."""
        if not self.collides(pose):
            return 0.0
        moved = trimesh.transform_points(self.p_moving, pose)
        moved = moved[_inside_box(moved, self.fixed.bounds)]
        d1 = trimesh.proximity.signed_distance(self.fixed, moved).max(initial=0.0)
        # the fixed part's points, expressed in the moving part's frame
        back = trimesh.transform_points(self.p_fixed, np.linalg.inv(pose))
        back = back[_inside_box(back, self.moving.bounds)]
        d2 = trimesh.proximity.signed_distance(self.moving, back).max(initial=0.0)
        return max(float(d1), float(d2), 0.0)

    def separated(self, pose) -> bool:
        """Convex hulls disjoint (surfaces apart and neither inside the other)."""
        h_fixed = self.fixed.convex_hull
        h_moving = self.moving.convex_hull.copy()
        h_moving.apply_transform(pose)
        a, b = _obj(h_fixed), _obj(h_moving)
        if fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0:
            return False
        return not (h_fixed.contains(h_moving.vertices[:1])[0] or h_moving.contains(h_fixed.vertices[:1])[0])


def _inside_box(points, bounds, pad=1e-6):
    """Points that can lie inside a mesh with these bounds (only they can have positive depth)."""
    return np.all((points >= bounds[0] - pad) & (points <= bounds[1] + pad), axis=1)


def pair_for(asm) -> Pair:
    mover = asm.meta["removal"]["part"]
    (fixed,) = [p.mesh for p in asm.parts if p.id != mover]
    return Pair(fixed, asm.parts[asm.index(mover)].mesh)


def shift(v) -> np.ndarray:
    tf = np.eye(4)
    tf[:3, 3] = v
    return tf


def rotation_angle(pose) -> float:
    """Angle of the rotation part of a (4, 4) pose [rad], from its trace."""
    return float(np.arccos(np.clip((np.trace(np.asarray(pose)[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))


def path_poses(removal: dict, steps: int):
    for f in np.linspace(0.0, 1.0, steps + 1):
        yield fx.apply_path_pose(removal, f)


def blocked_straight(pair: Pair, direction, length: float, step: float) -> bool:
    """True when translating along ``direction`` penetrates deeper than PENETRATES somewhere."""
    direction = np.asarray(direction, dtype=float)
    for s in np.arange(step, length + 1e-9, step):
        pose = shift(s * direction)
        if pair.collides(pose) and pair.penetration(pose) > PENETRATES:
            return True
    return False


# ---------------------------------------------------------------------------------------------
# every builtin
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_parts_are_valid_solids(name):
    asm = get(name)
    assert asm.name == name and len(asm.parts) == 2
    assert asm.meta["generator"] == name and "params" in asm.meta
    for p in asm.parts:
        m = p.mesh
        assert m.is_watertight and m.is_winding_consistent and m.is_volume, p.id
        assert m.volume > 0, p.id
        assert m.edges_unique_length.max() <= fx.MAX_EDGE + 1e-9, p.id
        assert len(m.faces) <= 8000, p.id
    lo, hi = asm.bounds()
    assert np.all(hi - lo <= 10.0) and np.all(np.abs(lo) <= 5.0) and np.all(np.abs(hi) <= 5.0)
    assert np.linalg.norm(hi - lo) < 10.0  # stays in the box under any rotation about the centre


@pytest.mark.parametrize("name", NAMES)
def test_no_interpenetration_and_clearance(name):
    asm = get(name)
    pair = pair_for(asm)
    assert not pair.collides(np.eye(4))
    moved = pair.p_moving
    assert trimesh.proximity.signed_distance(pair.fixed, moved).max() < 1e-3
    assert trimesh.proximity.signed_distance(pair.moving, pair.p_fixed).max() < 1e-3
    c = asm.meta["params"]["clearance"]
    d = pair.distance()
    assert 0.9 * c <= d <= 1.02 * c, (d, c)
    # independent check of the gap: closest points from the moving part's vertices
    _, dist, _ = trimesh.proximity.closest_point(pair.fixed, pair.moving.vertices)
    assert 0.9 * c <= dist.min() <= 1.1 * c, (dist.min(), c)


@pytest.mark.parametrize("name", NAMES)
def test_documented_removal_frees_the_part(name):
    asm = get(name)
    removal = asm.meta["removal"]
    assert set(removal) >= {"part", "direction", "needs_rotation", "min_actions", "path"}
    assert abs(np.linalg.norm(removal["direction"]) - 1) < 1e-9
    pair = pair_for(asm)
    poses = list(path_poses(removal, 240))
    for pose in poses:
        assert pair.penetration(pose) < 1e-3
    assert pair.separated(poses[-1])


VARIANTS = [
    ("peg_in_hole", dict(clearance=0.1, peg_radius=1.5, depth=2.0)),
    ("l_channel", dict(clearance=0.1)),
    ("washer_on_shaft", dict(tilt_deg=0.0)),
    ("washer_on_shaft", dict(tilt_deg=45.0, clearance=0.08)),
    ("bolt_and_nut", dict(lobes=1, clearance=0.08, turns=1.5)),
    ("bolt_and_nut", dict(lobes=4, pitch=1.5, turns=1.0)),
]


@pytest.mark.parametrize("name,params", VARIANTS)
def test_variants_keep_clearance_and_removal(name, params):
    asm = fx.BUILTIN[name](**params)
    assert all(asm.meta["params"][k] == v for k, v in params.items())
    for p in asm.parts:
        assert p.mesh.is_volume and p.mesh.edges_unique_length.max() <= fx.MAX_EDGE + 1e-9
    pair = pair_for(asm)
    c = params.get("clearance", 0.05)
    assert 0.9 * c <= pair.distance() <= 1.02 * c
    poses = list(path_poses(asm.meta["removal"], 160))
    assert not any(pair.collides(pose) for pose in poses)
    assert pair.separated(poses[-1])


def test_deterministic_and_registry():
    a, b = fx.builtin("bolt_and_nut"), fx.bolt_and_nut()
    for pa, pb in zip(a.parts, b.parts):
        assert np.array_equal(pa.mesh.vertices, pb.mesh.vertices) and np.array_equal(pa.mesh.faces, pb.mesh.faces)
    assert sorted(fx.BUILTIN) == sorted(NAMES + ["box_with_lid", "pinned_plate", "stack", "counterweight"])
    with pytest.raises(KeyError) as info:
        fx.builtin("nope")
    for n in NAMES:
        assert n in str(info.value)


# ---------------------------------------------------------------------------------------------
# peg in hole
# ---------------------------------------------------------------------------------------------


def test_peg_lifts_out_and_is_held_sideways():
    asm = get("peg_in_hole")
    pair = pair_for(asm)
    p = asm.meta["params"]
    c = p["clearance"]
    lift = shift([0, 0, p["depth"] + c + 0.05])
    assert pair.separated(lift)
    assert not pair.separated(shift([0, 0, p["depth"] - 0.5]))
    for v in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]):
        pose = shift(2 * c * np.asarray(v, dtype=float))
        assert pair.penetration(pose) > 0.5 * c, v
    assert pair.penetration(shift([0, 0, -2 * c])) > 0.5 * c
    assert fx.peg_in_hole(clearance=0.1).meta["params"]["clearance"] == 0.1


# ---------------------------------------------------------------------------------------------
# L channel
# ---------------------------------------------------------------------------------------------


def test_l_channel_needs_two_moves():
    asm = get("l_channel")
    pair = pair_for(asm)
    removal = asm.meta["removal"]
    assert removal["min_actions"] == 2
    for axis in range(3):
        for sign in (1.0, -1.0):
            v = np.zeros(3)
            v[axis] = sign
            assert blocked_straight(pair, v, 6.0, 0.1), v
    shift_x, lift = removal["shift"], removal["lift"]
    pose = np.eye(4)
    for s in np.linspace(0.0, shift_x, 51):
        pose = shift([s, 0, 0])
        assert pair.penetration(pose) < 1e-3
    assert not pair.separated(pose)
    for s in np.linspace(0.0, lift, 61):
        pose = shift([shift_x, 0, s])
        assert pair.penetration(pose) < 1e-3
    assert pair.separated(pose)


# ---------------------------------------------------------------------------------------------
# washer on a tilted shaft
# ---------------------------------------------------------------------------------------------


def test_washer_slides_along_tilted_shaft():
    asm = get("washer_on_shaft")
    pair = pair_for(asm)
    removal = asm.meta["removal"]
    axis = np.asarray(removal["direction"])
    tilt = math.radians(asm.meta["params"]["tilt_deg"])
    assert np.allclose(axis, [math.sin(tilt), 0, math.cos(tilt)])
    assert axis @ [0, 0, 1] > 0.5  # a +z force pushes it along the shaft
    pose = np.eye(4)
    for s in np.linspace(0.0, removal["travel"], 80):
        pose = shift(s * axis)
        assert pair.penetration(pose) < 1e-3
    assert pair.separated(pose)
    assert pair.penetration(shift([0, 0, 1.0])) > PENETRATES


# ---------------------------------------------------------------------------------------------
# bolt and nut
# ---------------------------------------------------------------------------------------------


def screw_pose(removal: dict, angle: float) -> np.ndarray:
    """Rotate by ``angle`` about the axis (signed by handedness) and rise pitch * |angle| / 2 pi."""
    axis = np.asarray(removal["axis"], dtype=float)
    tf = trimesh.transformations.rotation_matrix(removal["handedness"] * angle, axis, removal["axis_point"])
    tf[:3, 3] += removal["pitch"] * angle / (2 * math.pi) * axis
    return tf


def test_nut_unscrews_only_helically():
    asm = get("bolt_and_nut")
    pair = pair_for(asm)
    removal = asm.meta["removal"]
    p = asm.meta["params"]
    assert removal["needs_rotation"] and removal["part"] == "nut"
    c = p["clearance"]
    total = 2 * math.pi * p["turns"]
    worst = 0.0
    for th in np.arange(0.0, total + 1e-9, math.radians(3.0)):
        worst = max(worst, pair.penetration(screw_pose(removal, th)))
    assert worst < c
    assert pair.distance(screw_pose(removal, math.radians(10.0))) > 0.5 * c
    assert pair.separated(screw_pose(removal, total) @ np.eye(4))
    assert not pair.separated(screw_pose(removal, total - math.radians(30.0)))
    # no shortcut: lifting straight, or turning on the spot, jams the nut
    assert pair.penetration(shift([0, 0, 0.5])) > PENETRATES
    assert blocked_straight(pair, [0, 0, 1], 0.5, 0.05)
    for sign in (1.0, -1.0):
        tf = trimesh.transformations.rotation_matrix(sign * math.radians(30.0), removal["axis"], removal["axis_point"])
        assert pair.penetration(tf) > PENETRATES, sign
    # the wrong hand: turning the other way while rising jams too
    wrong = dict(removal, handedness=-removal["handedness"])
    assert pair.penetration(screw_pose(wrong, math.radians(30.0))) > PENETRATES
    for v in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, -1]):
        assert pair.penetration(shift(0.3 * np.asarray(v, dtype=float))) > PENETRATES, v


def test_left_handed_bolt_unscrews_the_other_way():
    asm = fx.bolt_and_nut(right_handed=False, turns=1.0)
    removal = asm.meta["removal"]
    assert removal["handedness"] == -1 and removal["angle"] < 0
    pair = pair_for(asm)
    for th in np.arange(0.0, 2 * math.pi + 1e-9, math.radians(6.0)):
        assert pair.penetration(screw_pose(removal, th)) < asm.meta["params"]["clearance"]
    assert pair.separated(screw_pose(removal, 2 * math.pi))


# ---------------------------------------------------------------------------------------------
# rotated
# ---------------------------------------------------------------------------------------------


def test_rotated_is_reproducible_and_removal_follows():
    base = get("peg_in_hole")
    a = fx.rotated(base, np.random.default_rng(7))
    b = fx.rotated(base, np.random.default_rng(7))
    c = fx.rotated(base, np.random.default_rng(8))
    rot = np.asarray(a.meta["rotation"])
    assert np.allclose(rot, b.meta["rotation"]) and not np.allclose(rot, c.meta["rotation"])
    assert np.allclose(rot @ rot.T, np.eye(3)) and abs(np.linalg.det(rot) - 1) < 1e-9
    d = np.asarray(a.meta["removal"]["direction"])
    assert np.allclose(d, rot @ [0, 0, 1])
    assert np.max(np.abs(d)) < 0.99  # not along an axis for this seed
    lo, hi = a.bounds()
    assert np.all(hi - lo <= 10.0)
    assert np.allclose(a.bounds().mean(axis=0), base.bounds().mean(axis=0), atol=1.0)
    pair = pair_for(a)
    assert not pair.collides(np.eye(4))
    travel = a.meta["removal"]["travel"]
    for s in np.linspace(0.0, travel + 0.1, 60):
        assert pair.penetration(shift(s * d)) < 1e-3
    assert pair.separated(shift((travel + 0.1) * d))
    assert pair.penetration(shift(0.1 * np.cross(d, rot @ [1, 0, 0]))) > PENETRATES
    # the original is untouched
    assert np.allclose(base.meta["removal"]["direction"], [0, 0, 1])


@pytest.mark.parametrize("name", ["l_channel", "bolt_and_nut"])
def test_rotated_paths_still_work(name):
    asm = fx.rotated(get(name), np.random.default_rng(3))
    pair = pair_for(asm)
    removal = asm.meta["removal"]
    poses = list(path_poses(removal, 120))
    for pose in poses:
        assert pair.penetration(pose) < 1e-3
    assert pair.separated(poses[-1])
    lo, hi = asm.bounds()
    assert np.all(hi - lo <= 10.0)


@pytest.mark.parametrize("angle_deg", [90.0, -60.0])
def test_twist_lock_stop_holds_the_bit_in_line(angle_deg):
    """Turned back past the slot, the key meets the stop before its tip has moved two clearances
    on; at 0.9 clearance on (short of the stop) it still lifts out free through the slot's play,
    and the documented removal is free. Exact mesh collisions (fcl)."""
    asm = fx.twist_lock(angle_deg=angle_deg)
    pair = pair_for(asm)
    removal = asm.meta["removal"]
    c, tip = asm.meta["params"]["clearance"], asm.meta["params"]["bit_length"] / 2
    screw = removal["path"][0]["screw"]
    back = removal["angle"]  # the turn that lines the bit up [rad]

    def turned(on: float) -> np.ndarray:  # the turn back, then ``on`` [unit at the tip] further
        return trimesh.transformations.rotation_matrix(back + np.sign(back) * on / tip, screw["axis"], screw["point"])

    assert pair.collides(turned(2.0 * c))
    assert not pair.collides(turned(0.9 * c))
    rise = removal["path"][1]["translate"]
    lifts = [shift(np.multiply(s, rise)) @ turned(0.9 * c) for s in np.linspace(0.0, 1.0, 41)]
    assert not any(pair.collides(pose) for pose in lifts)
    assert pair.separated(lifts[-1])
    assert not any(pair.collides(pose) for pose in path_poses(removal, 60))
    assert 0.99 * c <= pair.distance() <= 1.02 * c


def test_beam_lattice_comes_apart_only_from_the_top():
    """Exact geometry of a 3-layer lattice of 2 beams a layer: every pair of parts is apart by at
    least the clearance; a top beam lifts straight out and is held in every other direction by
    the layer below; a middle beam is held in all six directions until the top layer is gone, and
    then lifts out by its documented travel; a bottom beam cannot leave through the plate."""
    c = 0.05
    asm = fx.beam_lattice(layers=3, beams=2, clearance=c)
    meshes = {p.id: p.mesh for p in asm.parts}
    assert all(m.is_volume for m in meshes.values())
    for a, b in [("L2_b0", "L1_b0"), ("L1_b0", "L0_b1"), ("L2_b0", "L0_b0"), ("L0_b0", "base")]:
        assert 0.9 * c <= Pair(meshes[a], meshes[b]).distance() <= 2.02 * c, (a, b)
    seq = asm.meta["sequence"]
    assert seq["precedence"]["L1_b0"] == ["L2_b0", "L2_b1"] and seq["precedence"]["L2_b0"] == []

    def against(moving: str, gone: tuple[str, ...] = ()) -> Pair:
        rest = [m for pid, m in meshes.items() if pid != moving and pid not in gone]
        return Pair(trimesh.util.concatenate(rest), meshes[moving], samples=1500)

    axes = [np.array(v, float) for v in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    reach = 1.0  # well past any notch or gap [unit]
    top = against("L2_b0")
    up = seq["travel"]["L2_b0"]
    assert not any(top.collides(shift(s * axes[4])) for s in np.linspace(0.0, up + reach, 24))
    assert all(blocked_straight(top, d, reach, 0.05) for d in axes[:4] + axes[5:])
    middle = against("L1_b0")
    assert all(blocked_straight(middle, d, reach, 0.05) for d in axes)
    freed = against("L1_b0", gone=("L2_b0", "L2_b1"))
    lift = seq["travel"]["L1_b0"]
    assert not any(freed.collides(shift(s * axes[4])) for s in np.linspace(0.0, lift + reach, 24))
    assert freed.collides(shift(0.5 * lift * axes[0])) and blocked_straight(freed, axes[0], reach, 0.05)
    assert blocked_straight(against("L0_b0"), axes[5], reach, 0.05)
