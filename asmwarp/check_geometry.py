"""The exact geometry of the independent checker (``asmwarp.check``): each part's surface
samples, its exact distances and inside test, the penetration limits of a pair of parts per
surface point, and a part's motion between two saved frames (the walk along it is
``asmwarp.check_walk``).

It shares no code with the simulator: exact distances on the triangle meshes (libigl's AABB
tree, trimesh's inside test by rays, python-fcl's surface distance; the separation test on
convex hulls), in the input assembly's own frame and units.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import fcl
import igl
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly
from asmwarp.config import CheckConfig
from asmwarp.plan import RIGID_TOLERANCE

GEOMETRY_CACHE = 32
"""Parts whose checker geometry (samples, distance trees) a process keeps for later checks [-]."""

ROUND_OFF = 1e-9
"""Depth beyond a point's limit that is still round-off, not a violation [simulation unit]: a
point that starts on the other part's surface and slides along it measures 1e-18 deep."""


class PartGeometry:
    """Cached per-part data, all in the part's assembled coordinates [input units]: surface
    points, an inside test, exact point and surface distance queries, bounds and convex hull."""

    def __init__(self, mesh: trimesh.Trimesh, edge: float):
        self.mesh = mesh
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        sub, _ = trimesh.remesh.subdivide_to_size(verts, faces, max_edge=edge)
        self.points = np.unique(np.round(np.asarray(sub, dtype=np.float64), 12), axis=0)
        """(N, 3) surface points: the vertices of the mesh subdivided to ``edge`` [input units]."""
        self._verts, self._faces = verts, faces
        self._tree = igl.AABB()
        self._tree.init(verts, faces)
        self.closed = bool(mesh.is_watertight)
        """Whether the surface is closed: then the inside test changes only where a point crosses
        it (``asmwarp.check_walk`` keeps a point's side while it cannot have)."""
        self.bounds = np.asarray(mesh.bounds, dtype=np.float64)
        """(2, 3) axis-aligned bounds [input units]."""
        body = mesh if mesh.is_volume else mesh.convex_hull
        self.com = np.asarray(body.center_mass, dtype=np.float64)
        """(3,) centre of mass at uniform density (of the hull for an open mesh) [input units]."""
        self.mass = float(abs(body.volume))
        """Volume, the mass at unit density [input units^3]: weights a group's centre of mass."""
        model = fcl.BVHModel()
        model.beginModel(len(verts), len(faces))
        model.addSubModel(verts, faces)
        model.endModel()
        self.fcl = fcl.CollisionObject(model, fcl.Transform())
        """The mesh for exact surface-to-surface distances (python-fcl)."""
        self._hull: np.ndarray | None = None

    @property
    def hull_vertices(self) -> np.ndarray:
        """(H, 3) vertices of the convex hull [input units]."""
        if self._hull is None:
            self._hull = np.asarray(self.mesh.convex_hull.vertices, dtype=np.float64)
        return self._hull

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) exact distance of ``points`` (N, 3), this part's coordinates, to its surface [input
        units] (the AABB tree's closest points)."""
        if not len(points):
            return np.zeros(0)
        sq = self._tree.squared_distance(self._verts, self._faces, np.ascontiguousarray(points, dtype=np.float64))[0]
        return np.sqrt(np.maximum(sq, 0.0))

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(N,) whether ``points`` (N, 3), this part's coordinates, are inside it (rays)."""
        return self.mesh.contains(points) if len(points) else np.zeros(0, bool)

    def depths(self, points: np.ndarray, pad: float) -> np.ndarray:
        """(N,) depth inside this mesh of ``points`` (N, 3), this part's coordinates [input
        units]: the exact distance to the surface for points inside, 0 for points outside or
        beyond the bounding box grown by ``pad``."""
        out = np.zeros(len(points))
        lo, hi = self.bounds[0] - pad, self.bounds[1] + pad
        near = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
        if not len(near):
            return out
        # a point outside has depth 0, so only the points inside need the distance query
        inside = near[self.mesh.contains(points[near])]
        if len(inside):
            sq = self._tree.squared_distance(self._verts, self._faces, np.ascontiguousarray(points[inside]))[0]
            out[inside] = np.sqrt(np.maximum(sq, 0.0))
        return out


_GEOMETRY: OrderedDict[tuple[int, float], PartGeometry] = OrderedDict()


def part_geometry(mesh: trimesh.Trimesh, edge: float) -> PartGeometry:
    """The checker's geometry of a mesh sampled at ``edge`` [its units], shared by every check in
    this process (the ``GEOMETRY_CACHE`` most recently used): a planner's own re-check and the
    checks after it build each part's samples and trees once. Keyed by the mesh's content hash,
    so a moved or edited copy is a new entry."""
    key = (hash(mesh), float(edge))
    if key in _GEOMETRY:
        _GEOMETRY.move_to_end(key)
        return _GEOMETRY[key]
    geometry = _GEOMETRY[key] = PartGeometry(mesh, edge)
    while len(_GEOMETRY) > GEOMETRY_CACHE:
        _GEOMETRY.popitem(last=False)
    return geometry


def clear_geometry_cache() -> None:
    """Forget every kept part geometry (``GEOMETRY_CACHE``)."""
    _GEOMETRY.clear()


def apply_pose(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the (4, 4) transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]


def contains_box(outer: np.ndarray, inner: np.ndarray) -> bool:
    return bool(np.all(outer[0] <= inner[0]) and np.all(inner[1] <= outer[1]))


@dataclass
class Motion:
    """One part's motion between two saved frames: its pivot (centre of mass) on a straight line,
    its rotation by slerp (``CheckConfig.motion_step``)."""

    T0: np.ndarray
    """(4, 4) pose at the first frame."""
    pivot: np.ndarray
    """(3,) the point that moves on a straight line, assembled coordinates [input units]."""
    start: np.ndarray
    """(3,) the pivot's world position at the first frame."""
    shift: np.ndarray
    """(3,) the pivot's world displacement to the second frame."""
    rotvec: np.ndarray
    """(3,) world-frame rotation vector from the first frame's rotation to the second's [rad]."""
    reach: float
    """Largest distance of a surface point from the rotation axis through the pivot [input
    units]; constant along the motion, as a rotation about an axis keeps it."""

    @classmethod
    def between(cls, T0: np.ndarray, T1: np.ndarray, pivot: np.ndarray, points: np.ndarray) -> "Motion":
        start = T0[:3, :3] @ pivot + T0[:3, 3]
        shift = T1[:3, :3] @ pivot + T1[:3, 3] - start
        rotvec = Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec()
        arm = (points - pivot) @ T0[:3, :3].T
        angle = float(np.linalg.norm(rotvec))
        axis = rotvec / angle if angle > 0.0 else np.zeros(3)
        reach = float(np.max(np.linalg.norm(np.cross(arm, axis), axis=1))) if angle > 0.0 else 0.0
        return cls(T0, pivot, start, shift, rotvec, reach)


class PairState:
    """The penetration limits of one (moving, other) pair of a step, per surface point."""

    def __init__(self, checker: "ExactChecker", a: str, b: str):
        self.a, self.b = a, b
        ga, gb = checker.geom(a), checker.geom(b)
        pad = checker.pad
        self.init_ab = gb.depths(ga.points, pad)
        """(Na,) depth of a's points inside b in the assembled state [input units]."""
        self.init_ba = ga.depths(gb.points, pad)
        """(Nb,) depth of b's points inside a in the assembled state [input units]."""
        self.initial = float(max(self.init_ab.max(initial=0.0), self.init_ba.max(initial=0.0)))
        """The pair's penetration in the assembled state [input units]."""
        self.threshold = self.initial + checker.allowance
        """The paper's adaptive threshold plus the sampling allowance [input units]."""
        self.limit_ab = self.init_ab + checker.allowance
        """(Na,) depth each of a's points may reach inside b [input units]."""
        self.limit_ba = self.init_ba + checker.allowance
        """(Nb,) the same for b's points inside a."""


class ExactChecker:
    def __init__(self, assembly: Assembly, config: CheckConfig, units: float, allowance: float, trans_tol: float):
        self.assembly = assembly
        self.config = config
        self.units = units
        self.allowance = allowance
        """Penetration allowed beyond each point's own in the assembled state [input units]."""
        self.pad = allowance
        self.motion_step = config.motion_step * units
        """[input units]."""
        self.trans_tol = trans_tol
        self.round_off = ROUND_OFF * units
        """Excess over a limit that counts as a violation [input units]: more than round-off."""
        self._geom: dict[str, PartGeometry] = {}

    @property
    def geometries(self) -> dict[str, PartGeometry]:
        """Part id -> the geometry built for it so far."""
        return dict(self._geom)

    def geom(self, pid: str) -> PartGeometry:
        if pid not in self._geom:
            mesh = self.assembly.parts[self.assembly.index(pid)].mesh
            self._geom[pid] = part_geometry(mesh, self.config.sample_edge * self.units)
        return self._geom[pid]

    def is_identity(self, T: np.ndarray) -> bool:
        return bool(
            np.max(np.abs(T[:3, :3] - np.eye(3))) <= RIGID_TOLERANCE
            and np.max(np.abs(T[:3, 3])) <= self.trans_tol
        )

    def separation(self, moving: dict[str, np.ndarray], fixed: list[str]) -> tuple[bool, str]:
        """Paper §3 disassembled test of the moving parts at their poses against the fixed parts.

        Args:
            moving: moving part id -> (4, 4) pose.
            fixed: ids of the remaining (unmoved) parts.

        Returns:
            (separated, reason when not).
        """
        if not fixed:
            return True, ""
        mpts = np.vstack([apply_pose(T, self.geom(p).hull_vertices) for p, T in moving.items()])
        fpts = np.vstack([self.geom(p).hull_vertices for p in fixed])
        m_hull = trimesh.convex.convex_hull(mpts)
        f_hull = trimesh.convex.convex_hull(fpts)
        manager = trimesh.collision.CollisionManager()
        manager.add_object("fixed", f_hull)
        if manager.in_collision_single(m_hull):
            return False, "convex hull of the moving part(s) intersects the convex hull of the rest"
        mb = np.array([mpts.min(axis=0), mpts.max(axis=0)])
        fb = np.array([fpts.min(axis=0), fpts.max(axis=0)])
        if contains_box(fb, mb):
            return False, "bounding box of the moving part(s) lies inside that of the rest"
        if contains_box(mb, fb):
            return False, "bounding box of the moving part(s) contains that of the rest"
        return True, ""

    def pivots(self, moving: list[str], poses: list[dict[str, np.ndarray] | None]) -> tuple[dict[str, np.ndarray], bool]:
        """Part id -> the point of it that moves on a straight line between frames, and whether the
        moving parts share every frame (one rigid body): then the centre of mass of them all,
        else each part's own."""
        shared = len(moving) > 1 and all(p is None or all(np.array_equal(p[m], p[moving[0]]) for m in moving) for p in poses)
        if shared:
            gs = [self.geom(m) for m in moving]
            com = sum(g.mass * g.com for g in gs) / sum(g.mass for g in gs)
            return {m: com for m in moving}, True
        return {m: self.geom(m).com for m in moving}, False
