"""load_assembly: good folders in every supported format, and every kind of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from asmwarp.assembly import TRANSLATION_FILE, InputError, load_assembly


def box_at(center, extents=(1.0, 1.0, 1.0)) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(center)
    return mesh


def write_two_boxes(folder, suffix="obj"):
    folder.mkdir(exist_ok=True)
    box_at((0, 0, 0)).export(folder / f"a.{suffix}")
    box_at((1, 0, 0)).export(folder / f"b.{suffix}")
    return folder


def assert_input_error(excinfo, path_fragment: str, reason_fragment: str):
    err = excinfo.value
    assert isinstance(err, InputError)
    assert path_fragment in err.path
    assert path_fragment in str(err)
    assert reason_fragment in err.reason


# --- good input ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", ["obj", "stl", "ply", "off", "glb"])
def test_loads_each_format(tmp_path, suffix):
    folder = write_two_boxes(tmp_path / "asm", suffix)
    asm = load_assembly(folder)
    assert asm.name == "asm"
    assert asm.part_ids == ["a", "b"]
    for part, center in zip(asm.parts, [(0, 0, 0), (1, 0, 0)]):
        assert part.source == folder / f"{part.id}.{suffix}"
        assert part.mesh.is_watertight
        assert part.mesh.volume == pytest.approx(1.0)
        np.testing.assert_allclose(part.mesh.bounds.mean(axis=0), center, atol=1e-9)
        np.testing.assert_array_equal(part.pose, np.eye(4))


def test_mixed_formats_and_ignored_files(tmp_path):
    box_at((0, 0, 0)).export(tmp_path / "a.stl")
    box_at((1, 0, 0)).export(tmp_path / "b.ply")
    (tmp_path / "README.md").write_text("not a part")
    (tmp_path / "plan.json").write_text("{}")
    (tmp_path / ".hidden.obj").write_text("garbage")
    (tmp_path / "sub").mkdir()
    assert load_assembly(tmp_path).part_ids == ["a", "b"]


def test_obj_with_several_sub_meshes_is_one_part(tmp_path):
    scene = trimesh.Scene({"left": box_at((0, 0, 0)), "right": box_at((3, 0, 0))})
    (tmp_path / "pair.obj").write_text(scene.export(file_type="obj"))
    box_at((1, 0, 0)).export(tmp_path / "single.obj")
    asm = load_assembly(tmp_path)
    assert asm.part_ids == ["pair", "single"]
    pair = asm.parts[asm.index("pair")].mesh
    assert len(pair.faces) == 24
    assert pair.volume == pytest.approx(2.0)
    np.testing.assert_allclose(pair.bounds, [[-0.5, -0.5, -0.5], [3.5, 0.5, 0.5]], atol=1e-9)


def test_translation_json_offsets_are_applied_and_recorded(tmp_path):
    write_two_boxes(tmp_path)
    (tmp_path / TRANSLATION_FILE).write_text(json.dumps({"b": [5, -2, 0.5]}))
    asm = load_assembly(tmp_path)
    b = asm.parts[asm.index("b")]
    np.testing.assert_allclose(b.mesh.bounds.mean(axis=0), [6, -2, 0.5], atol=1e-9)
    expected = np.eye(4)
    expected[:3, 3] = [5, -2, 0.5]
    np.testing.assert_allclose(b.pose, expected)
    np.testing.assert_array_equal(asm.parts[asm.index("a")].pose, np.eye(4))


# --- bad input ----------------------------------------------------------------------------


def test_missing_folder(tmp_path):
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path / "nope")
    assert_input_error(excinfo, "nope", "does not exist")


def test_file_instead_of_folder(tmp_path):
    path = tmp_path / "part.obj"
    box_at((0, 0, 0)).export(path)
    with pytest.raises(InputError) as excinfo:
        load_assembly(path)
    assert_input_error(excinfo, "part.obj", "is not a folder")


def test_empty_folder(tmp_path):
    folder = tmp_path / "empty"
    folder.mkdir()
    with pytest.raises(InputError) as excinfo:
        load_assembly(folder)
    assert_input_error(excinfo, "empty", "contains no mesh files")


def test_folder_with_only_metadata(tmp_path):
    (tmp_path / "notes.md").write_text("hello")
    (tmp_path / TRANSLATION_FILE).write_text("{}")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, tmp_path.name, "contains no mesh files")


def test_single_part(tmp_path):
    box_at((0, 0, 0)).export(tmp_path / "only.obj")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, tmp_path.name, "has 1 part(s)")


def test_corrupt_file(tmp_path):
    write_two_boxes(tmp_path)
    (tmp_path / "x.stl").write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "x.stl", "cannot be read as a mesh")


def test_text_file_with_a_point_cloud_suffix(tmp_path):
    # trimesh reads .xyz (point clouds), so a stray notes.xyz is read and fails to parse.
    write_two_boxes(tmp_path)
    (tmp_path / "notes.xyz").write_text("remember to check the hinge\n")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "notes.xyz", "cannot be read as a mesh")


def test_point_cloud_is_not_a_part(tmp_path):
    write_two_boxes(tmp_path)
    (tmp_path / "scan.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "scan.xyz", "is not a triangle mesh")


def test_unsupported_file_type(tmp_path):
    write_two_boxes(tmp_path)
    (tmp_path / "notes.abc").write_text("not a mesh")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "notes.abc", "unsupported file type '.abc'")


def test_empty_mesh_file(tmp_path):
    write_two_boxes(tmp_path)
    (tmp_path / "blank.obj").write_text("")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "blank.obj", "contains no triangle mesh")


def open_box(center) -> trimesh.Trimesh:
    mesh = box_at(center)
    mesh.update_faces(mesh.face_normals[:, 2] < 0.5)  # remove the top face
    return mesh


def test_non_watertight_part_and_allow_open(tmp_path):
    write_two_boxes(tmp_path)
    open_box((3, 0, 0)).export(tmp_path / "cup.obj")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "cup.obj", "not watertight")
    asm = load_assembly(tmp_path, allow_open=True)
    assert asm.part_ids == ["a", "b", "cup"]
    assert not asm.parts[asm.index("cup")].mesh.is_watertight


def write_obj_with_bad_vertex(path, value: str):
    text = box_at((3, 0, 0)).export(file_type="obj")
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("v "))
    lines[first] = f"v {value} 0.5 0.5"
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_non_finite_vertices_are_rejected(tmp_path, value):
    write_two_boxes(tmp_path)
    write_obj_with_bad_vertex(tmp_path / "bad.obj", value)
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "bad.obj", "")


@pytest.mark.parametrize("allow_open", [False, True])
def test_non_finite_vertices_reason(tmp_path, allow_open):
    write_two_boxes(tmp_path)
    write_obj_with_bad_vertex(tmp_path / "bad.obj", "nan")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path, allow_open=allow_open)
    assert_input_error(excinfo, "bad.obj", "NaN or inf")


# A closed tetrahedron squashed flat (the fourth vertex in the plane of the other three).
FLAT_TET = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.3, 0.0]])
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


@pytest.mark.parametrize(
    "vertices",
    [
        pytest.param(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]), id="collinear"),
        pytest.param(FLAT_TET, id="flat"),
    ],
)
@pytest.mark.parametrize("allow_open", [False, True])
def test_degenerate_part(tmp_path, vertices, allow_open):
    write_two_boxes(tmp_path)
    trimesh.Trimesh(vertices, TET_FACES, process=False).export(tmp_path / "sliver.obj")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path, allow_open=allow_open)
    assert_input_error(excinfo, "sliver.obj", "degenerate")


def test_degenerate_part_in_a_tilted_plane(tmp_path):
    write_two_boxes(tmp_path)
    rotation = trimesh.transformations.rotation_matrix(0.7, [1, 1, 0])[:3, :3]
    trimesh.Trimesh(FLAT_TET @ rotation.T, TET_FACES, process=False).export(tmp_path / "sliver.obj")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, "sliver.obj", "degenerate")


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("{not json", "is not valid JSON"),
        ("[1, 2, 3]", "must map part ids to [x, y, z]"),
        ('{"a": [1, 2]}', "entry 'a' must be three finite numbers"),
        pytest.param('{"a": [1, "x", 3]}', "entry 'a' must be three finite numbers", id="non-numeric"),
        ('{"a": [1, NaN, 3]}', "entry 'a' must be three finite numbers"),
        ('{"ghost": [1, 2, 3]}', "names parts with no mesh file: ghost"),
    ],
)
def test_malformed_translation_json(tmp_path, content, reason):
    write_two_boxes(tmp_path)
    (tmp_path / TRANSLATION_FILE).write_text(content)
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, TRANSLATION_FILE, reason)


def test_two_files_with_the_same_part_id(tmp_path):
    write_two_boxes(tmp_path)
    box_at((3, 0, 0)).export(tmp_path / "a.stl")
    with pytest.raises(InputError) as excinfo:
        load_assembly(tmp_path)
    assert_input_error(excinfo, tmp_path.name, "share the part id(s) a")


def test_an_input_error_survives_pickling():
    """A worker process's InputError reaches its parent as itself: file, reason and message."""
    import pickle

    err = pickle.loads(pickle.dumps(InputError("parts/peg.obj", "cannot be read as a mesh")))
    assert isinstance(err, InputError)
    assert (err.path, err.reason, str(err)) == ("parts/peg.obj", "cannot be read as a mesh",
                                                "parts/peg.obj: cannot be read as a mesh")
