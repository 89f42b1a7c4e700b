"""Is the moving part out? The paper's definition (§3) and a stricter one.

HULL: the convex hull of the moving part(s) does not intersect the convex hull of the rest
(GJK on solid convex shapes through python-fcl), and neither axis-aligned bounding box contains
the other (as the official code). STRICT: the moving body's bounding box is outside the rest's
by at least a clearance, so no contact can act within that margin.
"""

from __future__ import annotations

import fcl
import numpy as np
import trimesh

from asmwarp.config import DisassembledTest


def _convex(points: np.ndarray) -> tuple[fcl.Convex, np.ndarray]:
    hull = trimesh.convex.convex_hull(points)
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel()
    return fcl.Convex(np.asarray(hull.vertices, float), len(hull.faces), faces), np.asarray(hull.vertices)


class SeparationTest:
    """Separation of one moving set from the parts still present, in simulation units."""

    def __init__(self, vertices_moving: np.ndarray, vertices_rest: np.ndarray, *, mode: str,
                 clearance: float):
        if mode not in DisassembledTest.values():
            raise ValueError(f"unknown disassembled test {mode!r}; use one of {DisassembledTest.values()}")
        self.mode = mode
        self.clearance = float(clearance)
        shape_m, self.hull_moving = _convex(vertices_moving)
        shape_r, hull_rest = _convex(vertices_rest)
        self.rest_lo, self.rest_hi = hull_rest.min(axis=0), hull_rest.max(axis=0)
        self._obj_moving = fcl.CollisionObject(shape_m, fcl.Transform())
        self._obj_rest = fcl.CollisionObject(shape_r, fcl.Transform())

    def __call__(self, pose: np.ndarray) -> bool:
        """Whether the moving set at ``pose`` (4x4, assembled -> current) is disassembled."""
        moved = self.hull_moving @ pose[:3, :3].T + pose[:3, 3]
        lo, hi = moved.min(axis=0), moved.max(axis=0)
        if self.mode == DisassembledTest.STRICT:
            gap = np.maximum(self.rest_lo - hi, lo - self.rest_hi)
            return bool(np.max(gap) >= self.clearance)
        if np.all(lo <= self.rest_lo) and np.all(hi >= self.rest_hi):
            return False
        if np.all(self.rest_lo <= lo) and np.all(self.rest_hi >= hi):
            return False
        if np.any(lo > self.rest_hi) or np.any(hi < self.rest_lo):
            return True
        self._obj_moving.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        hit = fcl.collide(self._obj_moving, self._obj_rest, fcl.CollisionRequest(), fcl.CollisionResult())
        return hit == 0
