"""Geometry checks of the multi-part fixtures (box_with_lid, pinned_plate, stack): valid solids,
no interpenetration with the documented clearance, and that the ground-truth disassembly
sequence in ``meta["sequence"]`` is geometrically right.

The collision machinery is the one of tests/test_fixtures.py (exact triangle-mesh intersection
with python-fcl; where it reports contact, depth from trimesh's signed distance of vertices and
surface samples); convex-hull separation uses trimesh's CollisionManager.
"""

from __future__ import annotations

from functools import lru_cache

import manifold3d as mf
import numpy as np
import pytest
import trimesh

from asmwarp import fixtures as fx

from test_fixtures import PENETRATES, Pair, blocked_straight, shift

NAMES = ["box_with_lid", "pinned_plate", "stack"]
STEP = 0.1
"""Translation step of the removal checks [unit]."""
TOUCH = 1e-3
"""Deepest allowed overlap in the assembled pose and along a free removal [unit]."""


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


@lru_cache(maxsize=None)
def get(name: str, **params):
    return fx.BUILTIN[name](**params)


def meshes_of(asm) -> dict[str, trimesh.Trimesh]:
    return {p.id: p.mesh for p in asm.parts}


class Scene:
    """Cached ``Pair(fixed=b, moving=a)`` for every ordered pair of parts of an assembly."""

    def __init__(self, asm):
        self.asm = asm
        self.meshes = meshes_of(asm)
        self._pairs: dict[tuple[str, str], Pair] = {}
        lo, hi = asm.bounds()
        self.generous = float(np.linalg.norm(hi - lo)) + 1.0  # beyond the whole assembly

    def pair(self, moving: str, fixed: str) -> Pair:
        key = (moving, fixed)
        if key not in self._pairs:
            self._pairs[key] = Pair(self.meshes[fixed], self.meshes[moving], samples=1500)
        return self._pairs[key]

    def worst_penetration(self, moving: str, others, pose) -> float:
        return max((self.pair(moving, o).penetration(pose) for o in others), default=0.0)

    def hull_separated(self, moving: str, others, pose) -> bool:
        """The moving part's convex hull is disjoint from (and not inside / around) each hull."""
        manager = trimesh.collision.CollisionManager()
        for o in others:
            manager.add_object(o, self.meshes[o].convex_hull)
        hull = self.meshes[moving].convex_hull
        if manager.in_collision_single(hull, transform=pose):
            return False
        moved = hull.copy()
        moved.apply_transform(pose)
        for o in others:
            h = self.meshes[o].convex_hull
            if h.contains(moved.vertices[:1])[0] or moved.contains(h.vertices[:1])[0]:
                return False
        return True


@lru_cache(maxsize=None)
def scene(name: str, params: tuple = ()) -> Scene:
    return Scene(get(name, **dict(params)))


def _solid(mesh: trimesh.Trimesh) -> mf.Manifold:
    return mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                               tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))


def overlap_volume(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Volume of the exact (manifold3d) intersection of two closed parts [unit^3].

    Zero also rules out one part sitting wholly inside the other, which surface tests miss.
    """
    sa, sb = _solid(a), _solid(b)
    assert sa.status() == mf.Error.NoError and sb.status() == mf.Error.NoError
    return float((sa ^ sb).volume())


def check_solids(asm):
    assert asm.meta["generator"] == asm.name and "params" in asm.meta
    for p in asm.parts:
        m = p.mesh
        assert m.is_watertight and m.is_winding_consistent and m.is_volume, p.id
        assert m.volume > 0, p.id
        assert m.edges_unique_length.max() <= fx.MAX_EDGE + 1e-9, p.id
    lo, hi = asm.bounds()
    assert np.all(hi - lo <= fx.BOX_SIZE) and np.all(np.abs(lo) <= 5.0) and np.all(np.abs(hi) <= 5.0)
    assert np.allclose((lo + hi) / 2, 0.0, atol=1e-9)


def check_sequence_meta(asm):
    seq = asm.meta["sequence"]
    ids = asm.part_ids
    base = seq["base"]
    assert base in ids and seq["order"][-1] == base
    assert sorted(seq["order"]) == sorted(ids)
    movers = [p for p in ids if p != base]
    assert sorted(seq["precedence"]) == sorted(movers)
    assert sorted(seq["directions"]) == sorted(movers) and sorted(seq["travel"]) == sorted(movers)
    position = {p: i for i, p in enumerate(seq["order"])}
    for a, before in seq["precedence"].items():
        assert base not in before and a not in before
        assert all(position[b] < position[a] for b in before), (a, before)
    for d in seq["directions"].values():
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12
    assert all(t > 0 for t in seq["travel"].values())
    # the two-part convention: meta["removal"] is the first removal of the order
    removal = asm.meta["removal"]
    first = seq["order"][0]
    assert removal["part"] == first and np.allclose(removal["direction"], seq["directions"][first])
    assert np.allclose(removal["path"][0]["translate"], np.asarray(seq["directions"][first]) * seq["travel"][first])


def check_no_interpenetration(sc: Scene, clearance: float):
    """Every pair: no triangle intersection (fcl), no shared volume (manifold3d), at least 0.9
    ``clearance`` apart; every part has a neighbour at the clearance (within 2 %).

    fcl's exact test plus an empty intersection volume imply no point of one part lies inside
    the other, so the (slow) signed distance of samples is left to the moving-part checks.
    """
    ids = sc.asm.part_ids
    nearest = {p: np.inf for p in ids}
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            pair = sc.pair(a, b)
            assert not pair.collides(np.eye(4)), (a, b)
            assert overlap_volume(sc.meshes[a], sc.meshes[b]) < 1e-9, (a, b)
            d = pair.distance()
            assert d >= 0.9 * clearance, (a, b, d)
            nearest[a], nearest[b] = min(nearest[a], d), min(nearest[b], d)
    # every part mates with some other part at the clearance (not looser)
    for p, d in nearest.items():
        assert 0.9 * clearance <= d <= 1.02 * clearance, (p, d, clearance)


def check_truth_order(sc: Scene):
    seq = sc.asm.meta["sequence"]
    present = set(sc.asm.part_ids)
    for part in seq["order"][:-1]:
        present.discard(part)
        others = sorted(present)
        d = np.asarray(seq["directions"][part], dtype=float)
        travel = seq["travel"][part]
        steps = np.arange(STEP, sc.generous + 1e-9, STEP)
        for s in np.sort(np.append(steps, travel)):
            depth = sc.worst_penetration(part, others, shift(s * d))
            assert depth < TOUCH, (part, s, depth)
        # clear of what is left once it has travelled its documented distance, and not before
        assert sc.hull_separated(part, others, shift(travel * d)), part
        assert sc.hull_separated(part, others, shift(sc.generous * d)), part
        assert not sc.hull_separated(part, others, np.eye(4)), part
    assert present == {seq["base"]}


def check_precedence(sc: Scene):
    seq = sc.asm.meta["sequence"]
    base = seq["base"]
    for a, before in seq["precedence"].items():
        d = seq["directions"][a]
        for b in sc.asm.part_ids:
            if b in (a, base):
                continue
            pair = sc.pair(a, b)
            if b in before:
                # b must come out first: a's own removal runs into b
                assert blocked_straight(pair, d, sc.generous, STEP), (a, b)
            else:
                # b does not hold a: a's removal with b present is free
                for s in np.arange(STEP, sc.generous + 1e-9, STEP):
                    assert pair.penetration(shift(s * np.asarray(d))) < TOUCH, (a, b, s)


# ---------------------------------------------------------------------------------------------
# defaults
# ---------------------------------------------------------------------------------------------


EXPECTED_IDS = {
    "box_with_lid": ["base", "lid", "peg0", "peg1"],
    "pinned_plate": ["base", "plate", "cap", "pin0", "pin1"],
    "stack": ["base"] + [f"layer{k}" for k in range(1, 6)],
}


@pytest.mark.parametrize("name", NAMES)
def test_parts_are_valid_solids(name):
    asm = get(name)
    assert asm.name == name
    assert sorted(asm.part_ids) == sorted(EXPECTED_IDS[name])
    check_solids(asm)
    for p in asm.parts:
        assert len(p.mesh.faces) <= 8000, p.id
    lo, hi = asm.bounds()
    assert np.linalg.norm(hi - lo) < fx.BOX_SIZE  # stays in the box under any rotation
    check_sequence_meta(asm)


@pytest.mark.parametrize("name", NAMES)
def test_no_interpenetration_and_clearance(name):
    check_no_interpenetration(scene(name), get(name).meta["params"]["clearance"])


@pytest.mark.parametrize("name", NAMES)
def test_truth_order_removes_every_part(name):
    check_truth_order(scene(name))


@pytest.mark.parametrize("name", NAMES)
def test_precedence_is_exact(name):
    check_precedence(scene(name))


def test_expected_ground_truth():
    box = get("box_with_lid").meta["sequence"]
    assert box["order"][0] == "lid" and box["base"] == "base"
    assert box["precedence"] == {"lid": [], "peg0": ["lid"], "peg1": ["lid"]}
    assert all(v == [0.0, 0.0, 1.0] for v in box["directions"].values())
    pinned = get("pinned_plate").meta["sequence"]
    assert pinned["order"] == ["pin0", "pin1", "cap", "plate", "base"]
    assert sorted(pinned["precedence"]["plate"]) == ["cap", "pin0", "pin1"]
    assert sorted(pinned["precedence"]["cap"]) == ["pin0", "pin1"]
    assert pinned["directions"]["pin0"] == [-1.0, 0.0, 0.0] and pinned["directions"]["pin1"] == [1.0, 0.0, 0.0]
    st = get("stack").meta["sequence"]
    assert st["order"] == ["layer5", "layer4", "layer3", "layer2", "layer1", "base"]
    assert st["precedence"]["layer1"] == ["layer2", "layer3", "layer4", "layer5"]


def test_wrong_first_moves_are_blocked():
    """With everything in place, a part that has blockers cannot come out along its direction."""
    for name in NAMES:
        sc = scene(name)
        seq = sc.asm.meta["sequence"]
        for a, before in seq["precedence"].items():
            if not before:
                continue
            d = np.asarray(seq["directions"][a])
            others = [p for p in sc.asm.part_ids if p != a]
            assert any(sc.worst_penetration(a, others, shift(s * d)) > PENETRATES
                       for s in np.arange(STEP, sc.generous + 1e-9, STEP)), (name, a)


# ---------------------------------------------------------------------------------------------
# variants
# ---------------------------------------------------------------------------------------------


VARIANTS = [
    ("stack", dict(layers=8)),
    ("stack", dict(layers=10, clearance=0.08)),
    ("box_with_lid", dict(pegs=1)),
    ("box_with_lid", dict(pegs=5, clearance=0.1)),
    ("pinned_plate", dict(posts=3, pins=2)),
    ("pinned_plate", dict(posts=1, pins=1, clearance=0.1)),
]


@pytest.mark.parametrize("name,params", VARIANTS)
def test_variants(name, params):
    sc = scene(name, tuple(sorted(params.items())))
    asm = sc.asm
    assert all(asm.meta["params"][k] == v for k, v in params.items())
    check_solids(asm)
    check_sequence_meta(asm)
    check_no_interpenetration(sc, params.get("clearance", 0.05))
    check_truth_order(sc)
    check_precedence(sc)


def test_stack_sizes_and_ids():
    for layers in range(6, 11):
        asm = fx.stack(layers=layers)
        assert len(asm.parts) == layers
        assert asm.meta["sequence"]["order"] == [f"layer{k}" for k in range(layers - 1, 0, -1)] + ["base"]
        lo, hi = asm.bounds()
        assert np.linalg.norm(hi - lo) < fx.BOX_SIZE


def test_pinned_plate_without_pins():
    asm = fx.pinned_plate(pins=0)
    seq = asm.meta["sequence"]
    assert seq["order"] == ["cap", "plate", "base"] and seq["precedence"]["plate"] == ["cap"]


def test_deterministic_registry_and_bad_params():
    assert set(NAMES) <= set(fx.BUILTIN)
    for name in NAMES:
        a, b = fx.builtin(name), fx.BUILTIN[name]()
        assert a.part_ids == b.part_ids and a.meta == b.meta
        for pa, pb in zip(a.parts, b.parts):
            assert np.array_equal(pa.mesh.vertices, pb.mesh.vertices) and np.array_equal(pa.mesh.faces, pb.mesh.faces)
    with pytest.raises(ValueError):
        fx.stack(layers=11)
    with pytest.raises(ValueError):
        fx.box_with_lid(pegs=7)
    with pytest.raises(ValueError):
        fx.pinned_plate(posts=2, pins=3)
    with pytest.raises(ValueError):
        fx.stack(clearance=0.0)
