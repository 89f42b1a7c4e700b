"""The parts already placed, as obstacles for the assembly paths of ``asmwarp.reverse``: exact
triangle collision tests and distances (python-fcl), and the certificate that a motion between
two frames, as the checker moves a part (its origin on a straight line, its rotation by slerp),
stays clear of them.

All poses are 4x4 transforms in the input's units and frame.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation


class Obstacles:
    """The placed parts, for exact triangle collision tests (python-fcl).

    Every body's bounding-volume hierarchy is built once (``geometry``) and then only moved: a
    placed part keeps it for the later steps, and the moving body only changes its transform per
    query. trimesh's ``in_collision_single`` rebuilds the moving one on every call, and rebuilding
    the placed ones for every step cost most of an assembly's planning time."""

    def __init__(self):
        import fcl

        self._fcl = fcl
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self.manager.setup()
        self.lo = [np.inf] * 3
        self.hi = [-np.inf] * 3
        """Box around every placed part [input units], as floats for the per-state test."""
        self.named: list[tuple[str, object]] = []
        """(name, collision object) of every placed part, for ``colliding``."""

    @staticmethod
    def geometry(mesh: trimesh.Trimesh):
        """The mesh's bounding-volume hierarchy, in its own coordinates."""
        return trimesh.collision.mesh_to_BVH(mesh)

    def body(self, geometry):
        """A collision object of ``geometry`` to move through ``free``."""
        return self._fcl.CollisionObject(geometry, self._fcl.Transform())

    def place(self, mesh: trimesh.Trimesh, pose: np.ndarray, geometry=None, name: str = "") -> None:
        """Add an obstacle: ``mesh`` at the 4x4 ``pose``; ``geometry``, its hierarchy if built;
        ``name``, what ``colliding`` calls it."""
        geometry = self.geometry(mesh) if geometry is None else geometry
        obj = self._fcl.CollisionObject(geometry, self._fcl.Transform(pose[:3, :3], pose[:3, 3]))
        self.manager.registerObject(obj)
        self.manager.update()
        self.named.append((name, obj))
        corners = trimesh.transform_points(trimesh.bounds.corners(mesh.bounds), pose)
        self.lo = [float(v) for v in np.minimum(self.lo, corners.min(axis=0))]
        self.hi = [float(v) for v in np.maximum(self.hi, corners.max(axis=0))]

    def free(self, body, pose: np.ndarray) -> bool:
        """Whether the collision object ``body`` at the 4x4 ``pose`` touches no placed part."""
        return self._free(body, self._fcl.Transform(pose[:3, :3], pose[:3, 3]))

    def free_state(self, body, radius: float, state) -> bool:
        """``free`` at an OMPL SE(3) state, for a body with no point farther than ``radius`` from
        its origin. Most states RRT-Connect tries are far from every placed part: a ball around
        the body that misses the placed parts' box settles them, in plain floats, with no
        triangle test (the states and their verdicts are the same)."""
        x, y, z = state.getX(), state.getY(), state.getZ()
        lo, hi = self.lo, self.hi
        dx = max(lo[0] - x, 0.0, x - hi[0])
        dy = max(lo[1] - y, 0.0, y - hi[1])
        dz = max(lo[2] - z, 0.0, z - hi[2])
        if dx * dx + dy * dy + dz * dz > radius * radius:
            return True
        return self._free(body, self._fcl.Transform(unit_quat(state), (x, y, z)))

    def clearance(self, body, radius: float, pose: np.ndarray) -> float | None:
        """A lower bound on the distance from the collision object ``body`` (no point farther than
        ``radius`` from its origin) at ``pose`` to every placed part, None when it touches one:
        the gap between the ball around it and the placed parts' box where that is positive,
        else fcl's exact mesh distance."""
        transform = self._fcl.Transform(pose[:3, :3], pose[:3, 3])
        if not self._free(body, transform):
            return None
        x = pose[:3, 3]
        outside = np.maximum(np.maximum(np.asarray(self.lo) - x, x - np.asarray(self.hi)), 0.0)
        gap = float(np.linalg.norm(outside)) - radius
        if gap > 0.0:
            return gap
        data = self._fcl.DistanceData()
        self.manager.distance(body, data, self._fcl.defaultDistanceCallback)
        return max(float(data.result.min_distance), 0.0)

    def colliding(self, body, pose: np.ndarray) -> list[str]:
        """Names of the placed parts that the collision object ``body`` at ``pose`` touches, one
        exact test per placed part (for messages: ``free`` is the fast test)."""
        body.setTransform(self._fcl.Transform(pose[:3, :3], pose[:3, 3]))
        out = []
        for name, obj in self.named:
            if self._fcl.collide(body, obj, self._fcl.CollisionRequest(), self._fcl.CollisionResult()) > 0:
                out.append(name)
        return list(dict.fromkeys(out))

    def _free(self, body, transform) -> bool:
        body.setTransform(transform)
        data = self._fcl.CollisionData()
        self.manager.collide(body, data, self._fcl.defaultCollisionCallback)
        return not data.result.is_collision


def unit_quat(state) -> tuple[float, float, float, float]:
    """The rotation of an OMPL SE(3) state as a unit quaternion (w, x, y, z), in plain floats."""
    r = state.rotation()
    n = math.sqrt(r.w * r.w + r.x * r.x + r.y * r.y + r.z * r.z)
    return r.w / n, r.x / n, r.y / n, r.z / n


def pose_of(state) -> np.ndarray:
    """4x4 pose of an OMPL SE(3) state (the unit quaternion's rotation matrix, written out)."""
    w, x, y, z = unit_quat(state)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), state.getX()],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), state.getY()],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), state.getZ()],
        [0.0, 0.0, 0.0, 1.0]])


def interpolator(a: np.ndarray, b: np.ndarray):
    """The checker's motion from pose ``a`` to ``b`` (4x4): the origin on a straight line, the
    rotation by slerp. Returns (the pose at t in [0, 1], the rotation angle [rad])."""
    rots = Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]]))
    turn = (rots[1] * rots[0].inv()).as_rotvec()
    angle = float(np.linalg.norm(turn))

    def at(t: float) -> np.ndarray:
        if t <= 0.0:
            return a
        if t >= 1.0:
            return b
        pose = np.eye(4)
        pose[:3, :3] = (Rotation.from_rotvec(t * turn) * rots[0]).as_matrix()
        pose[:3, 3] = a[:3, 3] + t * (b[:3, 3] - a[:3, 3])
        return pose

    return at, angle


def certify_motion(world: Obstacles, body, radius: float, a: np.ndarray, b: np.ndarray, *, step: float,
                   graze: float, end_touches: bool = False) -> list[np.ndarray] | None:
    """Poses along the motion from ``a`` to ``b`` (the body's origin on a straight line, its
    rotation by slerp: the checker's motion between two frames), no point of the body moving more
    than ``step`` between two of them, that certify it; None when it cannot be certified.

    The walk measures the clearance (``Obstacles.clearance``) at a pose and advances by it, or by
    ``graze`` where it is smaller: no point moves farther, so nothing in between goes deeper than
    ``graze`` into a placed part, and what lies within the clearance is free. The poses measured
    must be free (``b`` may touch, with ``end_touches``: a removal's end lying on its block); the
    poses between them, one every ``step``, lie within their clearance."""
    at, angle = interpolator(a, b)
    length = float(np.linalg.norm(b[:3, 3] - a[:3, 3])) + radius * angle  # most travel of any point
    if length <= 0.0:
        return [a, b] if end_touches or world.clearance(body, radius, a) is not None else None
    out, t = [], 0.0
    while True:
        pose = at(t)
        gap = world.clearance(body, radius, pose)
        if gap is None and not (end_touches and t >= 1.0):
            return None
        out.append(pose)
        if t >= 1.0:
            return out
        advance = min(max(gap, graze) / length, 1.0 - t)
        inside = int(np.ceil(advance * length / step)) - 1  # poses within the clearance, every step
        out += [at(t + advance * k / (inside + 1)) for k in range(1, inside + 1)]
        t = 1.0 if advance >= 1.0 - t else t + advance


def approach_pose(world: Obstacles, body, radius: float, goal: np.ndarray, reach: float,
                  directions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Where the connection path should end, for the collision object ``body`` (no point farther
    than ``radius`` from its origin) whose reversed removal begins at ``goal`` (4x4).

    A removal can end touching a placed part (a cover lying on its block is free where it lies
    once the screws are out; CAD faces are coincident), where the exact collision test sees
    contact, and any removal ends close to the parts it left, where a connection glides in at a
    small clearance. So the connection ends a straight move away, along the first of
    ``directions`` (unit vectors, world frame) that clears it: at the smallest move (halvings of
    ``reach`` from 2^-12 of it) that leaves a clearance of ``reach / 4``, else the freest pose
    within ``reach``. Returns ``(goal, None)`` when ``goal`` itself has that clearance, else
    ``(pose, direction)``; None when no pose within ``reach`` is free."""
    want = reach / 4.0
    here = world.clearance(body, radius, goal)
    if here is not None and here >= want:
        return goal, None
    best = (here, goal, None) if here is not None else None
    for d in directions:
        for k in range(12, -1, -1):
            pose = goal.copy()
            pose[:3, 3] = goal[:3, 3] + d * (reach * 2.0 ** -k)
            gap = world.clearance(body, radius, pose)
            if gap is None:
                continue
            if gap >= want:
                return pose, d
            if best is None or gap > best[0]:
                best = (gap, pose, d)
    return None if best is None else (best[1], best[2])


def approach_grazes(world: Obstacles, body, radius: float, approach: tuple, goal: np.ndarray, step: float,
                    graze: float) -> bool:
    """Whether the straight move from ``approach_pose``'s pose back to ``goal`` (where the
    removal ends, maybe touching) fails ``certify_motion``."""
    pose, direction = approach
    if direction is None:
        return False
    return certify_motion(world, body, radius, pose, goal, step=step, graze=graze, end_touches=True) is None
