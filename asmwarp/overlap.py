"""How much parts overlap: volume samples (Warp's winding number on the CPU) for the fraction of
one part inside another, and the screens that refuse an input whose parts overlap by more than a
plausible share of a volume (paper App. B.1 step 4), for ``asmwarp prepare`` and every planner.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import trimesh

from asmwarp.assembly import InputError
from asmwarp.config import PrepareConfig
from asmwarp.kernels.sdf import points_inside

OVERLAP_SEED = 0
"""Seed of the volume sampler of the overlap step, so that a run is reproducible."""


def contains(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(N,) bool: points inside ``mesh``, by Warp's winding number on the CPU (trimesh's
    ray-based ``contains`` took 15 of the 16 s that prepare spent on a plug and socket)."""

    return points_inside(mesh.vertices, mesh.faces, points, device="cpu")


def sample_volume(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator) -> np.ndarray:
    """Points uniformly distributed in the volume of ``mesh``, by rejection in its oriented box.

    Args:
        mesh: a closed mesh (an open one gives whatever its winding number decides).
        count: number of points wanted [-].
        rng: random generator (fixed seed for reproducible results).

    Returns:
        (k, 3) points [mesh unit] with ``k == count``, or fewer when ``contains`` accepts
        almost nothing (a round of at least ``count`` candidates found no point inside).
    """
    box = mesh.bounding_box_oriented
    half = box.primitive.extents / 2.0
    to_world = box.primitive.transform
    volume_ratio = abs(mesh.volume) / max(float(np.prod(box.primitive.extents)), np.finfo(float).tiny)
    hit_rate = volume_ratio if 0.0 < volume_ratio <= 1.0 else 1.0
    found: list[np.ndarray] = []
    have, tried = 0, 0
    while have < count:
        candidates = max(math.ceil((count - have) / hit_rate), count)
        local = rng.uniform(-half, half, size=(candidates, 3))
        points = trimesh.transform_points(local, to_world)
        inside = points[contains(mesh, points)]
        if len(inside) == 0:
            break
        found.append(inside)
        have, tried = have + len(inside), tried + candidates
        hit_rate = have / tried
    if not found:
        return np.zeros((0, 3))
    return np.concatenate(found)[:count]


def containment(
    meshes: Sequence[trimesh.Trimesh], samples: int, rng: np.random.Generator
) -> list[np.ndarray]:
    """Which of each part's volume samples lie inside each other part.

    Args:
        meshes: n parts.
        samples: volume samples per part [-].
        rng: random generator.

    Returns:
        n boolean arrays; entry i has shape (n, k_i): row j marks the samples of part i that lie
        inside part j (row i is all False).
    """
    bounds = [mesh.bounds for mesh in meshes]
    out = []
    for i, mesh in enumerate(meshes):
        points = sample_volume(mesh, samples, rng)
        inside = np.zeros((len(meshes), len(points)), dtype=bool)
        for j, other in enumerate(meshes):
            if j == i:
                continue
            near = np.all((points >= bounds[j][0]) & (points <= bounds[j][1]), axis=1)
            if near.any():
                inside[j, near] = contains(other, points[near])
        out.append(inside)
    return out


def overlap_fractions(
    meshes: Sequence[trimesh.Trimesh], samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Pairwise overlap: entry (i, j) is the fraction of part i's volume inside part j [-].

    Estimated from ``samples`` points drawn uniformly in each part's volume, so its standard
    error is about ``sqrt(f (1 - f) / samples)``. The diagonal is 0.

    Args:
        meshes: n closed parts, in a common frame.
        samples: volume samples per part [-].
        rng: random generator (pass a fixed-seed ``numpy.random.default_rng`` to reproduce).

    Returns:
        (n, n) array of fractions in [0, 1].
    """
    result = np.zeros((len(meshes), len(meshes)))
    for i, inside in enumerate(containment(meshes, samples, rng)):
        if inside.shape[1]:
            result[i] = inside.mean(axis=1)
    return result


def percent(fraction: float) -> str:
    return f"{100 * fraction:g}%"


OVERLAP_SCREEN_MARGINS = 2.0
"""``refuse_overlaps`` samples a pair's volumes only when its SDF penetration at rest exceeds this
many collision margins [-]; touching CAD faces read up to about one margin (trilinear error)."""


def overlaps_at_rest(scene) -> list[tuple[int, int, float]]:
    """The pairs of a simulation scene that overlap in the assembled pose: (i, j, depth) with i < j
    and the pair's SDF penetration ``depth`` [simulation unit] above ``OVERLAP_SCREEN_MARGINS``
    collision margins (touching faces read less), deepest first. A push may deepen no point of
    theirs beyond where it sits at rest (``kernels/contact.point_limit``, and the check's limit)."""
    screen = OVERLAP_SCREEN_MARGINS * scene.sim.collision_margin
    pen = scene.initial_penetration
    pairs = [(int(i), int(j), float(pen[i, j])) for i, j in zip(*np.nonzero(np.triu(pen > screen, k=1)))]
    return sorted(pairs, key=lambda p: (-p[2], p[0], p[1]))


def volume_overlaps(scene, config: PrepareConfig = PrepareConfig()) -> list[tuple[int, int, float]]:
    """The pairs of a simulation scene that overlap by more than ``config.overlap_fraction`` of
    either's volume: (i, j, the larger fraction) with i < j. Pairs that barely touch are screened
    out by their SDF penetration first; pairs with coinciding bounding boxes (duplicates) are
    always sampled.

    Args:
        scene: an ``asmwarp.simulation.Scene``.
        config: gives the overlap limit and the volume sample count.
    """
    screen = OVERLAP_SCREEN_MARGINS * scene.sim.collision_margin
    asm = scene.assembly
    # an exact duplicate has every point on the other's surface, so its SDF penetration reads 0;
    # parts whose bounding boxes coincide within the screen are sampled too
    lo = np.array([p.mesh.bounds[0] for p in asm.parts])
    hi = np.array([p.mesh.bounds[1] for p in asm.parts])
    tol = screen / scene.scale  # input units
    same_box = (np.all(np.abs(lo[:, None] - lo[None]) <= tol, axis=2)
                & np.all(np.abs(hi[:, None] - hi[None]) <= tol, axis=2))
    pairs = {(i, j) for i, j, _ in overlaps_at_rest(scene)} | {(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(same_box, k=1)))}
    out = []
    for i, j in sorted(pairs):
        pair = [asm.parts[i].mesh, asm.parts[j].mesh]
        frac = overlap_fractions(pair, config.overlap_samples, np.random.default_rng(OVERLAP_SEED))
        worst = float(max(frac[0, 1], frac[1, 0]))
        if worst > config.overlap_fraction:
            out.append((i, j, worst))
    return out


def refuse_overlaps(scene, config: PrepareConfig = PrepareConfig(), *, rigid: Sequence[Sequence[str]] = (),
                    overlaps: list[tuple[int, int, float]] | None = None) -> None:
    """Raise InputError when two parts of a simulation scene overlap by more than
    ``config.overlap_fraction`` of either's volume (paper App. B.1 step 4: such an input gives no
    plausible plan), unless both are in one of the ``rigid`` groups of part ids, which move as one
    body (``asmwarp.rigid``). ``overlaps``: ``volume_overlaps``' result, when already measured."""
    asm = scene.assembly
    together = [set(g) for g in rigid]
    for i, j, worst in volume_overlaps(scene, config) if overlaps is None else overlaps:
        a, b = asm.parts[i].id, asm.parts[j].id
        if any(a in g and b in g for g in together):
            continue
        where = asm.source if asm.source is not None else asm.name
        raise InputError(where, f"parts {a!r} and {b!r} overlap by {percent(worst)} of a part's volume (more than "
                                f"{percent(config.overlap_fraction)})")
