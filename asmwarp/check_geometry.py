"""The exact geometry of the independent checker (``asmwarp.check``): each part's surface
samples and distance trees, the penetration limits of a pair of parts per surface point, and the
walk along the motion between two saved frames that no point can cross its limit unseen in.

It shares no code with the simulator: exact distances on the triangle meshes (libigl's AABB
tree, python-fcl), in the input assembly's own frame and units.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import fcl
import igl
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly
from asmwarp.check_report import StepCheck
from asmwarp.config import CheckConfig
from asmwarp.plan import RIGID_TOLERANCE

GEOMETRY_CACHE = 32
"""Parts whose checker geometry (samples, distance trees) a process keeps for later checks [-]."""

ROUND_OFF = 1e-9
"""Depth beyond a point's limit that is still round-off, not a violation [simulation unit]: a
point that starts on the other part's surface and slides along it measures 1e-18 deep."""



class PartGeometry:
    """Cached per-part data, all in the part's assembled coordinates [input units]: surface
    points, an inside test, an exact distance query, bounds, convex hull and an FCL mesh."""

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
        self.bounds = np.asarray(mesh.bounds, dtype=np.float64)
        """(2, 3) axis-aligned bounds [input units]."""
        self.corners = trimesh.bounds.corners(self.bounds)
        """(8, 3) corners of the bounds [input units]."""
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
        self._hull: np.ndarray | None = None

    @property
    def hull_vertices(self) -> np.ndarray:
        """(H, 3) vertices of the convex hull [input units]."""
        if self._hull is None:
            self._hull = np.asarray(self.mesh.convex_hull.vertices, dtype=np.float64)
        return self._hull

    def signed(self, points: np.ndarray) -> np.ndarray:
        """(N,) exact signed distance of ``points`` (N, 3), this part's coordinates, to its surface
        [input units]: positive inside (the depth), negative outside."""
        if not len(points):
            return np.zeros(0)
        sq = self._tree.squared_distance(self._verts, self._faces, np.ascontiguousarray(points))[0]
        distance = np.sqrt(np.maximum(sq, 0.0))
        return np.where(self.mesh.contains(points), distance, -distance)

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


def apply_inverse(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the inverse of the rigid (4, 4) transform ``T``."""
    return (points - T[:3, 3]) @ T[:3, :3]


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def boxes_overlap(a: np.ndarray, b: np.ndarray, pad: float) -> bool:
    """Whether (2, 3) boxes ``a`` and ``b`` overlap after growing ``b`` by ``pad``."""
    return bool(np.all(a[0] <= b[1] + pad) and np.all(b[0] - pad <= a[1]))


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
    radius: float
    """Largest distance of a surface point from the pivot [input units]."""

    @classmethod
    def between(cls, T0: np.ndarray, T1: np.ndarray, pivot: np.ndarray, points: np.ndarray) -> "Motion":
        start = T0[:3, :3] @ pivot + T0[:3, 3]
        shift = T1[:3, :3] @ pivot + T1[:3, 3] - start
        rotvec = Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec()
        arm = (points - pivot) @ T0[:3, :3].T
        angle = float(np.linalg.norm(rotvec))
        axis = rotvec / angle if angle > 0.0 else np.zeros(3)
        reach = float(np.max(np.linalg.norm(np.cross(arm, axis), axis=1))) if angle > 0.0 else 0.0
        radius = float(np.max(np.linalg.norm(arm, axis=1)))
        return cls(T0, pivot, start, shift, rotvec, reach, radius)

    @property
    def length(self) -> float:
        """Bound on the path length of any surface point over the whole motion [input units]."""
        return float(np.linalg.norm(self.shift)) + float(np.linalg.norm(self.rotvec)) * self.reach

    def at(self, s: float) -> np.ndarray:
        """(4, 4) pose at parameter s in [0, 1]."""
        R = Rotation.from_rotvec(s * self.rotvec).as_matrix() @ self.T0[:3, :3]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.start + s * self.shift - R @ self.pivot
        return T

    def box(self) -> np.ndarray:
        """(2, 3) world box holding every point of the part along the whole motion."""
        ends = np.array([self.start, self.start + self.shift])
        return np.array([ends.min(axis=0) - self.radius, ends.max(axis=0) + self.radius])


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
        self.limit_ba = self.init_ba + checker.allowance
        self.reset()

    def reset(self) -> None:
        """Forget every point's clearance: the next pose measures them all."""
        self.travel = 0.0
        """How far any point may have moved since the run began [input units]."""
        self.clear_ab = np.zeros(len(self.limit_ab))
        """(Na,) ``travel`` at which each of a's points could first reach its limit."""
        self.clear_ba = np.zeros(len(self.limit_ba))
        """(Nb,) the same for b's points."""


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

    def measure(self, pair: PairState, T: np.ndarray, contained: bool) -> tuple[float, float, float]:
        """Part ``pair.a`` placed by ``T`` in part ``pair.b``'s assembled coordinates.

        Only the points that may have reached their limits since they were last measured (their
        clearance ``pair.clear_*`` is used up by ``pair.travel``) are measured again, with exact
        signed distances, and get a new clearance: the distance they may move before they could.

        Args:
            contained: whether one part may lie wholly inside the other (the first pose of a run
                of frames); elsewhere the motion is continuous from a pose that was measured, so
                surfaces that do not meet mean that no point is inside.

        Returns:
            (penetration, excess, advance) [input units]: the deepest measured point of either
            part inside the other; the largest amount by which a measured point exceeds its limit
            (its depth in the assembled state plus the allowance; > 0 is a violation); and how far
            every point may move before one could reach its limit.
        """
        ga, gb = self.geom(pair.a), self.geom(pair.b)
        box_a = apply_pose(T, ga.corners)
        box_a = np.array([box_a.min(axis=0), box_a.max(axis=0)])
        if not boxes_overlap(box_a, gb.bounds, self.pad):
            return 0.0, -self.allowance, self.allowance
        gap = self.distance(pair.a, pair.b, T)
        if gap > 0.0 and not contained:
            # no surface point is inside: each may move the gap plus its own limit
            np.maximum(pair.clear_ab, pair.travel + gap + pair.limit_ab, out=pair.clear_ab)
            np.maximum(pair.clear_ba, pair.travel + gap + pair.limit_ba, out=pair.clear_ba)
            return 0.0, -self.allowance, self.allowance + gap
        # only the points whose clearance the motion has used up are measured, each with its exact
        # signed distance; a point far from the other part gets a clearance as large
        pen, excess, advance = 0.0, -self.allowance, math.inf
        for clear, limit, place, mine, other in (
            (pair.clear_ab, pair.limit_ab, lambda p: apply_pose(T, p), ga, gb),
            (pair.clear_ba, pair.limit_ba, lambda p: apply_inverse(T, p), gb, ga),
        ):
            due = np.flatnonzero(clear <= pair.travel)
            if len(due):
                sd = other.signed(place(mine.points[due]))
                clear[due] = pair.travel + limit[due] - sd
                pen = max(pen, float(sd.max(initial=0.0)))
                excess = max(excess, float(np.max(sd - limit[due])))
            advance = min(advance, float(clear.min(initial=math.inf)) - pair.travel)
        return pen, excess, max(advance, 0.0)

    def distance(self, a: str, b: str, T: np.ndarray) -> float:
        """Exact distance between the surfaces of ``a`` placed by ``T`` in ``b``'s assembled
        coordinates and ``b`` (FCL on the triangle meshes); 0 when they touch or cross."""
        ga, gb = self.geom(a), self.geom(b)
        ga.fcl.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        gb.fcl.setTransform(fcl.Transform())
        return max(float(fcl.distance(ga.fcl, gb.fcl, fcl.DistanceRequest(), fcl.DistanceResult())), 0.0)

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


class CheckDeadline(Exception):
    """A step check ran past the deadline it was given: the step is not judged either way."""


def walk_pair(checker: ExactChecker, pair: PairState, run: list[dict[str, np.ndarray]],
               motions: dict[str, list[Motion]], first_frame: int, sc: StepCheck, budget: list[int],
               deadline: float | None = None) -> dict[str, Any] | None:
    """Check one pair along a run of well-formed frames: at every frame, and between frames at
    poses spaced so that no point can reach its limit unseen (each advance is the points' least
    margin to their limits plus the exact surface distance, at least ``motion_step``). Updates ``sc``'s maxima and
    counts; returns the pair's first violation, or None.

    Args:
        run: the frames, part id -> (4, 4) pose of each moving part.
        motions: moving part id -> its motion over each interval of ``run`` (len(run) - 1).
        first_frame: the index of ``run[0]`` among the step's frames.
        budget: [poses checked so far in the step]; updated.
        deadline: a ``time.perf_counter()`` past which the walk raises ``CheckDeadline``.
    """
    a, b = pair.a, pair.b
    first = None
    pair.reset()
    for f in range(len(run)):
        last = f == len(run) - 1
        ma = None if last else motions[a][f]
        mb = None if (last or b not in motions) else motions[b][f]
        length = 0.0
        walk = True
        if ma is not None:
            length = ma.length
            if mb is not None:
                span = float(np.linalg.norm(ma.start - mb.start)) + ma.radius + mb.radius
                length += float(np.linalg.norm(mb.shift)) + float(np.linalg.norm(mb.rotvec)) * span
            elif not boxes_overlap(ma.box(), checker.geom(b).bounds, checker.pad):
                walk = False  # the whole motion stays clear of b's box: only the frame is measured
        if first is not None:
            pair.reset()  # after a pair's first violation only its frames are measured, in full
        s = 0.0
        while True:
            Ta = run[f][a] if s == 0.0 else ma.at(s)
            Tb = None if b not in run[f] else (run[f][b] if s == 0.0 else mb.at(s))
            T = Ta if Tb is None else rigid_inverse(Tb) @ Ta
            if deadline is not None and time.perf_counter() > deadline:
                raise CheckDeadline(f"step not judged by its deadline ({budget[0]} poses checked)")
            pen, excess, advance = checker.measure(pair, T, contained=f == 0 and s == 0.0)
            budget[0] += 1
            if s > 0.0:
                sc.poses_checked += 1
            if pen > sc.max_penetration:
                sc.max_penetration, sc.max_frame, sc.max_part, sc.max_moving_part = pen, first_frame + f, b, a
            if excess > checker.round_off:
                sc.violations += 1
                if first is None:
                    first = {"frame": first_frame + f, "s": s, "moving": a, "other": b, "penetration": pen,
                             "threshold": pair.threshold, "excess": excess}
            if not walk or length <= 0.0 or first is not None or budget[0] > checker.config.max_poses:
                pair.travel += length * (1.0 - s)
                break
            ds = min(max(advance, checker.motion_step) / length, 1.0 - s)
            s += ds
            pair.travel += ds * length
            if s >= 1.0:
                break  # the next frame starts the next interval
    return first


