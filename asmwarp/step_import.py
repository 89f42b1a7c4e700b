"""STEP input (issue 8): the solids of a STEP product tree as parts, each in its placement.

``asmwarp.assembly.load_assembly`` hands ``.step`` and ``.stp`` files here. OpenCASCADE reads the
file through ``cascadio`` (the reader behind trimesh's STEP loader), tessellates every solid and
writes a binary glTF (GLB) that keeps the product tree: one node per product instance, one mesh
per product. trimesh reads the GLB into a ``Scene``, whose graph gives each node's world
transform; the GLB's own JSON gives the names, since trimesh renames repeated meshes.

* Every leaf instance of the tree is a part, posed by its world transform (the placements from
  the root composed). A leaf whose mesh falls apart into several closed solids (one product
  holding several bodies) gives one part per solid.
* Part ids are the product names, made unique in tree order: ``bolt``, ``bolt_2``, ``bolt_3``.
  A leaf whose product name is generic ('SOLID', as build123d writes inside each named product)
  takes the name of the nearest enclosing product that has one.
* cascadio writes metres whatever the file's unit; coordinates are scaled back to the file's
  length unit, read from its ``GLOBAL_UNIT_ASSIGNED_CONTEXT`` (mm in, mm out). A file that names
  none is taken as millimetres, as OpenCASCADE takes it.
* ``Assembly.meta`` records ``units``, ``meters_per_unit``, ``units_source`` (``file`` or
  ``assumed``), ``product_tree`` (the nested nodes read, each leaf with its product and part ids)
  and ``dropped`` (leaves with no geometry or a degenerate mesh, and why); ``asmwarp prepare``
  prints both.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from asmwarp.errors import InputError
from asmwarp.parts import Assembly, Part, close_seams, unique_names, validate_mesh

INSTALL_HINT = "pip install 'asmwarp[step]'"
"""How to get the optional STEP reader."""

GLB_METERS_PER_UNIT = 1.0
"""Length unit of the GLB cascadio writes [m] (glTF's unit, whatever the STEP file's)."""

ASSUMED_UNIT = ("mm", 1e-3)
"""(name, size [m]) of the unit of a file that names none: OpenCASCADE reads such a file as mm."""

SI_PREFIXES = {
    "$": ("", 1.0), "KILO": ("k", 1e3), "HECTO": ("h", 1e2), "DECA": ("da", 1e1), "DECI": ("d", 1e-1),
    "CENTI": ("c", 1e-2), "MILLI": ("m", 1e-3), "MICRO": ("u", 1e-6), "NANO": ("n", 1e-9),
}
"""STEP ``SI_UNIT`` prefix -> (symbol, factor [-]) of the length units a CAD file may use."""

GLB_MAGIC = b"glTF"
GLB_JSON_CHUNK = 0x4E4F534A
"""Chunk type of a GLB's JSON chunk ("JSON", little endian); glTF 2.0, binary container."""


@dataclass(frozen=True, kw_only=True)
class StepConfig:
    """How OpenCASCADE tessellates the solids of a STEP file (cascadio's defaults)."""

    tol_linear: float = 0.01
    """Largest distance between a curved face and its facets [mm: OpenCASCADE reads every file
    into millimetres]; or a fraction of each edge's length with ``tol_relative``."""
    tol_angular: float = 0.5
    """Largest angle between the normals of neighbouring facets of a curved face [rad]."""
    tol_relative: bool = False
    """Take ``tol_linear`` relative to each edge's length instead of as a length."""
    seam_tolerance: float = 1e-4
    """Vertices on open edges of a tessellated solid closer than this fraction of its bounding
    box's diagonal are merged (``assembly.close_seams``) [-]: a closed B-rep solid whose faces
    were tessellated apart becomes watertight. Far below any SDF cell (the paper's finest is
    0.05 of a 10-unit box, 5e-3 of the assembly), so no feature the planner sees moves; 0 turns
    the repair off."""


# --------------------------------------------------------------------------------------------
# the file's length unit


def _entity(text: str, ref: str) -> str | None:
    """The parameter text of entity ``#ref`` of a STEP file, or None (strings may hold ';')."""
    match = re.search(rf"#{ref}\s*=\s*((?:'[^']*'|[^;'])*);", text)
    return match.group(1) if match else None


def _unit_size(text: str, body: str, depth: int = 0) -> tuple[str, float] | None:
    """(name, size [m]) of the length unit whose entity text is ``body``, or None if unknown."""
    si = re.search(r"SI_UNIT\s*\(\s*(\$|\.\w+\.)\s*,\s*\.METRE\.\s*\)", body, re.IGNORECASE)
    if si:
        prefix = SI_PREFIXES.get(si.group(1).strip(".").upper())
        return None if prefix is None else (f"{prefix[0]}m", prefix[1])
    conversion = re.search(r"CONVERSION_BASED_UNIT\s*\(\s*'([^']*)'\s*,\s*#(\d+)", body, re.IGNORECASE)
    # a conversion unit refers to a measure in another unit: follow a short chain only
    if conversion is None or depth > 2:
        return None
    measure = _entity(text, conversion.group(2)) or ""
    value = re.search(r"\(\s*([-+0-9.Ee]+)\s*\)\s*,\s*#(\d+)", measure)
    inner = _entity(text, value.group(2)) if value else None
    base = _unit_size(text, inner, depth + 1) if inner else None
    if base is None:
        return None
    return conversion.group(1).strip().lower() or "unnamed", float(value.group(1)) * base[1]


GENERIC_PRODUCT_NAMES = frozenset({"", "SOLID", "SHELL", "COMPOUND", "COMPSOLID", "SOLIDS", "PART"})
"""Product names that say only what kind of shape a leaf is (build123d and other writers name the
solid inside each named product 'SOLID'); such a leaf takes its nearest named ancestor's name."""


def instance_products(text: str) -> dict[str, str]:
    """Instance name -> the product it places, from a STEP file's NEXT_ASSEMBLY_USAGE_OCCURRENCE
    records (OpenCASCADE names an instance's node after the record's name, e.g. '=>[0:1:1:2]')."""
    string = r"'((?:[^']|'')*)'"
    products = {m.group(1): m.group(2).replace("''", "'")
                for m in re.finditer(rf"#(\d+)\s*=\s*PRODUCT\s*\(\s*{string}", text)}
    formations = {m.group(1): m.group(2)
                  for m in re.finditer(r"#(\d+)\s*=\s*PRODUCT_DEFINITION_FORMATION\w*\s*\([^#]*#(\d+)", text)}
    definitions = {m.group(1): m.group(2)
                   for m in re.finditer(r"#(\d+)\s*=\s*PRODUCT_DEFINITION\s*\([^#]*#(\d+)", text)}
    out = {}
    for m in re.finditer(rf"NEXT_ASSEMBLY_USAGE_OCCURRENCE\s*\(\s*{string}\s*,\s*{string}\s*,\s*{string}"
                         r"\s*,\s*#\d+\s*,\s*#(\d+)", text):
        product = products.get(formations.get(definitions.get(m.group(4), ""), ""))
        if product is not None:
            out[m.group(2).replace("''", "'")] = product
    return out


def length_unit(text: str) -> tuple[str, float] | None:
    """(name, size [m]) of the length unit of a STEP file's first unit context, e.g. ("mm", 0.001)
    or ("inch", 0.0254); None when the file names no length unit this reader knows."""
    context = re.search(r"GLOBAL_UNIT_ASSIGNED_CONTEXT\s*\(\s*\(([^)]*)\)", text, re.IGNORECASE)
    for ref in re.findall(r"#(\d+)", context.group(1) if context else ""):
        body = _entity(text, ref)
        if body and re.search(r"LENGTH_UNIT", body, re.IGNORECASE):
            return _unit_size(text, body)
    return None


# --------------------------------------------------------------------------------------------
# STEP -> GLB -> scene


@contextmanager
def _captured_output() -> Iterator[list[str]]:
    """Collect what native code prints on file descriptors 1 and 2 (OpenCASCADE's messages)
    into the yielded list, one entry per non-empty line, colour codes removed; whatever else the
    process prints meanwhile is caught too."""
    lines: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = re.sub(r"\x1b\[[0-9;]*m", "", sink.read().decode(errors="replace"))
            lines.extend(" ".join(line.strip(" *").split()) for line in text.splitlines() if line.strip(" *"))


def _glb_json(glb: bytes) -> tuple[dict, bytes]:
    """The JSON document of a GLB and the rest of the file after its JSON chunk."""
    if len(glb) < 20 or glb[:4] != GLB_MAGIC:
        raise ValueError("not a binary glTF")
    length, kind = struct.unpack_from("<II", glb, 12)
    if kind != GLB_JSON_CHUNK:
        raise ValueError("the first chunk is not JSON")
    return json.loads(glb[20:20 + length]), glb[20 + length:]


def _renamed_glb(doc: dict, rest: bytes) -> bytes:
    """A GLB of ``doc`` whose nodes are named ``n<index>`` and meshes ``m<index>``, so that the
    names trimesh gives its graph frames and geometries lead back to the glTF entries."""
    doc = json.loads(json.dumps(doc))
    for i, node in enumerate(doc.get("nodes", [])):
        node["name"] = f"n{i}"
    for i, mesh in enumerate(doc.get("meshes", [])):
        mesh["name"] = f"m{i}"
    chunk = json.dumps(doc).encode()
    # chunks are 4-byte aligned; the JSON chunk is padded with spaces
    chunk += b" " * (-len(chunk) % 4)
    body = struct.pack("<II", len(chunk), GLB_JSON_CHUNK) + chunk + rest
    return GLB_MAGIC + struct.pack("<II", 2, 12 + len(body)) + body


def _read_step(path: Path, data: bytes, config: StepConfig) -> tuple[dict, trimesh.Scene]:
    """(the GLB's JSON document, trimesh's scene of the renamed GLB) of the STEP text ``data``
    read from ``path``. Raises InputError."""
    try:
        import cascadio
    except ImportError as exc:
        raise InputError(path, f"reading STEP needs the cascadio package ({INSTALL_HINT})") from exc
    with _captured_output() as messages:
        glb = cascadio.load(data, file_type="step", tol_linear=config.tol_linear, tol_angular=config.tol_angular,
                            tol_relative=config.tol_relative, merge_primitives=True)
    if not glb:
        why = "; ".join(messages[-3:]) or "OpenCASCADE gave no geometry"
        raise InputError(path, f"cannot be read as STEP ({why})")
    try:
        doc, rest = _glb_json(glb)
        scene = trimesh.load(io.BytesIO(_renamed_glb(doc, rest)), file_type="glb", merge_primitives=True,
                             process=False)
    except Exception as exc:  # trimesh's glTF reader raises many types
        raise InputError(path, f"OpenCASCADE's tessellation cannot be read ({type(exc).__name__}: {exc})") from exc
    return doc, scene


# --------------------------------------------------------------------------------------------
# product tree -> parts


def _solids(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The closed solids of a leaf's mesh: its connected pieces when every piece is a watertight
    shell of positive volume, else the mesh whole (a shell of negative volume is a void inside
    another piece, and an open piece cannot be told apart from a part of its neighbour)."""
    pieces = mesh.split(only_watertight=False)
    if len(pieces) > 1 and all(p.is_watertight and p.volume > 0.0 for p in pieces):
        return list(pieces)
    return [mesh]


def _posed(geometry: trimesh.Trimesh, world: np.ndarray, scale: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """(mesh in world coordinates, pose), both scaled by ``scale`` [file unit / GLB unit]."""
    pose = np.array(world, np.float64)
    pose[:3, 3] *= scale
    vertices = np.asarray(geometry.vertices, np.float64) @ pose[:3, :3].T * scale + pose[:3, 3]
    faces = np.asarray(geometry.faces)
    if np.linalg.det(pose[:3, :3]) < 0.0:
        # a mirroring placement turns the winding inside out
        faces = faces[:, ::-1]
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.merge_vertices()
    mesh.process(validate=False)
    return mesh, pose


def _file_bytes(path: Path) -> bytes:
    """The bytes of a file; InputError naming it when it is missing or unreadable."""
    if not path.is_file():
        raise InputError(path, "does not exist")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror})") from exc


def _instance_solids(path: Path, instance: str, product: str, geometry, world: np.ndarray, scale: float,
                    config: StepConfig, *, allow_open: bool, dropped: list[dict],
                    repaired: list[dict]) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
    """The solids of one leaf instance of the STEP file ``path`` (``instance``: its path in the
    product tree), each with the instance's pose: its tessellation posed, its seams closed
    (recorded in ``repaired``) and split into solids; none where it has no usable triangles
    (recorded in ``dropped``). Raises InputError for an open solid without ``allow_open``."""
    where = f"{path}:{instance}"
    if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
        dropped.append({"instance": instance, "product": product, "reason": "no triangles"})
        return []
    mesh, pose = _posed(geometry, world, scale)
    try:
        validate_mesh(mesh, where, allow_open=True)
    except InputError as exc:
        dropped.append({"instance": instance, "product": product, "reason": exc.reason})
        return []
    tolerance = config.seam_tolerance * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    mesh, merged = close_seams(mesh, tolerance)
    if merged:
        repaired.append({"instance": instance, "product": product, "merged_vertices": merged, "tolerance": tolerance})
    out = []
    for solid in _solids(mesh):
        if not allow_open and not solid.is_watertight:
            raise InputError(where, f"solid of {product!r} is not watertight (pass --allow-open to accept open meshes)")
        out.append((solid, pose))
    return out


def load_step_assembly(path: str | os.PathLike, *, allow_open: bool = False, min_parts: int = 2,
                       config: StepConfig = StepConfig()) -> Assembly:
    """Read an assembly from a STEP file: each solid of each leaf instance is a part.

    Args:
        path: a ``.step`` or ``.stp`` file (AP203, AP214 or AP242).
        allow_open: accept tessellated solids that are not watertight.
        min_parts: fewer parts than this is an error.
        config: the tessellation tolerances.

    Returns:
        An ``Assembly`` named after the file, parts sorted by id, vertices in world coordinates
        [file units]; each ``Part.pose`` is the (4, 4) placement of its instance (world
        transform, file units). Leaves dropped for having no usable geometry are listed in
        ``meta["dropped"]``.

    Raises:
        InputError: naming the file (and the instance) and the reason: cascadio missing, a file
            OpenCASCADE cannot read, no solids, an open solid without ``allow_open`` (after its
            seams are closed: ``StepConfig.seam_tolerance``, listed in ``meta["repaired"]``), or
            fewer than ``min_parts`` parts.
    """
    path = Path(path)
    data = _file_bytes(path)
    doc, scene = _read_step(path, data, config)
    # STEP files are ISO 8859-1 text (non-Latin names are escaped, \X2\ ... \X0\)
    text = data.decode("latin-1")
    unit = length_unit(text)
    placed = instance_products(text)
    units, meters_per_unit = unit or ASSUMED_UNIT
    scale = GLB_METERS_PER_UNIT / meters_per_unit
    nodes, meshes = doc.get("nodes", []), doc.get("meshes", [])
    found: list[tuple[str, trimesh.Trimesh, np.ndarray, dict]] = []
    dropped: list[dict] = []
    repaired: list[dict] = []

    def visit(index: int, trail: tuple[str, ...], named: str | None) -> dict:
        node = nodes[index]
        name = str(node.get("name", index))
        where = "/".join(trail + (name,))
        entry: dict = {"name": name}
        if placed.get(name, "").strip().upper() not in GENERIC_PRODUCT_NAMES:
            named = placed[name]
            entry["places"] = named
        if "mesh" in node:
            product = str(meshes[node["mesh"]].get("name", name))
            if product.strip().upper() in GENERIC_PRODUCT_NAMES and named:
                product = named
            entry["product"] = product
            entry["parts"] = []
            world, geometry_name = scene.graph.get(f"n{index}")
            geometry = scene.geometry.get(geometry_name) if geometry_name else None
            for solid, pose in _instance_solids(path, where, product, geometry, world, scale, config,
                                                allow_open=allow_open, dropped=dropped, repaired=repaired):
                found.append((product, solid, pose, entry))
        children = [visit(child, trail + (name,), named) for child in node.get("children", [])]
        if children:
            entry["children"] = children
        elif "mesh" not in node:
            dropped.append({"instance": where, "product": None, "reason": "no geometry (an empty product)"})
        return entry

    scenes = doc.get("scenes") or [{}]
    tree = [visit(root, (), None) for root in scenes[doc.get("scene", 0)].get("nodes", [])]
    if not found:
        why = "; ".join(f"{d['instance']}: {d['reason']}" for d in dropped)
        raise InputError(path, "has no solids" + (f" ({why})" if why else ""))
    if len(found) < min_parts:
        raise InputError(path, f"has {len(found)} solid(s); an assembly needs at least {min_parts}")
    ids = unique_names([product for product, _, _, _ in found])
    parts = []
    for pid, (_, mesh, pose, entry) in zip(ids, found):
        entry["parts"].append(pid)
        parts.append(Part(id=pid, mesh=mesh, pose=pose, source=path))
    meta = {"units": units, "meters_per_unit": meters_per_unit, "units_source": "file" if unit else "assumed",
            "product_tree": tree, "dropped": dropped, "repaired": repaired}
    return Assembly(name=path.stem, parts=sorted(parts, key=lambda p: p.id), source=path, meta=meta)


def product_tree_lines(tree: list[dict], indent: str = "  ") -> list[str]:
    """The product tree of ``meta["product_tree"]`` as indented lines: ``name [product] -> parts``."""
    lines = []

    def walk(entry: dict, depth: int) -> None:
        text = indent * depth + entry["name"]
        if "product" in entry:
            text += f" [{entry['product']}]"
            text += f" -> {', '.join(entry['parts'])}" if entry["parts"] else " -> dropped"
        lines.append(text)
        for child in entry.get("children", []):
            walk(child, depth + 1)

    for root in tree:
        walk(root, 0)
    return lines


__all__ = ["StepConfig", "length_unit", "load_step_assembly", "product_tree_lines"]
