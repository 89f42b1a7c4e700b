"""Dataset pre-processing (paper, Appendix B.1): from raw CAD parts to a clean assembly folder.

``prepare(src, dst)`` reads an assembly folder, runs the paper's steps in order, and writes the
dataset layout (one OBJ per kept part, in its assembled pose) plus ``prepare.json``, a report of
what was dropped and why. Every step can be switched off through ``PrepareConfig``:

1. load the parts in their assembled poses (``asmwarp.assembly.load_assembly``);
2. drop parts that are not watertight (the distance query is poorly defined on them);
3. drop duplicates: parts with the same geometry and position as an earlier part;
4. drop parts with more than ``overlap_fraction`` of their volume inside other parts, estimated
   by sampling points in each part's volume (the worst offender goes first);
5. drop thin parts: the thinnest edge of the part's oriented bounding box is below
   ``thin_fraction`` of the assembly's scale (the largest edge of its bounding box);
6. keep only the largest connected subset, two parts being connected when their convex hulls
   collide or touch;
7. scale uniformly and centre into a cube of edge ``box_size``;
9. subdivide so that no edge is longer than ``max_edge``.

(Step 8 of the paper, removing assemblies that cannot be taken apart, is manual.)

The output is built in a hidden sibling folder of ``dst`` and renamed into place at the end, so
``dst`` either does not exist or holds the complete result.
"""

from __future__ import annotations

import math
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from trimesh.collision import CollisionManager

from asmwarp.assembly import InputError, load_assembly
from asmwarp.config import PrepareConfig, config_to_dict
from asmwarp.io import atomic_write_bytes, atomic_write_json
from asmwarp.overlap import OVERLAP_SEED, containment, percent

REPORT_FILE = "prepare.json"
"""The report written next to the parts in the output folder."""

REPORT_SCHEMA = "asmwarp.prepare/1"
"""Schema tag of ``prepare.json``."""

MIN_PARTS = 2
"""An assembly needs at least two parts: something to take apart."""


READER_KEYS = ("product_tree", "dropped")
"""Keys of ``Assembly.meta`` that a reader fills (``asmwarp.step_import``) and the report repeats."""

STEPS = ("watertight", "duplicates", "overlap", "thin", "connected", "normalize", "subdivide")
"""Names of the switchable steps, in the order they run."""


@dataclass
class PartRow:
    """What pre-processing did to one part."""

    id: str
    kept: bool
    reason: str | None
    """Why the part was dropped; None when kept."""
    faces_before: int
    """Triangles as loaded [-]."""
    faces_after: int | None
    """Triangles written (after subdivision) [-]; None when dropped."""


@dataclass
class PrepareReport:
    """The outcome of ``prepare``: per-part rows and the transform applied to the kept parts.

    Output coordinates are ``x_out = scale * x_in + translation``, where ``x_in`` are the input
    coordinates after ``translation.json`` was applied.
    """

    source: Path
    destination: Path
    parts: list[PartRow]
    scale: float
    """Uniform scale applied to the kept parts [output unit / input unit]."""
    translation: np.ndarray
    """(3,) translation applied after scaling [output unit]."""
    steps: dict[str, bool]
    """Step name -> whether it ran (``STEPS`` order)."""
    config: PrepareConfig = field(default_factory=PrepareConfig)
    allow_open: bool = False
    reader: dict = field(default_factory=dict)
    """What the input's reader recorded, when it did (a STEP file): ``product_tree`` (the nested
    nodes read) and ``dropped`` (the leaves left out on reading, each with its reason)."""

    @property
    def kept_ids(self) -> list[str]:
        return [row.id for row in self.parts if row.kept]

    @property
    def dropped(self) -> dict[str, str]:
        """Dropped part id -> reason."""
        return {row.id: row.reason for row in self.parts if not row.kept}

    def to_dict(self) -> dict:
        """A plain-JSON dict (the content of ``prepare.json``)."""
        return {
            "schema": REPORT_SCHEMA,
            "source": str(self.source),
            "destination": str(self.destination),
            "allow_open": self.allow_open,
            "config": config_to_dict(self.config),
            "steps": dict(self.steps),
            "scale": float(self.scale),
            "translation": [float(t) for t in self.translation],
            "parts": [
                {
                    "id": row.id,
                    "kept": row.kept,
                    "reason": row.reason,
                    "faces_before": row.faces_before,
                    "faces_after": row.faces_after,
                }
                for row in self.parts
            ],
            **self.reader,
        }

    def format(self) -> str:
        """A readable per-part table: what was kept, what was removed and why."""
        id_width = max([len("part")] + [len(row.id) for row in self.parts])
        lines = [
            f"prepare {self.source} -> {self.destination}",
            "steps: " + ", ".join(f"{name} {'on' if ran else 'off'}" for name, ran in self.steps.items()),
            f"{'part':<{id_width}}  kept  faces in  faces out  reason",
        ]
        for row in self.parts:
            after = "-" if row.faces_after is None else str(row.faces_after)
            lines.append(
                f"{row.id:<{id_width}}  {'yes' if row.kept else 'no':<4}  {row.faces_before:>8}  "
                f"{after:>9}  {row.reason or ''}".rstrip()
            )
        if "product_tree" in self.reader:
            from asmwarp.step_import import product_tree_lines

            lines += ["product tree:"] + ["  " + line for line in product_tree_lines(self.reader["product_tree"])]
        for entry in self.reader.get("dropped", []):
            product = f" [{entry['product']}]" if entry.get("product") else ""
            lines.append(f"dropped on reading: {entry['instance']}{product}: {entry['reason']}")
        t = ", ".join(f"{v:.6g}" for v in self.translation)
        lines.append(
            f"kept {len(self.kept_ids)} of {len(self.parts)} parts; "
            f"x_out = {self.scale:.6g} * x_in + ({t})"
        )
        return "\n".join(lines)


def prepare(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    config: PrepareConfig = PrepareConfig(),
    *,
    allow_open: bool = False,
) -> PrepareReport:
    """Run the Appendix B.1 pre-processing on the assembly folder ``src`` and write ``dst``.

    Args:
        src: assembly folder (one mesh per part, file stem = part id, optional translation.json).
        dst: output folder; must not exist or be empty. Receives ``<part id>.obj`` per kept part
            and ``prepare.json``.
        config: which steps run, and their thresholds.
        allow_open: keep parts that are not watertight instead of dropping them. With
            ``config.check_watertight`` off and ``allow_open`` False, an open part is an error.

    Returns:
        The report (also written to ``dst/prepare.json``).

    Raises:
        InputError: bad input (naming the file and the reason), ``dst`` not empty, or fewer than
            two parts left after the pipeline (naming ``src`` and why each part was dropped).
    """
    src, dst = Path(src), Path(dst)
    _check_destination(dst)
    # Read open meshes when the watertight step will report them (or when they are allowed);
    # with the step off they would slip through unchecked, so loading refuses them instead.
    assembly = load_assembly(src, allow_open=allow_open or config.check_watertight, min_parts=MIN_PARTS)

    meshes = {part.id: part.mesh.copy() for part in assembly.parts}
    faces_before = {pid: len(mesh.faces) for pid, mesh in meshes.items()}
    steps = {
        "watertight": config.check_watertight and not allow_open,
        "duplicates": config.remove_duplicates,
        "overlap": config.check_overlap,
        "thin": config.check_thin,
        "connected": config.keep_connected,
        "normalize": config.normalize,
        "subdivide": config.subdivide,
    }
    reasons = _filter(src, meshes, steps, config)
    scale, translation = 1.0, np.zeros(3)
    if steps["normalize"]:
        scale, translation = normalization(meshes.values(), config.box_size)
        transform = np.diag([scale, scale, scale, 1.0])
        transform[:3, 3] = translation
        for mesh in meshes.values():
            mesh.apply_transform(transform)
    if steps["subdivide"]:
        meshes = {pid: subdivide(mesh, config.max_edge) for pid, mesh in meshes.items()}

    rows = [
        PartRow(
            id=pid,
            kept=pid in meshes,
            reason=reasons.get(pid),
            faces_before=faces_before[pid],
            faces_after=len(meshes[pid].faces) if pid in meshes else None,
        )
        for pid in faces_before
    ]
    report = PrepareReport(
        source=src,
        destination=dst,
        parts=rows,
        scale=scale,
        translation=translation,
        steps=steps,
        config=config,
        allow_open=allow_open,
        reader={key: assembly.meta[key] for key in READER_KEYS if key in assembly.meta},
    )
    _write_output(dst, meshes, report)
    return report


def _filter(src: Path, meshes: dict[str, trimesh.Trimesh], steps: dict[str, bool],
            config: PrepareConfig) -> dict[str, str]:
    """Run the filter steps (2-6) that ``steps`` turns on, dropping parts from ``meshes`` in
    place; returns {dropped part id: reason}. Raises InputError naming ``src`` and every reason
    when fewer than ``MIN_PARTS`` are left."""
    reasons: dict[str, str] = {}
    for name, drop in FILTERS.items():
        if steps[name] and len(meshes) >= MIN_PARTS:
            for pid, reason in drop(meshes, config).items():
                reasons[pid] = reason
                del meshes[pid]
    if len(meshes) < MIN_PARTS:
        why = "; ".join(f"{pid}: {reason}" for pid, reason in reasons.items())
        raise InputError(
            src, f"only {len(meshes)} part(s) left after pre-processing (need {MIN_PARTS}); dropped {why}"
        )
    return reasons


def assembly_scale(meshes: Iterable[trimesh.Trimesh]) -> float:
    """The assembly's scale: the largest edge of the bounding box of all ``meshes`` [input unit]."""
    bounds = np.array([mesh.bounds for mesh in meshes])
    return float(np.max(bounds[:, 1].max(axis=0) - bounds[:, 0].min(axis=0)))


def normalization(meshes: Iterable[trimesh.Trimesh], box_size: float) -> tuple[float, np.ndarray]:
    """Uniform scale and translation that centre ``meshes`` in a cube of edge ``box_size``.

    Args:
        meshes: the parts, in input units.
        box_size: edge of the target cube [output unit].

    Returns:
        ``(scale, translation)`` such that ``scale * x + translation`` maps the parts' joint
        bounding box to one whose largest edge is ``box_size`` and whose centre is the origin.
    """
    meshes = list(meshes)
    low = np.min([mesh.bounds[0] for mesh in meshes], axis=0)
    high = np.max([mesh.bounds[1] for mesh in meshes], axis=0)
    scale = box_size / float(np.max(high - low))
    return scale, 0.0 - scale * (low + high) / 2.0  # 0.0 - x: no negative zeros


def subdivide(mesh: trimesh.Trimesh, max_edge: float) -> trimesh.Trimesh:
    """A copy of ``mesh`` with every edge bisected until none is longer than ``max_edge``.

    Bisection is conforming (shared midpoints), so a watertight mesh stays watertight.

    Args:
        mesh: the part.
        max_edge: longest allowed edge [mesh unit].
    """
    longest = float(mesh.edges_unique_length.max())
    if longest <= max_edge:
        return mesh.copy()
    # Every round bisects each long edge; the edges a round creates are no longer than the
    # longest edge of their face. ``halvings`` rounds suffice in practice; twice that is a guard.
    halvings = math.ceil(math.log2(longest / max_edge))
    vertices, faces = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=max_edge, max_iter=2 * halvings
    )
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=True)


def _drop_open(meshes: dict[str, trimesh.Trimesh], config: PrepareConfig) -> dict[str, str]:
    """Step 2: parts that are not watertight."""
    return {pid: "not watertight" for pid, mesh in meshes.items() if not mesh.is_watertight}


def _drop_duplicates(meshes: dict[str, trimesh.Trimesh], config: PrepareConfig) -> dict[str, str]:
    """Step 3: parts whose vertices all lie within the tolerance of an earlier part's, and back."""
    tolerance = config.duplicate_tolerance * assembly_scale(meshes.values())
    ids = list(meshes)
    trees: dict[str, cKDTree] = {}
    dropped: dict[str, str] = {}
    for j, later in enumerate(ids):
        for earlier in ids[:j]:
            if earlier in dropped:
                continue
            a, b = meshes[earlier], meshes[later]
            if len(a.vertices) != len(b.vertices) or np.max(np.abs(a.bounds - b.bounds)) > tolerance:
                continue
            tree_a = trees.setdefault(earlier, cKDTree(a.vertices))
            tree_b = trees.setdefault(later, cKDTree(b.vertices))
            b_near_a = tree_a.query(b.vertices)[0].max() <= tolerance
            if b_near_a and tree_b.query(a.vertices)[0].max() <= tolerance:
                dropped[later] = f"duplicate of {earlier} (same geometry and position)"
                break
    return dropped


def _drop_overlapping(meshes: dict[str, trimesh.Trimesh], config: PrepareConfig) -> dict[str, str]:
    """Step 4: greedily drop the part with the largest share of its volume inside the others."""
    ids = list(meshes)
    rng = np.random.default_rng(OVERLAP_SEED)
    inside = containment([meshes[pid] for pid in ids], config.overlap_samples, rng)
    alive = list(range(len(ids)))
    dropped: dict[str, str] = {}
    while len(alive) >= MIN_PARTS:
        fractions = {}
        for i in alive:
            if inside[i].shape[1]:
                fractions[i] = float(inside[i][[j for j in alive if j != i]].any(axis=0).mean())
        # the worst offender; on a tie the later part goes
        worst = max(fractions, key=lambda i: (fractions[i], i), default=None)
        if worst is None or fractions[worst] <= config.overlap_fraction:
            break
        others = [j for j in alive if j != worst]
        partner = others[int(np.argmax(inside[worst][others].mean(axis=1)))]
        dropped[ids[worst]] = (
            f"overlap: {fractions[worst]:.1%} of its volume is inside other parts "
            f"(mostly {ids[partner]}), more than {percent(config.overlap_fraction)}"
        )
        alive.remove(worst)
    return dropped


def _drop_thin(meshes: dict[str, trimesh.Trimesh], config: PrepareConfig) -> dict[str, str]:
    """Step 5: parts whose oriented bounding box is thinner than thin_fraction of the scale."""
    scale = assembly_scale(meshes.values())
    dropped = {}
    for pid, mesh in meshes.items():
        thinnest = float(np.min(mesh.bounding_box_oriented.primitive.extents))
        if thinnest < config.thin_fraction * scale:
            dropped[pid] = (
                f"thin: its oriented bounding box is {thinnest:.4g} thick, less than "
                f"{percent(config.thin_fraction)} of the assembly's scale {scale:.4g}"
            )
    return dropped


def hull_contacts(meshes: Sequence[trimesh.Trimesh], tolerance: float) -> set[tuple[int, int]]:
    """Pairs (i, j), i < j, whose convex hulls collide or are within ``tolerance``.

    FCL does not report exactly touching hulls (faces in contact, the usual case in CAD
    assemblies) as colliding, so pairs that do not collide are also tested by distance.

    Args:
        meshes: the parts.
        tolerance: gap still counted as contact [mesh unit].
    """
    hulls = [mesh.convex_hull for mesh in meshes]
    manager = CollisionManager()
    for i, hull in enumerate(hulls):
        manager.add_object(str(i), hull)
    _, names = manager.in_collision_internal(return_names=True)
    pairs = {tuple(sorted((int(a), int(b)))) for a, b in names}
    for i in range(len(hulls)):
        single = None
        for j in range(i + 1, len(hulls)):
            apart = np.any(hulls[i].bounds[0] > hulls[j].bounds[1] + tolerance) or np.any(
                hulls[j].bounds[0] > hulls[i].bounds[1] + tolerance
            )
            if (i, j) in pairs or apart:
                continue
            if single is None:
                single = CollisionManager()
                single.add_object(str(i), hulls[i])
            if single.min_distance_single(hulls[j]) <= tolerance:
                pairs.add((i, j))
    return pairs


def _drop_unconnected(meshes: dict[str, trimesh.Trimesh], config: PrepareConfig) -> dict[str, str]:
    """Step 6: keep the largest group of parts connected through touching convex hulls.

    Hulls closer than ``duplicate_tolerance`` (relative to the scale) count as touching: the same
    "geometrically coincident" tolerance as for duplicates. Ties between equally large groups go
    to the one with the larger total volume.
    """
    tolerance = config.duplicate_tolerance * assembly_scale(meshes.values())
    ids = list(meshes)
    pairs = hull_contacts([meshes[pid] for pid in ids], tolerance)
    rows = [i for i, _ in pairs]
    cols = [j for _, j in pairs]
    graph = coo_matrix((np.ones(len(pairs)), (rows, cols)), shape=(len(ids), len(ids)))
    _, labels = connected_components(graph, directed=False)
    volume = np.array([abs(meshes[pid].volume) for pid in ids])
    groups = sorted(set(labels), key=lambda g: (-np.sum(labels == g), -volume[labels == g].sum(), g))
    main = groups[0]
    size = int(np.sum(labels == main))
    return {
        pid: f"not connected: its convex hull does not touch the largest connected group ({size} parts)"
        for pid, label in zip(ids, labels)
        if label != main
    }


def _check_destination(dst: Path) -> None:
    if dst.exists() and not dst.is_dir():
        raise InputError(dst, "already exists and is not a folder")
    if dst.is_dir() and any(dst.iterdir()):
        raise InputError(dst, "already exists and is not empty")


def _write_output(dst: Path, meshes: dict[str, trimesh.Trimesh], report: PrepareReport) -> None:
    """Write all files into a hidden sibling of ``dst``, then rename it to ``dst``."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    staging = dst.parent / f".{dst.name}.{uuid.uuid4().hex}.tmp"
    staging.mkdir()
    try:
        for pid, mesh in meshes.items():
            atomic_write_bytes(staging / f"{pid}.obj", mesh.export(file_type="obj").encode())
        atomic_write_json(staging / REPORT_FILE, report.to_dict())
        _check_destination(dst)
        if dst.is_dir():
            dst.rmdir()
        os.rename(staging, dst)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


FILTERS: dict[str, Callable[[dict[str, trimesh.Trimesh], PrepareConfig], dict[str, str]]] = {
    "watertight": _drop_open,
    "duplicates": _drop_duplicates,
    "overlap": _drop_overlapping,
    "thin": _drop_thin,
    "connected": _drop_unconnected,
}
"""Steps 2-6: each maps the parts still in to {dropped part id: reason}."""
