"""Independent plan checker: re-checks every saved frame of a plan, and the motion between
frames, with exact mesh distances.

The simulator measures contact on Warp SDF grids; this module shares no code with it. It works on
the original triangle meshes, in the input assembly's own frame and units, through trimesh (inside
tests, convex hulls), libigl (exact point-to-triangle distances on an AABB tree) and python-fcl
(exact mesh-to-mesh distances, GJK on convex hulls).

Each part's surface is sampled deterministically: the vertices of its mesh subdivided to
``CheckConfig.sample_edge``. At a pose, the depth of every sample of the moving part inside each
other part is its exact distance to that part's surface, and the same for the other part's samples
inside the moving one. A point may not go deeper than its own depth in the assembled state plus
the allowance ``(collision_margin + CheckConfig.tolerance) x units``, where the units (input units
per simulation unit) come from the assembly's size and the margin from the ``SimConfig``, never
from the plan. So a pair never penetrates beyond the paper's adaptive threshold max(initial, 0) +
margin (plus the sampling tolerance), and an overlap at rest is never deepened by more than that.

Between two saved frames a part moves with its centre of mass on a straight line and its rotation
by slerp (a group that shares its frames about their common centre of mass). Along that motion
poses are checked so that no point can cross its limit unseen: from each checked pose the part
advances by the smallest margin of any point to its limit plus the exact distance between the
two surfaces, and at least ``CheckConfig.motion_step``, so that nothing between two checked poses
exceeds them by more than half of it (an SDF is 1-Lipschitz): that is ``CheckConfig.tolerance``.

A successful disassembly step must end in a disassembled state (paper §3): the moving parts'
convex hull misses the convex hull of the remaining parts, and neither axis-aligned bounding box
contains the other. A successful sequence must have removed every part but its base.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import fcl
import igl
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly, InputError, load_assembly
from asmwarp.config import CheckConfig, SimConfig
from asmwarp.parts import BUILTIN_PREFIX

RIGID_TOLERANCE = 1e-5
"""Largest entry of |R^T R - I|, |det R - 1| and |last row - (0 0 0 1)| of a rigid frame [-]; the
identity test of frame 0 uses it for R, and times the assembly's bounding-box diagonal for t."""

STEP_CACHE = 256
"""Step checks a process keeps [-]: a step checked again with the same frames against the same
parts and tolerances (a planner's own re-check, then ``asmwarp check`` in the same process) gets
the same deterministic verdict without the work."""

GEOMETRY_CACHE = 32
"""Parts whose checker geometry (samples, distance trees) a process keeps for later checks [-]."""

ROUND_OFF = 1e-9
"""Depth beyond a point's limit that is still round-off, not a violation [simulation unit]: a
point that starts on the other part's surface and slides along it measures 1e-18 deep."""

OK_STATUSES = ("success", "already_free")
"""Step statuses that claim the parts came out, so they must end separated."""

FAILED_STATUSES = ("failure", "timeout", "exhausted", "error")
"""Step statuses of a step that did not remove its parts."""

UNPLANNED = "unplanned"
"""Status of an assembly step whose path from its start pose was not found: its frames (the
reversed removal) are still checked, and the plan can still be ``DISASSEMBLED``."""

DISASSEMBLED = "disassembled"
"""Plan status of a sequence that was taken apart completely while some assembly step is
``UNPLANNED``."""

PLAN_OK_STATUSES = ("success", DISASSEMBLED)
"""Plan statuses that claim the disassembly succeeded."""


# --------------------------------------------------------------------------------------------
# report


@dataclass
class StepCheck:
    """The check of one step of a plan.

    Lengths are in the input assembly's units.
    """

    index: int
    """Position of the step in its list."""
    kind: str
    """``"disassembly"`` (from ``plan["disassembly"]``) or ``"assembly"`` (``plan["assembly_steps"]``)."""
    parts: list[str]
    """The moving part ids."""
    status: str
    """The step's status as the plan states it."""
    frames: int = 0
    """Number of frames in the step."""
    frames_checked: int = 0
    """Frames whose penetration was measured (malformed frames are skipped)."""
    poses_checked: int = 0
    """Poses between frames whose penetration was measured, summed over pairs."""
    max_penetration: float = 0.0
    """Largest penetration depth over all frames and pairs [input units]."""
    max_frame: int | None = None
    """Frame index where ``max_penetration`` occurred (None when nothing penetrates)."""
    max_part: str | None = None
    """The other part of the pair where ``max_penetration`` occurred."""
    max_moving_part: str | None = None
    """The moving part of that pair."""
    threshold: dict[str, float] = field(default_factory=dict)
    """Other part id -> allowed penetration [input units] (the smallest over the moving parts)."""
    initial_penetration: dict[str, float] = field(default_factory=dict)
    """Other part id -> penetration in the assembled state [input units]."""
    violations: int = 0
    """Number of (frame, pair) penetrations above their threshold."""
    first_violation: dict[str, Any] | None = None
    """``{frame, moving, other, penetration, threshold}`` of the first violation, if any."""
    separated: bool | None = None
    """Whether the step's end pose (disassembly: last frame; assembly: first frame) is a
    disassembled state; None when it could not be tested."""
    separation_required: bool = False
    """Whether ``separated`` must be True for the plan to be valid."""
    separation_detail: str = ""
    """Why the end pose is not separated (empty when it is)."""
    problems: list[str] = field(default_factory=list)
    """What is wrong with this step (empty when it is valid)."""
    time_s: float = 0.0
    """Wall-clock time of this step's check [s]."""

    @property
    def valid(self) -> bool:
        return not self.problems

    @property
    def label(self) -> str:
        return f"{self.kind} step {self.index} [{', '.join(self.parts)}]"


@dataclass
class CheckReport:
    """The result of ``check_plan``. Lengths are in the input assembly's units."""

    valid: bool
    """True when no problem was found."""
    assembly: str
    """Name of the assembly checked against."""
    plan_status: str
    """The plan's top-level status."""
    steps: list[StepCheck]
    """Per-step results: disassembly steps, then assembly steps."""
    max_penetration: float
    """Largest penetration over all steps [input units]."""
    problems: list[str]
    """Every problem: plan-level ones, then each step's (prefixed with the step)."""
    notes: list[str] = field(default_factory=list)
    """Remarks that do not invalidate the plan."""
    units_per_sim_unit: float = 1.0
    """Input units per simulation unit, from the assembly's size [input unit / sim unit]."""
    collision_margin: float = SimConfig().collision_margin
    """The simulator's margin the thresholds use [sim unit]."""
    tolerance: float = CheckConfig().tolerance
    """The checker's sampling allowance beyond the paper's threshold [sim unit]."""
    points_per_part: dict[str, int] = field(default_factory=dict)
    """Surface points used for each part [-]."""
    time_s: float = 0.0
    """Wall-clock time of the check [s]."""

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict of the report (numbers as Python floats)."""
        d = asdict(self)
        for s, sd in zip(self.steps, d["steps"]):
            sd["valid"] = s.valid
        return d

    def format(self) -> str:
        """A readable multi-line summary."""
        frames = sum(s.frames_checked for s in self.steps)
        poses = sum(s.poses_checked for s in self.steps)
        head = "VALID" if self.valid else "INVALID"
        lines = [
            f"plan check: {head}  assembly {self.assembly!r}, plan status {self.plan_status}, "
            f"{len(self.steps)} step(s), {frames} frame(s) and {poses} pose(s) between them checked, "
            f"max penetration {self.max_penetration:.6g} ({self.time_s:.2f} s)"
        ]
        u = self.units_per_sim_unit
        lines.append(
            f"  limit per point = max(its depth at rest, 0) + ({self.collision_margin:g} + {self.tolerance:g}) x {u:g}"
            f" = max(depth at rest, 0) + {(self.collision_margin + self.tolerance) * u:.6g}"
        )
        for s in self.steps:
            mark = "ok " if s.valid else "BAD"
            if s.max_frame is not None:
                thr = s.threshold.get(s.max_part, float("nan"))
                where = f" at frame {s.max_frame} ({s.max_moving_part} vs {s.max_part}, threshold {thr:.6g})"
            else:
                where = ""
            if s.separated is None:
                sep = "separation not tested"
            else:
                sep = "separated" if s.separated else f"NOT separated ({s.separation_detail})"
                if not s.separation_required:
                    sep += " (not required)"
            lines.append(
                f"  {mark} {s.label} {s.status}: {s.frames_checked}/{s.frames} frames, "
                f"max penetration {s.max_penetration:.6g}{where}, {sep}"
            )
            for p in s.problems:
                lines.append(f"      - {p}")
        plan_level = [p for p in self.problems if not p.startswith(("disassembly step", "assembly step"))]
        if plan_level:
            lines.append("  plan problems:")
            lines.extend(f"    - {p}" for p in plan_level)
        if self.notes:
            lines.append("  notes:")
            lines.extend(f"    - {n}" for n in self.notes)
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# geometry


class _PartGeometry:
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


_GEOMETRY: OrderedDict[tuple[int, float], _PartGeometry] = OrderedDict()


def part_geometry(mesh: trimesh.Trimesh, edge: float) -> _PartGeometry:
    """The checker's geometry of a mesh sampled at ``edge`` [its units], shared by every check in
    this process (the ``GEOMETRY_CACHE`` most recently used): a planner's own re-check and the
    checks after it build each part's samples and trees once. Keyed by the mesh's content hash,
    so a moved or edited copy is a new entry."""
    key = (hash(mesh), float(edge))
    if key in _GEOMETRY:
        _GEOMETRY.move_to_end(key)
        return _GEOMETRY[key]
    geometry = _GEOMETRY[key] = _PartGeometry(mesh, edge)
    while len(_GEOMETRY) > GEOMETRY_CACHE:
        _GEOMETRY.popitem(last=False)
    return geometry


def _apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the (4, 4) transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]


def _apply_inverse(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the inverse of the rigid (4, 4) transform ``T``."""
    return (points - T[:3, 3]) @ T[:3, :3]


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def _boxes_overlap(a: np.ndarray, b: np.ndarray, pad: float) -> bool:
    """Whether (2, 3) boxes ``a`` and ``b`` overlap after growing ``b`` by ``pad``."""
    return bool(np.all(a[0] <= b[1] + pad) and np.all(b[0] - pad <= a[1]))


def _contains_box(outer: np.ndarray, inner: np.ndarray) -> bool:
    return bool(np.all(outer[0] <= inner[0]) and np.all(inner[1] <= outer[1]))


@dataclass
class _Motion:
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
    def between(cls, T0: np.ndarray, T1: np.ndarray, pivot: np.ndarray, points: np.ndarray) -> "_Motion":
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


class _PairState:
    """The penetration limits of one (moving, other) pair of a step, per surface point."""

    def __init__(self, checker: "_Checker", a: str, b: str):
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


class _Checker:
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
        self._geom: dict[str, _PartGeometry] = {}

    def geom(self, pid: str) -> _PartGeometry:
        if pid not in self._geom:
            mesh = self.assembly.parts[self.assembly.index(pid)].mesh
            self._geom[pid] = part_geometry(mesh, self.config.sample_edge * self.units)
        return self._geom[pid]

    def measure(self, pair: _PairState, T: np.ndarray, contained: bool) -> tuple[float, float, float]:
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
        box_a = _apply(T, ga.corners)
        box_a = np.array([box_a.min(axis=0), box_a.max(axis=0)])
        if not _boxes_overlap(box_a, gb.bounds, self.pad):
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
            (pair.clear_ab, pair.limit_ab, lambda p: _apply(T, p), ga, gb),
            (pair.clear_ba, pair.limit_ba, lambda p: _apply_inverse(T, p), gb, ga),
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
        mpts = np.vstack([_apply(T, self.geom(p).hull_vertices) for p, T in moving.items()])
        fpts = np.vstack([self.geom(p).hull_vertices for p in fixed])
        m_hull = trimesh.convex.convex_hull(mpts)
        f_hull = trimesh.convex.convex_hull(fpts)
        manager = trimesh.collision.CollisionManager()
        manager.add_object("fixed", f_hull)
        if manager.in_collision_single(m_hull):
            return False, "convex hull of the moving part(s) intersects the convex hull of the rest"
        mb = np.array([mpts.min(axis=0), mpts.max(axis=0)])
        fb = np.array([fpts.min(axis=0), fpts.max(axis=0)])
        if _contains_box(fb, mb):
            return False, "bounding box of the moving part(s) lies inside that of the rest"
        if _contains_box(mb, fb):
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


# --------------------------------------------------------------------------------------------
# structure


def parse_matrix(value: Any) -> tuple[np.ndarray | None, str]:
    """A (4, 4) float matrix from JSON, or (None, reason)."""
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None, "is not a 4x4 array of numbers"
    if T.shape != (4, 4):
        return None, f"has shape {T.shape}, not 4x4"
    if not np.all(np.isfinite(T)):
        return None, "has NaN or infinite entries"
    err_row = float(np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])))
    if err_row > RIGID_TOLERANCE:
        return None, f"is not rigid: last row {T[3].tolist()} is not [0, 0, 0, 1]"
    R = T[:3, :3]
    err_orth = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err_orth > RIGID_TOLERANCE:
        return None, f"is not rigid: rotation is not orthonormal (max |R^T R - I| = {err_orth:.3g} > {RIGID_TOLERANCE:g})"
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > RIGID_TOLERANCE:
        return None, f"is not rigid: det R = {det:.6g}, not +1 (a reflection)"
    return T, ""


def _fmt(x: float) -> str:
    return f"{x:.6g}"



# --------------------------------------------------------------------------------------------
# public API


def plan_units(assembly: Assembly, sim: SimConfig = SimConfig()) -> float:
    """Input units per simulation unit of an assembly [input unit / sim unit]: the longest edge of
    its bounding box over ``SimConfig.box_size``, the normalisation every planner applies."""
    lo, hi = assembly.bounds()
    return float(np.max(hi - lo)) / sim.box_size


class CheckDeadline(Exception):
    """A step check ran past the deadline it was given: the step is not judged either way."""


class StepVerifier:
    """The checker of one assembly, with its geometry caches: ``check_plan`` uses it for every
    step, and the planners re-check a candidate step with it before they report it.

    Its tolerances come from the assembly (its size sets the units) and the configurations,
    never from the plan it judges: a pair may penetrate by max(initial, 0) + collision_margin +
    ``CheckConfig.tolerance`` simulation units, and no surface point deeper than its own depth
    in the assembled state plus the same allowance.
    """

    def __init__(self, assembly: Assembly, config: CheckConfig = CheckConfig(), sim: SimConfig = SimConfig()):
        self.assembly = assembly
        self.config = config
        self.units = plan_units(assembly, sim)
        """Input units per simulation unit."""
        self.margin = sim.collision_margin
        """[sim unit]."""
        self.allowance = (sim.collision_margin + config.tolerance) * self.units
        """Penetration allowed beyond the assembled state's [input units]."""
        diag = float(np.linalg.norm(np.ptp(assembly.bounds(), axis=0)))
        self.checker = _Checker(assembly, config, self.units, self.allowance,
                                trans_tol=RIGID_TOLERANCE * max(diag, self.units))
        self.known = set(assembly.part_ids)

    def check_step(self, step: dict, present: list[str], kind: str = "disassembly", index: int = 0,
                   seen_at: dict[str, int] | None = None, deadline: float | None = None) -> StepCheck:
        """Check one step against the parts around it.

        Args:
            step: a step dict of the plan schema.
            present: for a disassembly step, the parts still present (its moving ones
                included); for an assembly step, the parts already placed.
            kind: ``"disassembly"`` or ``"assembly"``.
            index: the step's position in its list (for messages).
            seen_at: part id -> index of the step that already removed (placed) it; updated.
            deadline: a ``time.perf_counter()`` value: a check still running then raises
                ``CheckDeadline`` (a planner's budget bounds the checks of its candidates too);
                None: no limit.
        """
        seen_at = {} if seen_at is None else seen_at
        key = None
        if isinstance(step, dict) and not any(p in seen_at for p in step.get("parts", []) or []):
            key = _step_key(self, step, present, kind)
            if key in _STEPS:
                _STEPS.move_to_end(key)
                done = replace(_STEPS[key], index=index, problems=list(_STEPS[key].problems))
                if done.status in OK_STATUSES + (UNPLANNED,):
                    for p in done.parts:
                        seen_at.setdefault(p, index)
                return done
        done = _check_step(self.checker, step, index, kind, present, seen_at, self.known, deadline)
        if key is not None:
            _STEPS[key] = replace(done, problems=list(done.problems))
            while len(_STEPS) > STEP_CACHE:
                _STEPS.popitem(last=False)
        return done


_STEPS: OrderedDict[str, StepCheck] = OrderedDict()


def clear_caches() -> None:
    """Forget every kept step verdict and part geometry (``STEP_CACHE``, ``GEOMETRY_CACHE``), so
    that the next check does all of its work (a benchmark that times it)."""
    _STEPS.clear()
    _GEOMETRY.clear()


def _step_key(verifier: StepVerifier, step: dict, present: list[str], kind: str) -> str | None:
    """A digest of everything a step's check depends on: the assembly's parts, the tolerances, the
    parts around it, and the step's parts, status and frames; None when the step is not JSON."""
    try:
        payload = json.dumps([verifier.assembly.name, [hash(verifier.assembly.parts[verifier.assembly.index(p)].mesh)
                                                        for p in present if p in verifier.known],
                              verifier.units, verifier.allowance, asdict(verifier.config), kind, list(present),
                              step.get("parts"), step.get("status"), step.get("frames"), step.get("times")],
                             default=lambda a: np.asarray(a).tolist())
    except (TypeError, ValueError):
        return None
    return hashlib.sha256(payload.encode()).hexdigest()


def check_plan(plan: dict, assembly: Assembly, config: CheckConfig = CheckConfig(),
               sim: SimConfig = SimConfig()) -> CheckReport:
    """Re-check every step of a plan, its frames and the motion between them, against the
    assembly's meshes with exact distances.

    Args:
        plan: a plan dict (schema ``asmwarp.plan/1``, see ``asmwarp/schemas/plan.schema.json``);
            frames are (4, 4) row-major rigid transforms from a moving part's assembled coordinates
            to world coordinates, in the input assembly's units.
        assembly: the assembly the plan was made for, in the same frame and units (see
            ``load_plan_assembly``).
        config: the checker's sampling.
        sim: the simulation parameters whose ``collision_margin`` and ``box_size`` set the
            threshold; the plan's own copies are never read.

    Returns:
        A ``CheckReport``; ``valid`` is False when any frame is malformed, any point penetrates
        beyond its limit at a frame or between two, a successful disassembly step does not end
        separated, a part id is unknown or removed twice, the plan claims success while a step
        failed, or a successful sequence leaves more than its base in place.
    """
    t_start = time.perf_counter()
    problems: list[str] = []
    notes: list[str] = []

    if not isinstance(plan, dict):
        raise TypeError(f"plan must be a dict, got {type(plan).__name__}")
    plan_status = str(plan.get("status", "?"))
    if plan.get("schema") not in (None, "asmwarp.plan/1"):
        problems.append(f"schema is {plan.get('schema')!r}, not 'asmwarp.plan/1'")

    verifier = StepVerifier(assembly, config, sim)
    units, checker, known = verifier.units, verifier.checker, verifier.known
    asm_info = plan.get("assembly") if isinstance(plan.get("assembly"), dict) else {}
    stated = asm_info.get("units_per_sim_unit")
    if isinstance(stated, (int, float)) and not math.isclose(float(stated), units, rel_tol=1e-6):
        notes.append(f"the plan states {float(stated):.6g} input units per simulation unit; the assembly's size gives "
                     f"{units:.6g}, which the check uses")
    cfg = plan.get("config") if isinstance(plan.get("config"), dict) else {}
    sim_cfg = cfg.get("sim") if isinstance(cfg.get("sim"), dict) else {}
    stated_margin = sim_cfg.get("collision_margin")
    if isinstance(stated_margin, (int, float)) and float(stated_margin) != sim.collision_margin:
        notes.append(f"the plan's own collision_margin {float(stated_margin):g} is not used; the check's is {sim.collision_margin:g}")

    # the parts the plan is about
    plan_parts = plan.get("parts")
    if isinstance(plan_parts, list) and plan_parts:
        missing = [p for p in plan_parts if p not in known]
        for p in missing:
            problems.append(f"plan part {p!r} is not in assembly {assembly.name!r} (parts: {', '.join(assembly.part_ids)})")
        universe = [p for p in assembly.part_ids if p in set(plan_parts)]
        extra = [p for p in assembly.part_ids if p not in set(plan_parts)]
        if extra:
            notes.append(f"assembly parts not in the plan's part list are ignored: {', '.join(extra)}")
    else:
        universe = list(assembly.part_ids)

    steps_out: list[StepCheck] = []

    disassembly = plan.get("disassembly")
    if not isinstance(disassembly, list):
        problems.append("plan has no 'disassembly' list")
        disassembly = []
    assembly_steps = plan.get("assembly_steps", []) or []
    if not isinstance(assembly_steps, list):
        problems.append("'assembly_steps' is not a list")
        assembly_steps = []

    # disassembly: parts removed by earlier steps are absent
    removed_at: dict[str, int] = {}
    present = list(universe)
    for i, step in enumerate(disassembly):
        sc = verifier.check_step(step, present, "disassembly", i, removed_at)
        steps_out.append(sc)
        if sc.status in OK_STATUSES:
            for p in sc.parts:
                if p in present:
                    present.remove(p)

    # assembly: the parts no assembly step moves (the base) are in place from the start, and
    # each step adds its parts to the fixed set of the steps after it
    placed_at: dict[str, int] = {}
    stepped = {p for step in assembly_steps if isinstance(step, dict) for p in step.get("parts", []) or []}
    placed: list[str] = [p for p in universe if p not in stepped] if assembly_steps else []
    for i, step in enumerate(assembly_steps):
        sc = verifier.check_step(step, placed, "assembly", i, placed_at)
        steps_out.append(sc)
        if sc.status in OK_STATUSES + (UNPLANNED,):
            for p in sc.parts:
                if p in known and p not in placed:
                    placed.append(p)

    if plan_status in PLAN_OK_STATUSES:
        for sc in steps_out:
            allowed = OK_STATUSES + ((UNPLANNED,) if plan_status == DISASSEMBLED and sc.kind == "assembly" else ())
            if sc.status not in allowed:
                problems.append(f"plan status is {plan_status} but {sc.label} has status {sc.status}")
        if "sequence" in plan and len(present) > 1:
            problems.append(f"plan status is {plan_status} but {len(present)} parts were never removed "
                            f"({', '.join(present)}); a sequence leaves only its base")
        if assembly_steps:
            unplaced = [p for p in universe if p in removed_at and p not in placed_at]
            if unplaced:
                problems.append(f"plan status is {plan_status} but no assembly step places {', '.join(unplaced)}")
        if plan_status == DISASSEMBLED and not any(sc.status == UNPLANNED for sc in steps_out):
            notes.append("plan status is disassembled although every assembly step is planned")

    for sc in steps_out:
        problems.extend(f"{sc.label}: {p}" for p in sc.problems)

    max_pen = max((s.max_penetration for s in steps_out), default=0.0)
    return CheckReport(
        valid=not problems,
        assembly=assembly.name,
        plan_status=plan_status,
        steps=steps_out,
        max_penetration=max_pen,
        problems=problems,
        notes=notes,
        units_per_sim_unit=units,
        collision_margin=verifier.margin,
        tolerance=config.tolerance,
        points_per_part={p: len(g.points) for p, g in checker._geom.items()},
        time_s=time.perf_counter() - t_start,
    )


def _walk_pair(checker: _Checker, pair: _PairState, run: list[dict[str, np.ndarray]],
               motions: dict[str, list[_Motion]], first_frame: int, sc: StepCheck, budget: list[int],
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
            elif not _boxes_overlap(ma.box(), checker.geom(b).bounds, checker.pad):
                walk = False  # the whole motion stays clear of b's box: only the frame is measured
        if first is not None:
            pair.reset()  # after a pair's first violation only its frames are measured, in full
        s = 0.0
        while True:
            Ta = run[f][a] if s == 0.0 else ma.at(s)
            Tb = None if b not in run[f] else (run[f][b] if s == 0.0 else mb.at(s))
            T = Ta if Tb is None else _rigid_inverse(Tb) @ Ta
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


def _check_step(
    checker: _Checker,
    step: Any,
    index: int,
    kind: str,
    context: list[str],
    seen_at: dict[str, int],
    known: set[str],
    deadline: float | None = None,
) -> StepCheck:
    """Check one step.

    Args:
        checker: geometry caches and tolerances.
        step: the step dict.
        index: its position in its list.
        kind: ``"disassembly"`` or ``"assembly"``.
        context: for disassembly, the parts still present (moving ones included); for assembly,
            the parts already placed. Not modified.
        seen_at: part id -> index of the step that already removed (placed) it; updated.
        known: the assembly's part ids.
        deadline: see ``StepVerifier.check_step``.
    """
    t0 = time.perf_counter()
    if not isinstance(step, dict):
        sc = StepCheck(index=index, kind=kind, parts=[], status="?")
        sc.problems.append(f"is not an object (got {type(step).__name__})")
        return sc
    parts = step.get("parts")
    status = str(step.get("status", "?"))
    sc = StepCheck(index=index, kind=kind, parts=[str(p) for p in parts] if isinstance(parts, list) else [], status=status)
    if not isinstance(parts, list) or not parts:
        sc.problems.append("has no moving parts ('parts' must be a non-empty list)")
        return sc
    verb = "removed" if kind == "disassembly" else "placed"
    geometry_ok = True
    for p in sc.parts:
        if p not in known:
            sc.problems.append(f"unknown part id {p!r} (assembly parts: {', '.join(sorted(known))})")
            geometry_ok = False
        elif p in seen_at:
            sc.problems.append(f"part {p!r} is {verb} more than once ({kind} steps {seen_at[p]} and {index})")
        elif kind == "disassembly" and p not in context:
            sc.problems.append(f"part {p!r} is not part of the plan's assembly")
            geometry_ok = False
    if len(set(sc.parts)) != len(sc.parts):
        sc.problems.append("lists a part more than once")
    if status in OK_STATUSES + (UNPLANNED,):
        for p in sc.parts:
            if p in known and p not in seen_at:
                seen_at[p] = index

    frames = step.get("frames")
    if not isinstance(frames, list):
        sc.problems.append("has no 'frames' list")
        frames = []
    sc.frames = len(frames)
    times = step.get("times")
    if isinstance(times, list) and len(times) != len(frames):
        sc.problems.append(f"has {len(times)} times for {len(frames)} frames")
    if not geometry_ok:
        sc.time_s = time.perf_counter() - t0
        return sc

    moving = list(dict.fromkeys(sc.parts))
    fixed = [p for p in context if p not in moving]

    # parse and validate every frame
    parsed: list[dict[str, np.ndarray] | None] = []
    for f, frame in enumerate(frames):
        if not isinstance(frame, dict):
            sc.problems.append(f"frame {f}: is not an object of part id -> 4x4")
            parsed.append(None)
            continue
        poses: dict[str, np.ndarray] = {}
        bad = False
        for p in moving:
            if p not in frame:
                sc.problems.append(f"frame {f}: no matrix for moving part {p!r}")
                bad = True
                continue
            T, why = parse_matrix(frame[p])
            if T is None:
                sc.problems.append(f"frame {f}: matrix for {p!r} {why}")
                bad = True
            else:
                poses[p] = T
        for p, val in frame.items():
            if p in moving:
                continue
            if p not in known:
                sc.problems.append(f"frame {f}: matrix for unknown part id {p!r}")
                continue
            T, why = parse_matrix(val)
            if T is None or not checker.is_identity(T):
                sc.problems.append(f"frame {f}: moves {p!r}, which is not a moving part of this step")
        parsed.append(None if bad else poses)

    if not frames:
        if status == "already_free" and kind == "disassembly":
            # nothing moved: the assembled state itself must be disassembled
            parsed = [{p: np.eye(4) for p in moving}]
        else:
            sc.problems.append("has no frames")

    # the assembled state: frame 0 of a disassembly step, the last frame of an assembly step
    end_index = 0 if kind == "disassembly" else len(parsed) - 1
    if frames and parsed[end_index] is not None:
        for p, T in parsed[end_index].items():
            if not checker.is_identity(T):
                which = "frame 0" if kind == "disassembly" else f"last frame ({end_index})"
                sc.problems.append(f"{which} is not the identity (assembled state) for {p!r}")

    # the motion is checked along each run of well-formed frames: a malformed frame breaks the
    # run (it is reported above), and the runs on either side are checked on their own
    pivots, rigid = checker.pivots(moving, parsed)
    pairs: list[tuple[str, str]] = [(m, f) for m in moving for f in fixed]
    if not rigid:  # moving parts that share every frame keep their relative pose
        pairs += [(a, b) for i, a in enumerate(moving) for b in moving[i + 1 :]]
    states = {pr: _PairState(checker, *pr) for pr in pairs}
    for (_, b), st in states.items():
        sc.initial_penetration[b] = max(sc.initial_penetration.get(b, 0.0), st.initial)
        sc.threshold[b] = min(sc.threshold.get(b, math.inf), st.threshold)

    runs: list[tuple[int, list[dict[str, np.ndarray]]]] = []
    for f, poses in enumerate(parsed):
        if poses is None:
            continue
        if runs and runs[-1][0] + len(runs[-1][1]) == f:
            runs[-1][1].append(poses)
        else:
            runs.append((f, [poses]))
    sc.frames_checked = sum(len(r) for _, r in runs)

    budget = [0]
    first_violation = None
    for start, run in runs:
        motions = {m: [_Motion.between(run[k][m], run[k + 1][m], pivots[m], checker.geom(m).points)
                       for k in range(len(run) - 1)] for m in moving}
        for st in states.values():
            fv = _walk_pair(checker, st, run, {p: motions[p] for p in (st.a, st.b) if p in motions}, start, sc, budget,
                            deadline)
            if fv is not None and (first_violation is None or (fv["frame"], fv["s"]) < (first_violation["frame"], first_violation["s"])):
                first_violation = fv
    if budget[0] > checker.config.max_poses:
        sc.problems.append(f"needs more than {checker.config.max_poses} checked poses (CheckConfig.max_poses): not checked")
    if first_violation is not None:
        fv = first_violation
        sc.first_violation = fv
        where = f"frame {fv['frame']}" if fv["s"] == 0.0 else f"between frames {fv['frame']} and {fv['frame'] + 1} (s = {fv['s']:.3f})"
        sc.problems.append(
            f"{where}: {fv['moving']!r} penetrates {fv['other']!r} by {_fmt(fv['penetration'])}, a point "
            f"{_fmt(fv['excess'])} beyond its limit (its depth at rest + {_fmt(checker.allowance)}; pair threshold "
            f"{_fmt(fv['threshold'])}) ({sc.violations} violation(s); worst {_fmt(sc.max_penetration)} "
            f"at frame {sc.max_frame}, {sc.max_moving_part!r} vs {sc.max_part!r})"
        )

    # separation at the end of the path
    sep_index = len(parsed) - 1 if kind == "disassembly" else 0
    sc.separation_required = kind == "disassembly" and status in OK_STATUSES
    if parsed and parsed[sep_index] is not None:
        sc.separated, sc.separation_detail = checker.separation(parsed[sep_index], fixed)
        if sc.separation_required and not sc.separated:
            sc.problems.append(f"ends at frame {sep_index} not disassembled: {sc.separation_detail}")
    elif sc.separation_required:
        sc.problems.append("separation cannot be tested: the final frame is malformed or missing")

    sc.time_s = time.perf_counter() - t0
    return sc


def load_plan_assembly(plan: dict, override: str | os.PathLike | None = None) -> Assembly:
    """The assembly a plan refers to.

    Args:
        plan: a plan dict.
        override: an assembly folder to use instead of the plan's ``assembly.source``.

    Returns:
        The assembly in its input frame and units (no normalisation), open meshes accepted.

    Raises:
        InputError: the source is missing, unknown or cannot be read.
    """
    if override is not None:
        return load_assembly(override, allow_open=True)
    info = plan.get("assembly") if isinstance(plan, dict) else None
    source = info.get("source") if isinstance(info, dict) else None
    if not isinstance(source, str) or not source:
        raise InputError("<plan>", "names no assembly source (assembly.source); pass the assembly folder explicitly")
    if source.startswith(BUILTIN_PREFIX):
        from asmwarp.fixtures import builtin_assembly

        return builtin_assembly(source)
    path = Path(source)
    if not path.exists():
        raise InputError(
            source, "the plan's assembly source does not exist (it was built in code, or moved); pass the assembly folder explicitly"
        )
    return load_assembly(path, allow_open=True)
