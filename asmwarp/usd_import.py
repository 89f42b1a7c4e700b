"""USD input (issue 8): every mesh of a USD stage as a part, in its world pose.

``asmwarp.assembly.load_assembly`` hands ``.usd``, ``.usda``, ``.usdc`` and ``.usdz`` files here.
Each ``UsdGeom.Mesh`` under the root prim (instance proxies included) becomes one part:

* its points are posed by ``ComputeLocalToWorldTransform`` at ``Usd.TimeCode.EarliestTime()``,
  the first time sample where the stage is animated and the default value where it is not (for
  a file from ``export_usd`` with ``order="disassembly"`` that is the assembled state);
* its polygons are fan-triangulated (exact for convex faces, which CAD exports write), wound
  counter-clockwise whatever the prim's ``orientation`` and the transform's handedness;
* its id is the ``asmwarp:partId`` attribute of the mesh or its nearest ancestor that has one
  (written by ``export_usd``), else the mesh prim's name; repeated ids get ``_2``, ``_3`` ...

Coordinates stay in the stage's units and axes (``metersPerUnit`` and ``upAxis`` are kept in
``Assembly.meta``), as a folder's mesh files keep theirs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from asmwarp.errors import InputError
from asmwarp.parts import Assembly, Part, unique_names, validate_mesh

PART_ID_ATTR = "asmwarp:partId"
"""Custom string attribute on each part's Xform holding the real part id (``export_usd`` writes
it, since a USD prim name cannot hold every id)."""


def _part_id(prim, root) -> str:
    """The ``asmwarp:partId`` of ``prim`` or its nearest ancestor up to ``root``, else its name."""
    node = prim
    while node.IsValid() and not node.IsPseudoRoot():
        attr = node.GetAttribute(PART_ID_ATTR)
        if attr and attr.HasAuthoredValue():
            return str(attr.Get())
        if node == root:
            break
        node = node.GetParent()
    return prim.GetName()


def _triangles(counts: np.ndarray, indices: np.ndarray, where: str) -> np.ndarray:
    """(F, 3) fan triangulation of polygons with ``counts`` corners listed in ``indices``."""
    if len(counts) == 0 or counts.min() < 3 or counts.sum() != len(indices):
        raise InputError(where, "has faces with fewer than 3 corners, or faceVertexCounts that do not "
                         "match faceVertexIndices")
    # polygon with corners c_0 .. c_{n-1} -> triangles (c_0, c_k, c_{k+1}) for k = 1 .. n-2
    per_face = counts - 2
    first = np.repeat(np.cumsum(counts) - counts, per_face)
    k = np.arange(int(per_face.sum())) - np.repeat(np.cumsum(per_face) - per_face, per_face) + 1
    return np.column_stack([indices[first], indices[first + k], indices[first + k + 1]])


def _world_mesh(prim, xform_cache, time, where: str):
    """(trimesh.Trimesh, (4, 4) local-to-world pose, column vectors) of one Mesh prim."""
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr().Get(time)
    counts = mesh.GetFaceVertexCountsAttr().Get(time)
    indices = mesh.GetFaceVertexIndicesAttr().Get(time)
    if points is None or counts is None or indices is None or len(points) == 0 or len(indices) == 0:
        raise InputError(where, "mesh is empty (no points or faces)")
    points = np.asarray(points, dtype=np.float64)
    indices = np.asarray(indices, dtype=np.int64)
    if indices.min() < 0 or indices.max() >= len(points):
        raise InputError(where, "faceVertexIndices point past the mesh's points")
    faces = _triangles(np.asarray(counts, dtype=np.int64), indices, where)
    # Gf matrices act on row vectors: world = local @ M
    pose = np.asarray(xform_cache.GetLocalToWorldTransform(prim), dtype=np.float64).T
    left_handed = mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded
    if left_handed != (np.linalg.det(pose[:3, :3]) < 0.0):
        faces = faces[:, ::-1]
    vertices = points @ pose[:3, :3].T + pose[:3, 3]
    if not np.all(np.isfinite(vertices)):
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise InputError(where, f"mesh has {bad} vertices with NaN or inf coordinates")
    result = trimesh.Trimesh(vertices, faces, process=False)
    result.merge_vertices()
    result.process(validate=False)
    return result, pose


def load_usd_assembly(path: str | os.PathLike, *, root: str | None = None, allow_open: bool = False,
                      min_parts: int = 2) -> Assembly:
    """Read an assembly from a USD file: each Mesh under ``root`` is a part in its world pose.

    Args:
        path: a ``.usd``, ``.usda``, ``.usdc`` or ``.usdz`` file.
        root: prim path whose meshes are the parts; default the stage's default prim, or the
            whole stage when it has none.
        allow_open: accept meshes that are not watertight.
        min_parts: fewer meshes than this is an error.

    Returns:
        An ``Assembly`` named after the file, parts sorted by id, vertices in world coordinates
        [stage units]; each ``Part.pose`` is the (4, 4) local-to-world transform applied.

    Raises:
        InputError: naming the file (and the prim) and the reason.
    """
    from pxr import Sdf, Tf, Usd, UsdGeom

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "does not exist")
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        # each Tf.Error's commentary is the reason without USD's source locations
        why = "; ".join(" ".join(str(getattr(e, "commentary", e)).split()) for e in exc.args)
        raise InputError(path, f"cannot be read as USD ({why})") from exc
    if stage is None:
        raise InputError(path, "cannot be read as USD")
    if root is None:
        top = stage.GetDefaultPrim() or stage.GetPseudoRoot()
    else:
        top = stage.GetPrimAtPath(root) if Sdf.Path.IsValidPathString(root) else None
        if not top:
            raise InputError(path, f"has no prim {root!r}")
    time = Usd.TimeCode.EarliestTime()
    cache = UsdGeom.XformCache(time)
    found = []
    for prim in Usd.PrimRange(top, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        if prim.IsA(UsdGeom.Mesh):
            where = f"{path}:{prim.GetPath()}"
            mesh, pose = _world_mesh(prim, cache, time, where)
            validate_mesh(mesh, where, allow_open=allow_open)
            found.append((_part_id(prim, top), mesh, pose))
    if len(found) < min_parts:
        raise InputError(path, f"has {len(found)} mesh(es) under {top.GetPath()}; "
                         f"an assembly needs at least {min_parts}")
    ids = unique_names([pid for pid, _, _ in found])
    parts = sorted((Part(id=pid, mesh=mesh, pose=pose, source=path) for pid, (_, mesh, pose) in zip(ids, found)),
                   key=lambda p: p.id)
    meta = {"usd_root": str(top.GetPath()), "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
            "up_axis": str(UsdGeom.GetStageUpAxis(stage))}
    return Assembly(name=path.stem, parts=parts, source=path, meta=meta)
