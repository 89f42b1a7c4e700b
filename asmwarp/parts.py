"""The assembly model: parts in their assembled pose, the checks a part's mesh must pass, and
the names the readers give parts. Every reader (``asmwarp.assembly`` for folders, USD and STEP
files, ``asmwarp.usd_import``, ``asmwarp.step_import``) builds on this module and nothing above it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from asmwarp.errors import InputError

BUILTIN_PREFIX = "builtin:"
"""An assembly source ``builtin:NAME`` names a fixture built in code (``fixtures.builtin_assembly``)."""

LENGTH_UNITS = {"km": 1e3, "m": 1.0, "dm": 0.1, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "inch": 0.0254, "ft": 0.3048}
"""Length unit name -> metres per unit [m]: what ``--units`` accepts for an input that names
none (a folder of meshes); the common ones of the names the STEP reader gives."""

FLAT_RATIO = 1e-9
"""A mesh whose thinnest principal spread is below this fraction of its widest is flat."""


@dataclass
class Part:
    """One rigid part in its assembled pose."""

    id: str
    """Part id: the file stem."""
    mesh: trimesh.Trimesh
    """Geometry in the assembled pose, in the input's units."""
    pose: np.ndarray
    """(4, 4) transform that was applied to the file's vertices to place them (translation.json)."""
    source: Path | None = None
    """The file the part was read from (None for parts built in code)."""


@dataclass
class Assembly:
    """A set of parts in their assembled poses, with provenance."""

    name: str
    parts: list[Part]
    source: Path | None = None
    """The folder it was read from (None when built in code)."""
    scale: float = 1.0
    """Scale applied to the file coordinates on load [-]; plans are in the scaled units."""
    meta: dict = field(default_factory=dict)
    """Free-form provenance (for example the generator of a built-in fixture)."""

    @property
    def part_ids(self) -> list[str]:
        return [p.id for p in self.parts]

    @property
    def meshes(self) -> list[trimesh.Trimesh]:
        return [p.mesh for p in self.parts]

    def index(self, part_id: str) -> int:
        """Position of ``part_id`` in ``parts``; raises KeyError naming the known ids."""
        for i, p in enumerate(self.parts):
            if p.id == part_id:
                return i
        raise KeyError(f"no part {part_id!r} in assembly {self.name!r} (parts: {', '.join(self.part_ids)})")

    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of all parts [input units]."""
        b = np.array([p.mesh.bounds for p in self.parts])
        return np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    def save(self, folder: str | os.PathLike) -> Path:
        """Write the dataset layout (one OBJ per part in its assembled pose), atomically per file."""
        from asmwarp.io import atomic_write_bytes

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for p in self.parts:
            atomic_write_bytes(folder / f"{p.id}.obj", p.mesh.export(file_type="obj").encode())
        return folder


def validate_mesh(mesh: trimesh.Trimesh, path: str | os.PathLike, *, allow_open: bool = False) -> None:
    """Raise InputError when a part cannot be simulated: empty, NaN/inf, degenerate or open."""
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise InputError(path, "mesh is empty (no vertices or faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
        raise InputError(path, f"mesh has {bad} vertices with NaN or inf coordinates")
    centred = mesh.vertices - mesh.vertices.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False) if len(centred) >= 3 else np.zeros(3)
    if mesh.area <= 0.0 or spread[0] <= 0.0 or spread[-1] <= FLAT_RATIO * spread[0]:
        raise InputError(path, "mesh is degenerate (zero area, or all vertices on a line or plane)")
    if not allow_open and not mesh.is_watertight:
        raise InputError(path, "mesh is not watertight (pass --allow-open to accept open meshes)")


def close_seams(mesh: trimesh.Trimesh, tolerance: float) -> tuple[trimesh.Trimesh, int]:
    """Close the seams a tessellator leaves between the faces of a closed solid: the vertices on
    open edges (edges of one face) that lie within ``tolerance`` [mesh units] of each other are
    merged (into the lowest-numbered), and faces that collapse are dropped. Only vertices on open
    edges move, and only when the result is a watertight volume of positive volume; otherwise
    the mesh comes back unchanged (a real hole, or a gap wider than the tolerance).

    Returns:
        (the mesh, the number of vertices merged away: 0 when nothing was changed).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if mesh.is_watertight or tolerance <= 0.0:
        return mesh, 0
    edges = mesh.edges_sorted
    open_edges = edges[trimesh.grouping.group_rows(edges, require_count=1)]
    rim = np.unique(open_edges)
    pairs = cKDTree(mesh.vertices[rim]).query_pairs(tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return mesh, 0
    n = len(mesh.vertices)
    link = coo_matrix((np.ones(len(pairs)), (rim[pairs[:, 0]], rim[pairs[:, 1]])), shape=(n, n))
    _, label = connected_components(link, directed=False)
    keep = np.full(label.max() + 1, n)
    np.minimum.at(keep, label, np.arange(n))  # each group's lowest vertex index
    faces = keep[label][mesh.faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    closed = trimesh.Trimesh(mesh.vertices, faces, process=False)
    closed.remove_unreferenced_vertices()
    if not (closed.is_watertight and closed.volume > 0.0):
        return mesh, 0
    return closed, n - len(closed.vertices)


REPEAT_SEPARATOR = "_"
"""What ``unique_names`` puts between a repeated name and its number."""
FIRST_REPEAT = 2
"""The number ``unique_names`` gives the second use of a name (the first keeps it bare)."""


def unique_names(names: list[str]) -> list[str]:
    """``names`` with repeats renamed ``<name>_2``, ``<name>_3`` ... (first come keeps its name)."""
    out, used = [], set()
    for base in names:
        name, n = base, FIRST_REPEAT - 1
        while name in used:
            n += 1
            name = f"{base}{REPEAT_SEPARATOR}{n}"
        used.add(name)
        out.append(name)
    return out


def repeated_name(name: str, names) -> str:
    """The name ``unique_names`` made ``name`` from, given every name it returned (``names``).

    ``name`` is a renamed repeat when it is ``<base>_<n>`` with n >= 2 and ``<base>`` is itself
    among ``names`` (the first use keeps the bare name): 'M3x20_8' beside 'M3x20' is 'M3x20',
    'Laserteil 3_2' beside 'Laserteil 3' is 'Laserteil 3'. Anything else is returned as it is: a
    name with no such suffix, and one whose base is not there ('housing_2' alone), which its
    author chose. Only a product whose own name collides with a renamed repeat of another
    (a 'bolt_2' product beside a 'bolt') reads wrong, and there the ids alone cannot tell.
    """
    base, sep, number = name.rpartition(REPEAT_SEPARATOR)
    if sep and base and number.isdecimal() and number.isascii() and not number.startswith("0") \
            and int(number) >= FIRST_REPEAT and base in names:
        return base
    return name
