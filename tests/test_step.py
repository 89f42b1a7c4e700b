"""STEP input (issue 8): ``load_assembly`` on STEP files read by OpenCASCADE (cascadio).

The reference is the generator of the files, ``tests/data/make_step_fixture.py``: its polyhedra
(whose corners are exactly the vertices OpenCASCADE's tessellation of planar faces keeps), its
placements, and the analytic volumes of its prisms.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from asmwarp.assembly import InputError, load_assembly
from asmwarp.cli import EXIT_BAD_INPUT, EXIT_OK, main

pytest.importorskip("cascadio")
from asmwarp.step_import import INSTALL_HINT, length_unit, load_step_assembly  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
spec = importlib.util.spec_from_file_location("make_step_fixture", DATA / "make_step_fixture.py")
gen = importlib.util.module_from_spec(spec)
# dataclasses look their module up by name while the class is made
sys.modules[spec.name] = gen
spec.loader.exec_module(gen)

ATOL_MM = 1e-4
"""Vertex and pose agreement [mm]: the GLB between OpenCASCADE and trimesh stores float32 metres."""
VOLUME_RTOL = 1e-6
"""Relative agreement of a part's volume with the analytic one [-] (float32 coordinates)."""


def _corners(solid) -> np.ndarray:
    """(N, 3) distinct corners of a generator polyhedron [its units]."""
    return np.unique(np.round(np.concatenate([loop for face in solid.faces for loop in face]), 9), axis=0)


def _same_points(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """Equal point sets, whatever the order."""
    assert a.shape == b.shape
    np.testing.assert_allclose(a[np.lexsort(np.round(a, 3).T)], b[np.lexsort(np.round(b, 3).T)], atol=atol)


def _polygon_area(radius: float, sides: int) -> float:
    return 0.5 * sides * radius**2 * math.sin(2.0 * math.pi / sides)


def _expected_poses() -> dict[str, np.ndarray]:
    """Part id -> world placement of the fixture, from the generator's tree."""
    root = gen.bolted_joint()
    out = {}
    for child, pose in root.children:
        if child.solids:
            out[child.name] = pose
        for k, (leaf, inner) in enumerate(child.children):
            out[leaf.name if k == 0 else f"{leaf.name}_{k + 1}"] = pose @ inner
    return out


def _write(tmp_path: Path, root, name: str = "variant.step", **kw) -> Path:
    path = tmp_path / name
    path.write_text(gen.step_text(root, file_name=name, **kw))
    return path


def _square(side: float = 10.0) -> np.ndarray:
    return np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])


@pytest.fixture(scope="module")
def joint():
    return load_assembly(gen.FIXTURE)


def test_fixture_is_what_the_generator_writes():
    assert gen.FIXTURE.read_text() == gen.step_text(gen.bolted_joint(), file_name=gen.FIXTURE.name)
    assert gen.FIXTURE.stat().st_size < 100_000


def test_parts_ids_and_provenance(joint):
    assert joint.part_ids == ["base", "bolt", "bolt_2", "bolt_3", "cover"]
    assert joint.name == "bolts" and joint.source == gen.FIXTURE
    assert joint.meta["units"] == "mm" and joint.meta["meters_per_unit"] == 1e-3
    assert joint.meta["units_source"] == "file"
    assert joint.meta["dropped"] == []
    assert all(p.mesh.is_watertight and p.source == gen.FIXTURE for p in joint.parts)


def test_poses_are_the_instance_placements(joint):
    expected = _expected_poses()
    for part in joint.parts:
        np.testing.assert_allclose(part.pose, expected[part.id], atol=ATOL_MM, err_msg=part.id)


def test_vertices_are_the_posed_solids_in_millimetres(joint):
    root = gen.bolted_joint()
    solids = {c.name: c.solids[0] for c, _ in root.children if c.solids}
    solids["bolt"] = root.children[2][0].children[0][0].solids[0]
    for part in joint.parts:
        local = _corners(solids[part.id.split("_")[0]])
        world = local @ part.pose[:3, :3].T + part.pose[:3, 3]
        _same_points(np.asarray(part.mesh.vertices), world, ATOL_MM)


def test_volumes_match_the_prisms(joint):
    hole = _polygon_area(gen.HOLE_RADIUS, gen.SEGMENTS)
    block = 4.0 * gen.BLOCK_HALF[0] * gen.BLOCK_HALF[1] - len(gen.HOLE_X) * hole
    bolt = (_polygon_area(gen.HEAD_RADIUS, 6) * gen.HEAD_HEIGHT
            + _polygon_area(gen.SHANK_RADIUS, gen.SEGMENTS) * gen.SHANK_LENGTH)
    expected = {"base": block * (gen.BASE_Z[1] - gen.BASE_Z[0]), "cover": block * gen.COVER_THICKNESS,
                "bolt": bolt, "bolt_2": bolt, "bolt_3": bolt}
    for part in joint.parts:
        np.testing.assert_allclose(part.mesh.volume, expected[part.id], rtol=VOLUME_RTOL, err_msg=part.id)


def _torn(mesh: trimesh.Trimesh, offset: float) -> trimesh.Trimesh:
    """``mesh`` with every face given its own copies of its vertices, each copy moved by up to
    ``offset`` [mesh units]: a tessellation whose faces no longer share their seams."""
    rng = np.random.default_rng(3)
    vertices = mesh.vertices[mesh.faces.reshape(-1)] + rng.uniform(-offset, offset, (3 * len(mesh.faces), 3))
    return trimesh.Trimesh(vertices, np.arange(3 * len(mesh.faces)).reshape(-1, 3), process=False)


def test_seams_a_tessellation_left_open_are_closed_and_reported(tmp_path, monkeypatch, joint):
    """Solids whose faces were tessellated apart (seam vertices 1e-7 of a part's size apart) load
    watertight by default, with the prisms' volumes, and ``meta["repaired"]`` names each one. A
    gap wider than the tolerance stays open and is refused without --allow-open."""
    import asmwarp.step_import as si

    assert joint.meta["repaired"] == []  # a watertight tessellation is left alone
    posed = si._posed
    monkeypatch.setattr(si, "_posed", lambda g, w, s: (lambda m, p: (_torn(m, 1e-7 * m.scale), p))(*posed(g, w, s)))
    torn = load_assembly(gen.FIXTURE)
    assert [r["product"] for r in torn.meta["repaired"]] == ["base", "cover", "bolt", "bolt", "bolt"]
    for record in torn.meta["repaired"]:
        # every face had its own three vertices: all but the solid's own corners merged away
        part = joint.parts[joint.part_ids.index(record["product"])]
        assert record["merged_vertices"] == 3 * len(part.mesh.faces) - len(part.mesh.vertices)
    from asmwarp.config import PlanConfig
    from asmwarp.disassembly import removal_plan

    plan = removal_plan(torn, [], planner="bfs", config=PlanConfig(), seed=0, device="cpu", time_s=0.0)
    assert plan["assembly"]["repaired"] == torn.meta["repaired"]  # the plan says what was repaired
    for part, whole in zip(torn.parts, joint.parts):
        assert part.mesh.is_watertight
        np.testing.assert_allclose(part.mesh.volume, whole.mesh.volume, rtol=VOLUME_RTOL, err_msg=part.id)
    monkeypatch.setattr(si, "_posed", lambda g, w, s: (lambda m, p: (_torn(m, 1e-2 * m.scale), p))(*posed(g, w, s)))
    with pytest.raises(InputError, match="is not watertight"):
        load_assembly(gen.FIXTURE)


def test_the_plan_keeps_the_files_unit_and_usd_export_uses_it(tmp_path, joint):
    """A STEP file in millimetres: the plan records 0.001 m per unit, and a USD stage exported
    from it without --meters-per-unit says so (a viewer shows the joint its real size); a value
    given by hand still wins."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    from asmwarp.config import PlanConfig
    from asmwarp.disassembly import removal_plan

    plan = removal_plan(joint, [], planner="bfs", config=PlanConfig(), seed=0, device="cpu", time_s=0.0)
    assert (plan["assembly"]["meters_per_unit"], plan["assembly"]["units"]) == (1e-3, "mm")
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    assert main(["export-usd", str(tmp_path / "plan.json"), "--out", str(tmp_path / "a.usda")]) == EXIT_OK
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "a.usda"))) == pytest.approx(1e-3)
    argv = ["export-usd", str(tmp_path / "plan.json"), "--out", str(tmp_path / "b.usda"), "--meters-per-unit", "0.0254"]
    assert main(argv) == EXIT_OK
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "b.usda"))) == pytest.approx(0.0254)
    # --units may not contradict the file: it is for inputs that name no unit
    assert main(["plan", str(gen.FIXTURE), "--units", "inch", "--out", str(tmp_path / "p.json")]) == EXIT_BAD_INPUT
    assert not (tmp_path / "p.json").exists()


def test_parts_overlapping_inside_a_subassembly_move_as_it(tmp_path):
    """A vendor's servo drawn as a body and a connector that overlap by half the connector, in a
    'servo' sub-assembly on a base: refused without the tree, planned with it (the two are one
    rigid body named 'servo', lifted off together), and the plan says why; valid under the
    strict check."""
    from asmwarp.check import check_plan
    from asmwarp.sequence import plan_assembly

    def box(x0, x1, y0, y1, z0, z1):
        return gen.prism(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), z0, z1)

    base = gen.Product("base", solids=[box(-40.0, 40.0, -40.0, 40.0, -10.0, 0.0)])
    body = gen.Product("body", solids=[box(-10.0, 10.0, -10.0, 10.0, 0.5, 10.5)])
    plug = gen.Product("plug", solids=[box(5.0, 15.0, -5.0, 5.0, 3.0, 8.0)])  # x 5..10 inside the body
    servo = gen.Product("servo", children=[(body, np.eye(4)), (plug, np.eye(4))])
    root = gen.Product("bench", children=[(base, np.eye(4)), (servo, np.eye(4))])
    path = _write(tmp_path, root, "servo.step")
    asm = load_assembly(path)
    assert asm.part_ids == ["base", "body", "plug"]
    plan = plan_assembly(asm, rng=np.random.default_rng(0), device="cpu", assemble=False)
    [group] = plan["sequence"]["rigid_groups"]
    assert (group["name"], group["parts"]) == ("servo", ["body", "plug"])
    assert group["why"].startswith("body and plug overlap by") and group["why"].endswith("inside servo")
    assert plan["status"] == "success" and [s["parts"] for s in plan["disassembly"]] == [["body", "plug"]]
    report = check_plan(plan, asm)
    assert report.valid, report.format()
    asm.meta.pop("product_tree")  # the same solids with no tree: nothing says they belong together
    with pytest.raises(InputError, match="'body' and 'plug' overlap by"):
        plan_assembly(asm, rng=np.random.default_rng(0), device="cpu", assemble=False)


def test_close_seams_against_a_box():
    from asmwarp.assembly import close_seams

    box = trimesh.creation.box()
    torn = _torn(box, 1e-7)
    assert not torn.is_watertight
    closed, merged = close_seams(torn, 1e-5)
    assert closed.is_watertight and merged == 3 * len(box.faces) - 8
    assert closed.volume == pytest.approx(1.0, abs=1e-6)
    holed = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)  # a real hole: left alone
    assert close_seams(holed, 1e-5) == (holed, 0)
    wide = _torn(box, 1e-3)  # seams farther apart than the tolerance: left alone
    assert close_seams(wide, 1e-5) == (wide, 0)


def test_product_tree_is_recorded(joint):
    (root,) = joint.meta["product_tree"]
    assert root["name"] == "joint"
    base, cover, bolt_set = root["children"]
    assert (base["product"], base["parts"]) == ("base", ["base"])
    assert (cover["product"], cover["parts"]) == ("cover", ["cover"])
    assert bolt_set["name"] == "bolt_set:1" and "product" not in bolt_set
    assert [(c["name"], c["product"], c["parts"]) for c in bolt_set["children"]] == [
        ("bolt:1", "bolt", ["bolt"]), ("bolt:2", "bolt", ["bolt_2"]), ("bolt:3", "bolt", ["bolt_3"])]


@pytest.mark.parametrize("units", ["inch", "m"])
def test_coordinates_stay_in_the_file_units(tmp_path, joint, units):
    factor = 1e-3 / gen.METERS_PER_UNIT[units]
    asm = load_step_assembly(_write(tmp_path, gen.bolted_joint(), units=units, scale=factor))
    assert asm.meta["units"] == units
    np.testing.assert_allclose(asm.meta["meters_per_unit"], gen.METERS_PER_UNIT[units])
    for a, b in zip(asm.parts, joint.parts):
        np.testing.assert_allclose(a.mesh.bounds, b.mesh.bounds * factor, atol=ATOL_MM * factor)
        np.testing.assert_allclose(a.pose[:3, 3], b.pose[:3, 3] * factor, atol=ATOL_MM * factor)


def test_length_unit_reference():
    assert length_unit(gen.step_text(gen.bolted_joint(), units="inch")) == ("inch", pytest.approx(0.0254))
    assert length_unit(gen.step_text(gen.bolted_joint(), units="m")) == ("m", 1.0)
    assert length_unit("ISO-10303-21;\nDATA;\nENDSEC;\n") is None


def test_several_solids_of_one_product_are_parts(tmp_path):
    pair = gen.Product("plate", solids=[gen.prism(_square(), 0.0, 1.0), gen.prism(_square() + 20.0, 0.0, 2.0)])
    asm = load_assembly(_write(tmp_path, pair, "pair.stp"))
    assert asm.part_ids == ["plate", "plate_2"]
    np.testing.assert_allclose(sorted(p.mesh.volume for p in asm.parts), [100.0, 200.0], rtol=VOLUME_RTOL)


def test_empty_and_degenerate_leaves_are_dropped_and_reported(tmp_path):
    root = gen.bolted_joint()
    root.children += [(gen.Product("empty"), np.eye(4)),
                      (gen.Product("flat", solids=[gen.prism(_square(), 0.0, 1e-9)]), np.eye(4))]
    path = _write(tmp_path, root, "junk.step")
    asm = load_assembly(path)
    assert asm.part_ids == ["base", "bolt", "bolt_2", "bolt_3", "cover"]
    dropped = {d["instance"]: d for d in asm.meta["dropped"]}
    assert set(dropped) == {"joint/empty:1", "joint/flat:1"}
    assert dropped["joint/empty:1"]["product"] is None and "no geometry" in dropped["joint/empty:1"]["reason"]
    assert dropped["joint/flat:1"]["product"] == "flat" and "degenerate" in dropped["joint/flat:1"]["reason"]
    flat = asm.meta["product_tree"][0]["children"][-1]
    assert (flat["product"], flat["parts"]) == ("flat", [])

    from asmwarp.config import PrepareConfig
    from asmwarp.prepare import prepare

    report = prepare(path, tmp_path / "prepared", PrepareConfig(check_overlap=False, subdivide=False))
    text = report.format()
    assert "product tree:" in text and "bolt:2 [bolt] -> bolt_2" in text
    assert "dropped on reading: joint/flat:1 [flat]: mesh is degenerate" in text
    assert report.to_dict()["dropped"] == asm.meta["dropped"]


def test_step_files_in_a_folder_are_not_parts(tmp_path, joint):
    folder = tmp_path / "parts"
    joint.save(folder)
    (folder / "source.step").write_bytes(gen.FIXTURE.read_bytes())
    assert load_assembly(folder).part_ids == joint.part_ids


@pytest.mark.parametrize(("text", "reason"), [
    ("this is not a STEP file", "cannot be read as STEP"),
    ("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\nENDSEC;\nEND-ISO-10303-21;\n", "cannot be read as STEP"),
    (None, "has no solids"),
    ("one", "has 1 solid(s); an assembly needs at least 2"),
])
def test_bad_step_is_an_input_error(tmp_path, text, reason):
    path = tmp_path / "bad.step"
    if text is None:
        text = gen.step_text(gen.Product("top", children=[(gen.Product("empty"), np.eye(4))]))
    elif text == "one":
        text = gen.step_text(gen.Product("single", solids=[gen.prism(_square(), 0.0, 1.0)]))
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(reason)) as err:
        load_assembly(path)
    assert err.value.path == str(path)


def test_missing_cascadio_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "cascadio", None)
    with pytest.raises(InputError, match=re.escape(INSTALL_HINT)) as err:
        load_assembly(gen.FIXTURE)
    assert err.value.path == str(gen.FIXTURE)


def test_cli_reads_step(tmp_path, capsys):
    out = tmp_path / "exploded.png"
    assert main(["render", str(gen.FIXTURE), "--out", str(out), "--device", "cpu"]) == EXIT_OK
    assert out.is_file() and "5 parts" in capsys.readouterr().out
    bad = tmp_path / "bad.stp"
    bad.write_text("garbage")
    assert main(["simulate", str(bad), "--part", "bolt", "--device", "cpu"]) == EXIT_BAD_INPUT
    assert f"{bad}: cannot be read as STEP" in capsys.readouterr().err


def test_a_mirroring_placement_keeps_the_solid_outward():
    from asmwarp.step_import import _posed

    box = trimesh.creation.box((1.0, 2.0, 3.0))
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    mesh, pose = _posed(box, mirror, 10.0)
    np.testing.assert_allclose(mesh.volume, 6000.0)
    np.testing.assert_allclose(pose, mirror)


def test_generic_solid_names_take_the_enclosing_product_name(tmp_path):
    # build123d writes each named product as a wrapper around a child product called 'SOLID'
    def wrapped(name: str, z0: float) -> gen.Product:
        return gen.Product(name, children=[(gen.Product("SOLID", solids=[gen.prism(_square(), z0, z0 + 1.0)]),
                                            np.eye(4))])

    root = gen.Product("kit", children=[(wrapped("Top Plate", 2.0), np.eye(4)), (wrapped("Base", 0.0), np.eye(4))])
    asm = load_assembly(_write(tmp_path, root, "kit.step"))
    assert asm.part_ids == ["Base", "Top Plate"]
    np.testing.assert_allclose(asm.parts[asm.index("Top Plate")].mesh.bounds[:, 2], [2.0, 3.0], atol=ATOL_MM)
