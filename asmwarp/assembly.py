"""Assembly input: a folder with one mesh per part, each in its assembled pose.

This is the paper's dataset layout: the file stem is the part id, any format trimesh reads is
accepted, and an optional ``translation.json`` ``{part_id: [x, y, z]}`` places parts whose
meshes were saved centred (the legacy rotational layout).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import trimesh

from asmwarp.errors import InputError
from asmwarp.parts import FLAT_RATIO, Assembly, Part, close_seams, validate_mesh

__all__ = ["Assembly", "InputError", "Part", "FLAT_RATIO", "assembly_from_meshes", "close_seams", "load_assembly",
           "load_mesh", "validate_mesh"]

TRANSLATION_FILE = "translation.json"
"""Optional per-part offsets, in the mesh files' units."""

IGNORED_SUFFIXES = (".json", ".md", ".txt", ".usd", ".usda", ".usdc", ".usdz", ".png", ".gif", ".npz", ".html",
                    ".step", ".stp")
"""Files in an assembly folder that are metadata, outputs or whole assemblies (a STEP file kept
beside the parts exported from it), not parts."""

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
"""An assembly path with one of these extensions is a USD file (``asmwarp.usd_import``)."""

STEP_SUFFIXES = (".step", ".stp")
"""An assembly path with one of these extensions is a STEP file (``asmwarp.step_import``)."""


def _mesh_files(folder: Path) -> list[Path]:
    files = []
    for f in sorted(folder.iterdir()):
        if f.name.startswith(".") or f.is_dir() or f.suffix.lower() in IGNORED_SUFFIXES:
            continue
        files.append(f)
    return files


def _as_mesh(loaded, path: Path) -> trimesh.Trimesh:
    """One Trimesh from whatever trimesh returned; an OBJ with several sub-meshes is one part."""
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise InputError(path, "cannot be read as a mesh: it contains no triangle mesh")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(path, f"is not a triangle mesh (trimesh read a {type(loaded).__name__})")
    return loaded


def load_mesh(path: str | os.PathLike, *, allow_open: bool = False) -> trimesh.Trimesh:
    """Read one part file with trimesh and validate it. Raises InputError."""
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in trimesh.available_formats():
        raise InputError(path, f"unsupported file type '.{ext}' (not a mesh format trimesh reads)")
    try:
        # process=False: merging vertices would silently drop NaN ones before validation
        loaded = trimesh.load(path, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise InputError(path, f"cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    mesh = _as_mesh(loaded, path)
    if len(mesh.vertices) and not np.all(np.isfinite(mesh.vertices)):
        bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
        raise InputError(path, f"mesh has {bad} vertices with NaN or inf coordinates")
    mesh.merge_vertices()
    mesh.process(validate=False)
    validate_mesh(mesh, path, allow_open=allow_open)
    return mesh


def _read_translations(folder: Path) -> dict[str, np.ndarray]:
    path = folder / TRANSLATION_FILE
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise InputError(path, "must map part ids to [x, y, z]")
    out = {}
    for key, val in data.items():
        try:
            arr = np.asarray(val, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.full(1, np.nan)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise InputError(path, f"entry {key!r} must be three finite numbers, got {val!r}")
        out[str(key)] = arr
    return out


def load_assembly(path: str | os.PathLike, *, allow_open: bool = False, min_parts: int = 2) -> Assembly:
    """Read an assembly folder (one mesh per part, file stem = part id), a USD or a STEP file.

    Args:
        path: the folder, a USD file whose meshes are the parts
            (``asmwarp.usd_import.load_usd_assembly``), or a STEP file whose solids are the parts
            (``asmwarp.step_import.load_step_assembly``).
        allow_open: accept meshes that are not watertight (their SDF sign comes from the winding
            number, which tolerates small holes).
        min_parts: fewer parts than this is an error (an assembly needs something to take apart).

    Returns:
        An ``Assembly`` with parts sorted by id, meshes in their assembled pose.

    Raises:
        InputError: naming the file and the reason.
    """
    folder = Path(path)
    if not folder.exists():
        raise InputError(folder, "does not exist")
    if folder.is_file() and folder.suffix.lower() in USD_SUFFIXES + STEP_SUFFIXES:
        if folder.suffix.lower() in USD_SUFFIXES:
            from asmwarp.usd_import import load_usd_assembly as load_file
        else:
            from asmwarp.step_import import load_step_assembly as load_file
        try:
            return load_file(folder, allow_open=allow_open, min_parts=min_parts)
        except InputError:
            raise
        except Exception as exc:  # a reader's or mesh library's own failure is still bad input
            raise InputError(folder, f"could not be read ({type(exc).__name__}: {exc})") from exc
    if not folder.is_dir():
        raise InputError(folder, "is not a folder (an assembly is a folder with one mesh per part)")
    files = _mesh_files(folder)
    if not files:
        raise InputError(folder, "contains no mesh files")
    stems = [f.stem for f in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputError(folder, f"several files share the part id(s) {', '.join(dup)}")
    translations = _read_translations(folder)
    unknown = sorted(set(translations) - set(stems))
    if unknown:
        raise InputError(folder / TRANSLATION_FILE, f"names parts with no mesh file: {', '.join(unknown)}")
    parts = []
    for f in files:
        mesh = load_mesh(f, allow_open=allow_open)
        pose = np.eye(4)
        if f.stem in translations:
            pose[:3, 3] = translations[f.stem]
            mesh.apply_transform(pose)
        parts.append(Part(id=f.stem, mesh=mesh, pose=pose, source=f))
    if len(parts) < min_parts:
        raise InputError(folder, f"has {len(parts)} part(s); an assembly needs at least {min_parts}")
    return Assembly(name=folder.name, parts=parts, source=folder)


def assembly_from_meshes(name: str, meshes: dict[str, trimesh.Trimesh], **meta) -> Assembly:
    """An Assembly from meshes built in code (already in their assembled poses)."""
    parts = []
    for pid in sorted(meshes):
        validate_mesh(meshes[pid], f"<{name}:{pid}>")
        parts.append(Part(id=pid, mesh=meshes[pid], pose=np.eye(4)))
    return Assembly(name=name, parts=parts, meta=dict(meta))
