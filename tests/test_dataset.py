"""The generated dataset (asmwarp.dataset): every category's parts are watertight and apart,
generation is deterministic and resumable, truth.json is consistent, and its ground truth holds
geometrically (the known removals are free, screws and puzzles cannot come out by translation).

Geometry is checked on the files as written, with exact manifold3d intersections of the parts,
independent of the simulator. The one planning run checks that prog-queue's order respects the
truth's precedence.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import manifold3d as mf
import numpy as np
import pytest
import trimesh

from asmwarp import dataset as ds
from asmwarp import dataset_recipes as dr
from asmwarp import dataset_verify as dv
from asmwarp.assembly import InputError, load_assembly
from asmwarp.config import config_to_dict
from asmwarp.fixtures import apply_path_pose
from asmwarp.prepare import subdivide

from test_fixtures import Pair

COUNTS = {"two-part": 6, "rotational": 5, "multi-part": 7}
"""Items generated per kind: one of every family (the multi-part flange of the small class,
item 9, and the lattices, items 7 and 8, are built on their own, to spare the items before them
and to keep the lattices small)."""
SMALL_FLANGE = 9
"""Index of the first small bolted flange in the multi-part round-robin."""
LATTICES = (7, 8)
"""Indices of the first medium and large beam lattices in the multi-part round-robin."""
FEW_PARTS = ds.DatasetConfig(medium_parts=(10, 13), large_parts=(13, 17))
"""Part counts that build ``LATTICES`` small enough for the pairwise checks below (their family's
geometry at 11-16 parts rather than up to 80)."""
SEED = 1
"""A seed whose first multi-part item, planned below, is a 3-part stack."""
EMPTY = 1e-9
"""Largest intersection volume counted as none (manifold3d's output is exactly empty) [unit^3]."""
PATH_STEPS = 16
"""Poses sampled along a known removal [-]."""
BLOCKING_CLEARANCES = 5
"""A straight push of this many clearances along a screw's axis must collide on the way [-]."""
GAP_TOLERANCE = 1e-3
"""Relative agreement of a two-part item's measured gap with truth.json's clearance [-]."""
CLEARANCE_SLACK = 0.15
"""How far a written clearance may stray outside the drawn range after the builder's
corrections [fraction]."""


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    for kind, count in COUNTS.items():
        ds.generate_dataset(root, kind=kind, count=count, seed=SEED)
    ds.write_item(ds.build_item("multi-part", SMALL_FLANGE, SEED), root / "multi-part")
    for index in LATTICES:
        ds.write_item(ds.build_item("multi-part", index, SEED, FEW_PARTS), root / "multi-part")
    return root


def items(root: Path) -> list[Path]:
    return sorted(p for kind in ds.KINDS for p in (root / kind).iterdir() if not p.name.startswith("."))


@lru_cache(maxsize=None)
def meshes(folder: Path) -> dict[str, trimesh.Trimesh]:
    return {f.stem: trimesh.load(f, process=True) for f in sorted(folder.glob("*.obj"))}


def solid(mesh: trimesh.Trimesh) -> mf.Manifold:
    s = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                            tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    assert s.status() == mf.Error.NoError
    return s


def moved(s: mf.Manifold, pose: np.ndarray) -> mf.Manifold:
    return s.transform(pose[:3].tolist())


def common(a: mf.Manifold, b: mf.Manifold) -> float:
    return float((a ^ b).volume())


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def hulls_apart(a: trimesh.Trimesh, others: list[trimesh.Trimesh]) -> bool:
    manager = trimesh.collision.CollisionManager()
    for k, o in enumerate(others):
        manager.add_object(str(k), o.convex_hull)
    return not manager.in_collision_single(a.convex_hull)


# ---------------------------------------------------------------------------------------------
# geometry of every item
# ---------------------------------------------------------------------------------------------


def test_every_family_is_generated(out):
    seen = {(t["kind"], t["category"], t["family"]) for t in map(ds.read_truth, items(out))}
    expected = {(k, r.category, r.family) for k, cats in dr.RECIPES.items() for fams in cats.values() for r in fams}
    assert seen == expected


def test_parts_are_watertight_subdivided_and_in_the_box(out):
    config = ds.DatasetConfig()
    for folder in items(out):
        parts = meshes(folder)
        for pid, m in parts.items():
            assert m.is_watertight and m.is_winding_consistent and m.volume > 0, (folder.name, pid)
            assert m.edges_unique_length.max() <= config.max_edge + dv.EDGE_TOLERANCE, (folder.name, pid)
            assert np.abs(m.bounds).max() <= config.box_size / 2 + dv.EDGE_TOLERANCE, (folder.name, pid)
        lo = np.min([m.bounds[0] for m in parts.values()], axis=0)
        hi = np.max([m.bounds[1] for m in parts.values()], axis=0)
        assert math.isclose(float(np.max(hi - lo)), config.box_size, rel_tol=1e-6), folder.name  # normalised
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=dv.EDGE_TOLERANCE)


def test_parts_share_no_volume(out):
    """No two parts overlap at all, so well within the adaptive threshold (App. B.1)."""
    for folder in items(out):
        ids = sorted(meshes(folder))
        parts = [meshes(folder)[p] for p in ids]
        solids = [solid(m) for m in parts]
        for i in range(len(parts)):
            for j in range(i + 1, len(parts)):
                a, b = parts[i].bounds, parts[j].bounds
                if np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]):
                    assert common(solids[i], solids[j]) <= EMPTY, (folder.name, ids[i], ids[j])


def test_two_part_gaps_match_the_clearance(out):
    for folder in items(out):
        truth = ds.read_truth(folder)
        if len(truth["parts"]) != 2:
            continue
        a, b = (meshes(folder)[p] for p in truth["parts"])
        gap = Pair(a, b, samples=10).distance()
        assert gap == pytest.approx(truth["clearance"], rel=GAP_TOLERANCE), folder.name


def test_a_generated_item_loads_with_its_truth(out):
    folder = out / "two-part" / ds.item_name("two-part", 0)
    asm = load_assembly(folder)
    truth = ds.read_truth(folder)
    assert asm.part_ids == truth["parts"] == ["block", "peg"]
    assert ds.verify_item(folder)["max_overlap"] == 0.0


# ---------------------------------------------------------------------------------------------
# truth.json
# ---------------------------------------------------------------------------------------------


def test_truth_is_consistent(out):
    for folder in items(out):
        truth = ds.read_truth(folder)
        ds.check_truth(truth)
        kind = folder.parent.name
        config = FEW_PARTS if kind == "multi-part" and truth["index"] in LATTICES else ds.DatasetConfig()
        classes = {"small": config.small_parts, "medium": config.medium_parts, "large": config.large_parts}
        assert truth["kind"] == kind and folder.name == ds.item_name(kind, truth["index"])
        assert truth["seed"] == SEED and truth["config"] == json.loads(json.dumps(config_to_dict(config)))
        assert truth["parts"] == sorted(meshes(folder))
        assert truth["removal"]["part"] == truth["removal_order"][0]
        assert truth["rotation"] == truth["needs_rotation"]
        count = len(truth["parts"])
        if kind == "multi-part":
            lo, hi = classes[truth["category"]]
            assert lo <= count <= hi, (folder.name, count)
        else:
            assert count == 2 and sorted(truth["removable_first"]) == truth["parts"]
        # rotational items need rotation, the others do not
        assert truth["needs_rotation"] == (kind == "rotational"), folder.name
        lo, hi = config.clearance
        assert lo * (1 - CLEARANCE_SLACK) <= truth["clearance"] <= hi * (1 + CLEARANCE_SLACK), folder.name
        rot = np.asarray(truth["transform"]["rotation"])
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert truth["transform"]["scale"] > 0


def test_check_truth_rejects_a_broken_order(out):
    truth = ds.read_truth(out / "multi-part" / ds.item_name("multi-part", 0))  # a stack: top down
    truth["removal_order"] = truth["removal_order"][-2::-1] + [truth["base"]]
    with pytest.raises(ValueError, match="blocks it"):
        ds.check_truth(truth)


def test_read_truth(tmp_path):
    assert ds.read_truth(tmp_path) is None
    (tmp_path / ds.TRUTH_FILE).write_text("[1, 2]")
    with pytest.raises(InputError):
        ds.read_truth(tmp_path)


# ---------------------------------------------------------------------------------------------
# the ground truth holds
# ---------------------------------------------------------------------------------------------


def test_known_removals_are_free_and_end_apart(out):
    for folder in items(out):
        truth = ds.read_truth(folder)
        if len(truth["parts"]) != 2:
            continue
        removal = truth["removal"]
        part, base = removal["part"], truth["base"]
        mover, fixed = solid(meshes(folder)[part]), solid(meshes(folder)[base])
        for s in np.linspace(0.0, 1.0, PATH_STEPS):
            assert common(moved(mover, apply_path_pose(removal, s)), fixed) <= EMPTY, (folder.name, s)
        end = meshes(folder)[part].copy()
        end.apply_transform(apply_path_pose(removal, 1.0))
        assert hulls_apart(end, [meshes(folder)[base]]), folder.name


def test_screws_and_puzzles_cannot_be_pushed_straight_out(out):
    """A pure translation of a few clearances along the removal direction collides: the rotation
    is really needed (a twisted thread or a turned bit holds the part)."""
    checked = 0
    for folder in sorted((out / "rotational").iterdir()):
        truth = ds.read_truth(folder)
        if truth["category"] not in ("screw", "puzzle"):
            continue
        removal = truth["removal"]
        mover, fixed = solid(meshes(folder)[removal["part"]]), solid(meshes(folder)[truth["base"]])
        push = BLOCKING_CLEARANCES * truth["clearance"] * np.asarray(removal["direction"])
        # along the way, not only at its end: a two-start thread repeats after half a lead
        assert any(common(mover.translate(tuple(s * push)), fixed) > EMPTY
                   for s in np.linspace(0.0, 1.0, PATH_STEPS)[1:]), folder.name
        # the known motion over the same rise is free
        rise = float(np.dot(apply_path_pose(removal, 1.0)[:3, 3], removal["direction"]))
        if truth["generator"] == "bolt_and_nut":
            assert common(moved(mover, apply_path_pose(removal, np.linalg.norm(push) / rise)), fixed) <= EMPTY
        checked += 1
    assert checked == 4


@pytest.mark.parametrize("index", [6, SMALL_FLANGE, LATTICES[0]])  # a pinned plate, a bolted flange, a lattice
def test_multi_part_order_removes_every_part(out, index):
    folder = out / "multi-part" / ds.item_name("multi-part", index)
    truth = ds.read_truth(folder)
    parts = meshes(folder)
    present = set(truth["parts"])
    for part in truth["removal_order"][:-1]:
        present.discard(part)
        others = [parts[p] for p in sorted(present)]
        rest = mf.Manifold.batch_boolean([solid(m) for m in others], mf.OpType.Add)
        step = np.asarray(truth["directions"][part]) * truth["travel"][part]
        for s in np.linspace(0.0, 1.0, PATH_STEPS):
            assert common(solid(parts[part]).translate(tuple(s * step)), rest) <= EMPTY, (folder.name, part, s)
        end = parts[part].copy()
        end.apply_translation(step)
        assert hulls_apart(end, others), (folder.name, part)


# ---------------------------------------------------------------------------------------------
# determinism, resuming, checks
# ---------------------------------------------------------------------------------------------


def test_same_seed_same_bytes_other_seed_other_bytes(out, tmp_path):
    for kind, count in (("two-part", COUNTS["two-part"]), ("rotational", 2)):
        ds.generate_dataset(tmp_path / "again", kind=kind, count=count, seed=SEED)
    again = tree(tmp_path / "again")
    first = {k: v for k, v in tree(out).items() if k in again}
    assert len(first) == len(again) and first == again
    ds.generate_dataset(tmp_path / "other", kind="two-part", count=COUNTS["two-part"], seed=SEED + 1)
    other = tree(tmp_path / "other")
    assert other.keys() == {k for k in again if k.startswith("two-part")}
    assert all(other[k] != again[k] for k in other)


def test_resume_keeps_complete_items_and_clears_leftovers(out, tmp_path):
    root = tmp_path / "resume"
    ds.generate_dataset(root, kind="two-part", count=2, seed=SEED)
    stamps = {p: p.stat().st_mtime_ns for p in (root / "two-part").rglob("*")}
    leftover = root / "two-part" / f".{ds.item_name('two-part', 2)}.deadbeef{ds.TEMP_SUFFIX}"
    leftover.mkdir()
    (leftover / "peg.obj").write_text("v 0 0 0\n")  # a half-written item of a killed run
    folders = ds.generate_dataset(root, kind="two-part", count=3, seed=SEED)
    assert [f.name for f in folders] == [ds.item_name("two-part", i) for i in range(3)]
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # not rewritten
    assert not leftover.exists()
    assert sorted(p.name for p in (root / "two-part").iterdir()) == [f.name for f in folders]
    assert tree(folders[2]) == {k.split("/", 1)[1]: v for k, v in tree(out / "two-part").items()
                                if k.startswith(folders[2].name + "/")}
    with pytest.raises(InputError, match="seed"):
        ds.generate_dataset(root, kind="two-part", count=1, seed=SEED + 1)
    (folders[0] / ds.TRUTH_FILE).unlink()
    with pytest.raises(InputError, match="truth.json"):
        ds.generate_dataset(root, kind="two-part", count=1, seed=SEED)


def test_overlapping_parts_are_refused(tmp_path):
    a = trimesh.creation.box((1.0, 1.0, 1.0))
    b = a.copy()
    b.apply_translation((0.95, 0.0, 0.0))
    assert dv.overlap_depth(a, b) == pytest.approx(0.05, abs=1e-3)
    b.apply_translation((0.1, 0.0, 0.0))
    assert dv.overlap_depth(a, b) == 0.0
    for pid, shift in (("a", 0.0), ("b", 0.98)):  # 0.02 deep: over the 0.01 threshold
        m = subdivide(a, ds.DatasetConfig().max_edge)
        m.apply_translation((shift, 0.0, 0.0))
        (tmp_path / f"{pid}.obj").write_bytes(ds.obj_bytes(m))
    with pytest.raises(dv.DatasetError, match="interpenetrate"):
        ds.verify_item(tmp_path)


def test_cli_generates_and_refuses_bad_counts(out, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    ds.add_dataset_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["dataset", "generate", str(out), "--kind", "two-part", "--count", "1", "--seed", str(SEED)])
    assert args.func(args) == 0
    assert "kept" in capsys.readouterr().out
    args = parser.parse_args(["dataset", "generate", str(out), "--kind", "two-part", "--count", "0"])
    with pytest.raises(InputError):
        args.func(args)


# ---------------------------------------------------------------------------------------------
# planning (one run)
# ---------------------------------------------------------------------------------------------


def test_prog_queue_respects_the_truth(out, device):
    from asmwarp.config import SequenceConfig
    from asmwarp.sequence import plan_sequence

    folder = out / "multi-part" / ds.item_name("multi-part", 0)  # a small stack
    truth = ds.read_truth(folder)
    asm = load_assembly(folder)
    result = plan_sequence(asm, rng=np.random.default_rng(0), device=device,
                           seq=SequenceConfig(path_time=60.0, sequence_time=300.0))
    assert result.status == "success", result.reasons
    assert result.order[0] in truth["removable_first"]
    position = {p: k for k, p in enumerate(result.order)}
    for part, before in truth["precedence"].items():
        assert all(position[b] < position[part] for b in before), (part, result.order)
