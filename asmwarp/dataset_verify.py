"""The generated dataset's own checks: every written item is re-read and verified (watertight
parts in the cube, edge lengths, no overlap beyond the drawn one), and ``truth.json`` is read
and checked against its schema."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh

from asmwarp.assembly import InputError, load_assembly
from asmwarp.dataset_recipes import RECIPES, DatasetConfig

TRUTH_FILE = "truth.json"
"""The ground truth written next to the parts of an item."""
TRUTH_SCHEMA = "asmwarp.dataset/1"
"""Schema tag of ``truth.json``."""
COMMON_SAMPLES = 2000
"""Surface samples of the common volume of two overlapping parts that measure its depth [-]."""
COMMON_SEED = 0
"""Seed of those samples, so that a check is reproducible."""
EDGE_TOLERANCE = 1e-6
"""Slack on the edge-length and cube checks for the OBJ rounding [unit]."""


class DatasetError(RuntimeError):
    """A generated item failed its own checks: a generator bug; the item is not written."""



# ----------------------------------------------------------------------------------------------
# checks
# ----------------------------------------------------------------------------------------------


def _solid(mesh: trimesh.Trimesh) -> mf.Manifold:
    """A closed mesh as a manifold3d solid (its float32 vertices move it by ~1e-7 unit)."""
    solid = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                                tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    if solid.status() != mf.Error.NoError:
        raise DatasetError(f"mesh is not a closed manifold ({solid.status()})")
    return solid


def _common_depth(common: mf.Manifold, a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """How far the surface of one of ``a`` and ``b`` reaches into the other [unit], over the
    vertices and ``COMMON_SAMPLES`` surface samples of their common volume ``common``: each such
    point lies on one part's surface, so its depth is its signed distance into the other (the
    deepest point of a flat overlap is inside a face, not at a corner)."""
    if common.is_empty():
        return 0.0
    mesh = common.to_mesh()
    shape = trimesh.Trimesh(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3],
                            np.asarray(mesh.tri_verts, dtype=np.int64), process=False)
    samples, _ = trimesh.sample.sample_surface(shape, COMMON_SAMPLES, seed=COMMON_SEED)
    points = np.vstack([shape.vertices, samples])
    inside_a = trimesh.proximity.signed_distance(a, points)  # positive inside
    inside_b = trimesh.proximity.signed_distance(b, points)
    return float(max(inside_a.max(), inside_b.max(), 0.0))


def overlap_depth(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """How deep two closed parts interpenetrate [unit]: 0 when their exact (manifold3d CSG)
    intersection is empty, else how far one's surface reaches into the other, sampled on the
    surface of that intersection (``_common_depth``).

    Args:
        a, b: watertight parts in a common frame.
    """
    return _common_depth(_solid(a) ^ _solid(b), a, b)


def _boxes_meet(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]))


def deepest_overlap(meshes: Sequence[trimesh.Trimesh]) -> tuple[float, tuple[int, int] | None]:
    """The deepest interpenetration of any two of ``meshes`` [unit], and that pair (None when
    no two share volume). Only pairs whose bounding boxes meet are intersected, each part once
    with the union of those neighbours, pair by pair only when that is not empty."""
    solids = [_solid(m) for m in meshes]
    bounds = [m.bounds for m in meshes]
    worst, pair = 0.0, None
    for i in range(len(meshes)):
        near = [j for j in range(i + 1, len(meshes)) if _boxes_meet(bounds[i], bounds[j])]
        if not near or (solids[i] ^ mf.Manifold.batch_boolean([solids[j] for j in near], mf.OpType.Add)).is_empty():
            continue
        for j in near:
            depth = _common_depth(solids[i] ^ solids[j], meshes[i], meshes[j])
            if depth > worst:
                worst, pair = depth, (i, j)
    return worst, pair


def verify_item(folder: str | os.PathLike, config: DatasetConfig = DatasetConfig()) -> dict:
    """Check a written item as a reader sees it; raise DatasetError naming the part and the reason.

    Every part must load with ``load_assembly`` (watertight, finite, not degenerate) and be an
    outward-wound volume, with no edge longer than ``config.max_edge`` and inside the
    ``config.box_size`` cube about the origin; no two parts may interpenetrate deeper than
    ``config.max_overlap``.

    Returns:
        ``{"parts": count, "faces": total triangles, "max_overlap": deepest interpenetration [unit]}``.
    """
    folder = Path(folder)
    try:
        asm = load_assembly(folder)
    except InputError as exc:
        raise DatasetError(f"generated part fails validation: {exc}") from exc
    half = config.box_size / 2 + EDGE_TOLERANCE
    for part in asm.parts:
        mesh = part.mesh
        if not mesh.is_volume or mesh.volume <= 0:
            raise DatasetError(f"{part.source}: not an outward-wound closed volume")
        longest = float(mesh.edges_unique_length.max())
        if longest > config.max_edge + EDGE_TOLERANCE:
            raise DatasetError(f"{part.source}: an edge of {longest:.4g} is longer than {config.max_edge}")
        if np.abs(mesh.bounds).max() > half:
            raise DatasetError(f"{part.source}: leaves the {config.box_size}-unit cube")
    depth, pair = deepest_overlap(asm.meshes)
    if depth > config.max_overlap:
        a, b = (asm.parts[k].id for k in pair)
        raise DatasetError(f"{folder}: parts {a!r} and {b!r} interpenetrate by {depth:.4g}, more than {config.max_overlap}")
    return {"parts": len(asm.parts), "faces": int(sum(len(m.faces) for m in asm.meshes)), "max_overlap": depth}


def check_truth(truth: dict) -> None:
    """Raise ValueError when a dataset ``truth.json`` is inconsistent: unknown schema, kind or
    category; ``removal_order`` not every part once with the base last; a precedence that the
    order breaks; a removable-first part with blockers; or a non-unit direction."""
    problems = []
    if truth.get("schema") != TRUTH_SCHEMA:
        problems.append(f"schema is {truth.get('schema')!r}, not {TRUTH_SCHEMA!r}")
    kind = truth.get("kind")
    if kind not in RECIPES or truth.get("category") not in RECIPES.get(kind, {}):
        problems.append(f"unknown kind/category {kind!r}/{truth.get('category')!r}")
    parts, order, base = truth.get("parts", []), truth.get("removal_order"), truth.get("base")
    precedence = truth.get("precedence", {})
    if order is not None:
        if sorted(order) != sorted(parts) or len(set(order)) != len(order) or order[-1] != base:
            problems.append("removal_order is not every part once, the base last")
        position = {p: k for k, p in enumerate(order)}
        for p, before in precedence.items():
            if any(position.get(b, math.inf) >= position.get(p, -math.inf) for b in before):
                problems.append(f"removal_order takes {p!r} out before a part that blocks it")
    if sorted(precedence) != sorted(p for p in parts if p != base):
        problems.append("precedence does not list every part but the base")
    if any(precedence.get(p) for p in truth.get("removable_first", []) if p != base):
        problems.append("a removable_first part has blockers")
    for p, d in truth.get("directions", {}).items():
        if abs(np.linalg.norm(d) - 1.0) > 1e-9:
            problems.append(f"direction of {p!r} is not a unit vector")
    if truth.get("needs_rotation") != truth.get("removal", {}).get("needs_rotation"):
        problems.append("needs_rotation disagrees with the removal")
    if problems:
        raise ValueError("; ".join(problems))


def read_truth(folder: str | os.PathLike) -> dict | None:
    """The ``truth.json`` of an assembly folder, or None when it has none.

    Reads any truth.json (also those of ../shared/data); ``check_truth`` validates a generated one.

    Raises:
        InputError: the file exists but is not a JSON object.
    """
    path = Path(folder) / TRUTH_FILE
    if not path.is_file():
        return None
    try:
        truth = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not readable JSON ({exc})") from exc
    if not isinstance(truth, dict):
        raise InputError(path, "is not a JSON object")
    return truth


# ----------------------------------------------------------------------------------------------
# the dataset
# ----------------------------------------------------------------------------------------------


