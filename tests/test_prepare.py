"""prepare(): the Appendix B.1 pipeline, its report, its output folder and its failures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from asmwarp.assembly import InputError, load_assembly
from asmwarp.config import PrepareConfig
from asmwarp.overlap import overlap_fractions
from asmwarp.prepare import (
    REPORT_FILE,
    STEPS,
    hull_contacts,
    prepare,
)

# --- fixture: a 3-part assembly plus one part for each thing the pipeline removes ---------
#
# base   4 x 4 x 1 plate, z in [0, 1]
# block  2 x 2 x 2 block on the base with a through hole of radius 0.55
# peg    cylinder of radius 0.5 standing on the base inside the hole, sticking out of the block
# and the parts to be removed:
# block_copy  the block again (duplicate)
# intruder    0.8-cube half sunk into the base (50% of its volume overlaps)
# plate       0.9 x 0.9 x 0.02 sheet lying on the base (thin: 0.02 < 1% of the 12.5 scale)
# floating    unit cube far away on the +x side (not connected)
# open        unit cube on the base with its top face removed (not watertight)

KEPT = ["base", "block", "peg"]
EXPECTED_DROPS = {
    "block_copy": "duplicate of block",
    "floating": "not connected",
    "intruder": "overlap",
    "open": "not watertight",
    "plate": "thin",
}


def box(center, extents) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(center)
    return mesh


def block_with_hole() -> trimesh.Trimesh:
    hole = trimesh.creation.cylinder(radius=0.55, height=3.0, sections=32)
    mesh = trimesh.boolean.difference([box((0, 0, 0), (2, 2, 2)), hole], engine="manifold")
    mesh.apply_translation((0, 0, 2))
    return mesh


def open_cube(center) -> trimesh.Trimesh:
    mesh = box(center, (1, 1, 1))
    mesh.update_faces(mesh.face_normals[:, 2] < 0.5)
    return mesh


def parts() -> dict[str, trimesh.Trimesh]:
    peg = trimesh.creation.cylinder(radius=0.5, height=2.5, sections=32)
    peg.apply_translation((0, 0, 1 + 1.25))
    return {
        "base": box((0, 0, 0.5), (4, 4, 1)),
        "block": block_with_hole(),
        "peg": peg,
        "block_copy": block_with_hole(),
        "intruder": box((1.5, 1.5, 1.0), (0.8, 0.8, 1.0)),
        "plate": box((-1.5, -1.5, 1.01), (0.9, 0.9, 0.02)),
        "floating": box((10, 0, 0.5), (1, 1, 1)),
        "open": open_cube((1.5, -1.5, 1.5)),
    }


def write_folder(folder, meshes: dict[str, trimesh.Trimesh]):
    folder.mkdir(parents=True, exist_ok=True)
    for pid, mesh in meshes.items():
        mesh.export(folder / f"{pid}.obj")
    return folder


@pytest.fixture(scope="module")
def messy(tmp_path_factory):
    return write_folder(tmp_path_factory.mktemp("messy") / "asm", parts())


@pytest.fixture(scope="module")
def default_run(messy, tmp_path_factory):
    dst = tmp_path_factory.mktemp("out") / "clean"
    return prepare(messy, dst), dst


def assembly_bounds(meshes) -> np.ndarray:
    b = np.array([m.bounds for m in meshes])
    return np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def assert_drops(report, expected: dict[str, str]):
    assert report.dropped.keys() == expected.keys()
    for pid, fragment in expected.items():
        assert fragment in report.dropped[pid], (pid, report.dropped[pid])


# --- the default pipeline -----------------------------------------------------------------


def test_drops_exactly_the_bad_parts(default_run):
    report, _ = default_run
    assert report.kept_ids == KEPT
    assert_drops(report, EXPECTED_DROPS)
    assert report.steps == {name: True for name in STEPS}
    for row in report.parts:
        assert row.kept == (row.reason is None)
        assert row.faces_before > 0
        assert (row.faces_after is not None) == row.kept


def test_output_is_normalised_subdivided_and_watertight(default_run):
    report, dst = default_run
    assert sorted(p.name for p in dst.iterdir()) == sorted([f"{pid}.obj" for pid in KEPT] + [REPORT_FILE])
    out = load_assembly(dst)  # the output is a valid assembly folder (prepare.json is ignored)
    assert out.part_ids == KEPT
    bounds = assembly_bounds(out.meshes)
    assert np.max(bounds[1] - bounds[0]) == pytest.approx(10.0, abs=1e-6)
    np.testing.assert_allclose((bounds[0] + bounds[1]) / 2, 0.0, atol=1e-6)
    for part, row in zip(out.parts, (r for r in report.parts if r.kept)):
        assert part.mesh.is_watertight, part.id
        assert part.mesh.edges_unique_length.max() <= 0.5 + 1e-9, part.id
        assert len(part.mesh.faces) == row.faces_after
        assert row.faces_after > row.faces_before


def test_scale_and_translation_map_input_to_output(default_run, messy):
    report, dst = default_run
    src = load_assembly(messy, allow_open=True)
    # The kept parts span base x/y in [-2, 2] and z in [0, 3.5] (the peg top): scale 10 / 4.
    assert report.scale == pytest.approx(2.5)
    np.testing.assert_allclose(report.translation, [0.0, 0.0, -2.5 * 1.75], atol=1e-12)
    out = load_assembly(dst)
    for pid in KEPT:
        expected = report.scale * src.parts[src.index(pid)].mesh.bounds + report.translation
        np.testing.assert_allclose(out.parts[out.index(pid)].mesh.bounds, expected, atol=1e-6)
    # Subdivision only adds vertices: volumes scale with scale**3.
    for pid in KEPT:
        volume_in = src.parts[src.index(pid)].mesh.volume
        assert out.parts[out.index(pid)].mesh.volume == pytest.approx(volume_in * report.scale**3, rel=1e-6)


def test_report_file_and_format(default_run):
    report, dst = default_run
    written = json.loads((dst / REPORT_FILE).read_text())
    assert written == json.loads(json.dumps(report.to_dict()))
    assert written["schema"] == "asmwarp.prepare/1"
    assert [p["id"] for p in written["parts"] if p["kept"]] == KEPT
    assert written["config"]["overlap_fraction"] == 0.10
    text = report.format()
    for row in report.parts:
        line = next(line for line in text.splitlines() if line.startswith(row.id + " "))
        assert ("yes" if row.kept else "no") in line
        if row.reason:
            assert row.reason in line
    assert "kept 3 of 8 parts" in text


# --- each step can be switched off ----------------------------------------------------------


def run(src, tmp_path, **config):
    return prepare(src, tmp_path / "out", PrepareConfig(**config))


def test_allow_open_keeps_open_parts(messy, tmp_path):
    report = prepare(messy, tmp_path / "out", allow_open=True)
    assert "open" in report.kept_ids
    assert not report.steps["watertight"]
    assert_drops(report, {k: v for k, v in EXPECTED_DROPS.items() if k != "open"})
    out = load_assembly(tmp_path / "out", allow_open=True)
    assert not out.parts[out.index("open")].mesh.is_watertight


def test_watertight_check_off_refuses_open_parts(messy, tmp_path):
    with pytest.raises(InputError) as excinfo:
        run(messy, tmp_path, check_watertight=False)
    assert "open.obj" in excinfo.value.path
    assert "not watertight" in excinfo.value.reason
    assert not (tmp_path / "out").exists()
    report = prepare(messy, tmp_path / "out", PrepareConfig(check_watertight=False), allow_open=True)
    assert "open" in report.kept_ids


def test_duplicates_off_leaves_the_copy_to_the_overlap_step(messy, tmp_path):
    report = run(messy, tmp_path, remove_duplicates=False)
    assert not report.steps["duplicates"]
    assert_drops(report, {**EXPECTED_DROPS, "block_copy": "overlap: 100.0% of its volume"})


def test_overlap_off(messy, tmp_path):
    report = run(messy, tmp_path, check_overlap=False)
    assert report.kept_ids == sorted(KEPT + ["intruder"])
    assert_drops(report, {k: v for k, v in EXPECTED_DROPS.items() if k != "intruder"})


def test_thin_off(messy, tmp_path):
    report = run(messy, tmp_path, check_thin=False)
    assert report.kept_ids == sorted(KEPT + ["plate"])  # the plate touches the base


def test_connected_off(messy, tmp_path):
    report = run(messy, tmp_path, keep_connected=False)
    assert report.kept_ids == sorted(KEPT + ["floating"])
    out = load_assembly(tmp_path / "out")
    bounds = assembly_bounds(out.meshes)
    assert bounds[1, 0] - bounds[0, 0] == pytest.approx(10.0, abs=1e-6)  # x now spans to 10.5


def test_normalize_and_subdivide_off(messy, tmp_path):
    report = run(messy, tmp_path, normalize=False, subdivide=False)
    assert report.scale == 1.0
    np.testing.assert_array_equal(report.translation, np.zeros(3))
    src = load_assembly(messy, allow_open=True)
    out = load_assembly(tmp_path / "out")
    for pid, row in zip(KEPT, (r for r in report.parts if r.kept)):
        assert row.faces_after == row.faces_before
        expected = src.parts[src.index(pid)].mesh.bounds
        np.testing.assert_allclose(out.parts[out.index(pid)].mesh.bounds, expected, atol=1e-6)


def test_subdivide_without_normalize_uses_input_units(messy, tmp_path):
    run(messy, tmp_path, normalize=False)
    for mesh in load_assembly(tmp_path / "out").meshes:
        assert mesh.edges_unique_length.max() <= 0.5 + 1e-9
        assert mesh.is_watertight


def test_all_steps_off_keeps_everything(messy, tmp_path):
    off = {
        "check_watertight": False,
        "remove_duplicates": False,
        "check_overlap": False,
        "check_thin": False,
        "keep_connected": False,
        "normalize": False,
        "subdivide": False,
    }
    report = prepare(messy, tmp_path / "out", PrepareConfig(**off), allow_open=True)
    assert report.dropped == {}
    assert report.steps == {name: False for name in STEPS}
    assert len(list((tmp_path / "out").glob("*.obj"))) == 8


# --- the output folder ------------------------------------------------------------------------


def test_refuses_a_non_empty_destination_and_writes_nothing(messy, tmp_path):
    dst = tmp_path / "out"
    dst.mkdir()
    (dst / "keep.txt").write_text("precious")
    with pytest.raises(InputError) as excinfo:
        prepare(messy, dst)
    assert excinfo.value.path == str(dst)
    assert excinfo.value.reason == "already exists and is not empty"
    assert [p.name for p in dst.iterdir()] == ["keep.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_accepts_an_empty_destination(messy, tmp_path):
    dst = tmp_path / "out"
    dst.mkdir()
    report = prepare(messy, dst)
    assert report.kept_ids == KEPT
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_failure_leaves_no_destination(tmp_path):
    src = write_folder(tmp_path / "src", {"a": open_cube((0, 0, 0)), "b": open_cube((1, 0, 0))})
    with pytest.raises(InputError) as excinfo:
        prepare(src, tmp_path / "out")
    assert excinfo.value.path == str(src)
    assert "only 0 part(s) left" in excinfo.value.reason
    assert "a: not watertight" in excinfo.value.reason
    assert "b: not watertight" in excinfo.value.reason
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]


def test_one_part_left_is_an_error(tmp_path):
    src = write_folder(tmp_path / "src", {"big": box((0, 0, 0), (2, 2, 2)), "far": box((9, 0, 0), (1, 1, 1))})
    with pytest.raises(InputError) as excinfo:
        prepare(src, tmp_path / "out")
    assert "only 1 part(s) left" in excinfo.value.reason
    assert "far: not connected" in excinfo.value.reason  # the larger group (by volume) stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]


def test_bad_input_is_reported_by_file(tmp_path):
    with pytest.raises(InputError) as excinfo:
        prepare(tmp_path / "missing", tmp_path / "out")
    assert excinfo.value.reason == "does not exist"
    src = write_folder(tmp_path / "src", {"a": box((0, 0, 0), (1, 1, 1))})
    with pytest.raises(InputError) as excinfo:
        prepare(src, tmp_path / "out")
    assert "has 1 part(s)" in excinfo.value.reason
    (src / "b.stl").write_bytes(np.random.default_rng(1).bytes(500))
    with pytest.raises(InputError) as excinfo:
        prepare(src, tmp_path / "out")
    assert excinfo.value.path.endswith("b.stl")
    assert not (tmp_path / "out").exists()


# --- helpers ----------------------------------------------------------------------------------


def test_overlap_fractions_closed_form():
    # a: [0, 2] x [0, 1] x [0, 1] (volume 2); b: [1.5, 2.5] x [0, 1] x [0, 1] (volume 1).
    # The shared volume is 0.5: a quarter of a, half of b. c is far away.
    a = trimesh.creation.box(bounds=[[0, 0, 0], [2, 1, 1]])
    b = trimesh.creation.box(bounds=[[1.5, 0, 0], [2.5, 1, 1]])
    c = trimesh.creation.box(bounds=[[5, 5, 5], [6, 6, 6]])
    samples = 4000
    fractions = overlap_fractions([a, b, c], samples, np.random.default_rng(0))
    expected = np.array([[0, 0.25, 0], [0.5, 0, 0], [0, 0, 0]])
    # five standard errors of a binomial proportion
    tolerance = 5 * math.sqrt(0.5 * 0.5 / samples)
    np.testing.assert_allclose(fractions, expected, atol=tolerance)
    again = overlap_fractions([a, b, c], samples, np.random.default_rng(0))
    np.testing.assert_array_equal(fractions, again)


def test_overlap_fractions_of_a_rotated_part():
    # A cube rotated 45 degrees about z, centred on a face of a big box: half of it is inside.
    big = trimesh.creation.box(bounds=[[-5, -5, -5], [5, 5, 0]])
    cube = trimesh.creation.box(extents=(1, 1, 1))
    cube.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 4, [0, 0, 1]))
    samples = 4000
    fractions = overlap_fractions([cube, big], samples, np.random.default_rng(3))
    assert fractions[0, 1] == pytest.approx(0.5, abs=5 * math.sqrt(0.25 / samples))


def test_hull_contacts_touching_containment_and_gaps():
    hollow = trimesh.boolean.difference(
        [trimesh.creation.box(extents=(3, 3, 3)), trimesh.creation.box(extents=(2, 2, 2))], engine="manifold"
    )
    inner = trimesh.creation.box(extents=(1, 1, 1))  # inside the cavity: only the hulls touch
    touching = trimesh.creation.box(bounds=[[1.5, -1.5, -1.5], [2.5, 1.5, 1.5]])  # face contact
    gap = trimesh.creation.box(bounds=[[2.6, -1, -1], [3.6, 1, 1]])  # 0.1 from `touching`
    pairs = hull_contacts([hollow, inner, touching, gap], tolerance=1e-6)
    assert pairs == {(0, 1), (0, 2)}
    assert hull_contacts([touching, gap], tolerance=0.2) == {(0, 1)}
