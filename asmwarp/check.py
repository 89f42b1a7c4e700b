"""Independent plan checker: re-checks every saved frame of a plan with exact mesh distances.

The simulator measures contact on Warp SDF grids; this module shares no code with it. It works on
the original triangle meshes, in the input assembly's own frame and units, through trimesh
(closest points, signed distance, convex hulls) and python-fcl (GJK on convex hulls through
``trimesh.collision.CollisionManager``).

For every frame of every step, each moving part is placed by its 4x4 frame and its penetration into
each fixed part is measured in both directions:

* surface points of the moving part (a fixed-seed sample plus its vertices) are mapped into the
  world and their depth inside the fixed mesh is its signed distance (positive inside);
* surface points of the fixed part are mapped by the inverse frame into the moving part's
  assembled coordinates and measured against the moving mesh.

Points outside the other mesh's (padded) bounding box are culled before the exact query.
A pair's penetration must stay within ``max(initial, 0) + (collision_margin + tolerance) *
units_per_sim_unit`` (the simulator's adaptive threshold plus an allowance for its SDF error),
where *initial* is the penetration in the assembled state. A successful disassembly step must end
in a disassembled state (paper §3): the moving parts' convex hull misses the convex hull of the
remaining parts, and neither axis-aligned bounding box contains the other.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from asmwarp.assembly import Assembly, InputError, load_assembly
from asmwarp.config import CheckConfig, SimConfig

RIGID_TOLERANCE = 1e-5
"""Largest entry of |R^T R - I|, |det R - 1| and |last row - (0 0 0 1)| of a rigid frame [-]; the
identity test of frame 0 uses it for R, and times the assembly's bounding-box diagonal for t."""

SAMPLE_SEED = 0
"""Seed of the surface sampling, so that a check is reproducible [-]."""

OK_STATUSES = ("success", "already_free")
"""Step statuses that claim the parts came out, so they must end separated."""

FAILED_STATUSES = ("failure", "timeout", "exhausted", "error")
"""Step statuses of a step that did not remove its parts."""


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
    """Input units per simulation unit, as the plan states [input unit / sim unit]."""
    collision_margin: float = SimConfig().collision_margin
    """The simulator's margin the thresholds use [sim unit]."""
    tolerance: float = CheckConfig().tolerance
    """The checker's allowance for SDF error [sim unit]."""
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
        head = "VALID" if self.valid else "INVALID"
        lines = [
            f"plan check: {head}  assembly {self.assembly!r}, plan status {self.plan_status}, "
            f"{len(self.steps)} step(s), {frames} frame(s) checked, "
            f"max penetration {self.max_penetration:.6g} ({self.time_s:.2f} s)"
        ]
        u = self.units_per_sim_unit
        lines.append(
            f"  threshold per pair = max(initial, 0) + ({self.collision_margin:g} + {self.tolerance:g}) x {u:g}"
            f" = max(initial, 0) + {(self.collision_margin + self.tolerance) * u:.6g}"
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
    """Cached per-part data: surface points, proximity query, bounds and convex hull.

    All in the part's assembled coordinates [input units].
    """

    def __init__(self, mesh: trimesh.Trimesh, samples: int, seed: int):
        self.mesh = mesh
        rng = np.random.default_rng(seed)
        sampled, _ = trimesh.sample.sample_surface(mesh, samples, seed=rng)
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        if len(verts) > samples:
            verts = verts[np.sort(rng.choice(len(verts), size=samples, replace=False))]
        self.points = np.vstack([np.asarray(sampled, dtype=np.float64), verts])
        """(N, 3) surface points [input units]."""
        self.query = trimesh.proximity.ProximityQuery(mesh)
        self.bounds = np.asarray(mesh.bounds, dtype=np.float64)
        """(2, 3) axis-aligned bounds [input units]."""
        self.corners = trimesh.bounds.corners(self.bounds)
        """(8, 3) corners of the bounds [input units]."""
        self._hull: np.ndarray | None = None

    @property
    def hull_vertices(self) -> np.ndarray:
        """(H, 3) vertices of the convex hull [input units]."""
        if self._hull is None:
            self._hull = np.asarray(self.mesh.convex_hull.vertices, dtype=np.float64)
        return self._hull

    def depth(self, points: np.ndarray, pad: float) -> float:
        """Largest depth inside this mesh of ``points`` (this part's coordinates), 0 if none inside.

        Args:
            points: (N, 3) query points in this part's assembled coordinates [input units].
            pad: the bounding box is grown by this before culling [input units].

        Returns:
            max(0, max signed distance) over the points [input units]; signed distance is positive
            inside the mesh.
        """
        lo, hi = self.bounds[0] - pad, self.bounds[1] + pad
        candidates = points[np.all((points >= lo) & (points <= hi), axis=1)]
        if not len(candidates):
            return 0.0
        # a point outside has signed distance <= 0 and cannot raise the maximum, so only the points
        # inside need the (costly) closest-point query; trimesh's signed_distance takes the same
        # sign from the same ray test
        inside = candidates[self.mesh.contains(candidates)]
        if not len(inside):
            return 0.0
        _, distance, _ = self.query.on_surface(inside)
        return float(np.max(distance))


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


class _Checker:
    def __init__(self, assembly: Assembly, config: CheckConfig, pad: float, trans_tol: float):
        self.assembly = assembly
        self.config = config
        self.pad = pad
        self.trans_tol = trans_tol
        self._geom: dict[str, _PartGeometry] = {}

    def geom(self, pid: str) -> _PartGeometry:
        if pid not in self._geom:
            mesh = self.assembly.parts[self.assembly.index(pid)].mesh
            self._geom[pid] = _PartGeometry(mesh, self.config.surface_samples, SAMPLE_SEED)
        return self._geom[pid]

    def penetration(self, a: str, b: str, T: np.ndarray) -> float:
        """Penetration between part ``a`` placed by ``T`` in part ``b``'s assembled coordinates.

        Args:
            a: the moved part.
            b: the other part (``T`` maps ``a``'s assembled coordinates into ``b``'s).
            T: (4, 4) rigid transform.

        Returns:
            Largest depth of a's points inside b, or of b's points inside a [input units].
        """
        ga, gb = self.geom(a), self.geom(b)
        box_a = _apply(T, ga.corners)
        box_a = np.array([box_a.min(axis=0), box_a.max(axis=0)])
        if not _boxes_overlap(box_a, gb.bounds, self.pad):
            return 0.0
        d_ab = gb.depth(_apply(T, ga.points), self.pad)
        d_ba = ga.depth(_apply_inverse(T, gb.points), self.pad)
        return max(d_ab, d_ba)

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


# --------------------------------------------------------------------------------------------
# structure


def _parse_matrix(value: Any) -> tuple[np.ndarray | None, str]:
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


def check_plan(plan: dict, assembly: Assembly, config: CheckConfig = CheckConfig()) -> CheckReport:
    """Re-check every frame of a plan against the assembly's meshes with exact distances.

    Args:
        plan: a plan dict (schema ``asmwarp.plan/1``, see ``asmwarp/schemas/plan.schema.json``);
            frames are (4, 4) row-major rigid transforms from a moving part's assembled coordinates
            to world coordinates, in the input assembly's units.
        assembly: the assembly the plan was made for, in the same frame and units (see
            ``load_plan_assembly``).
        config: sampling density and SDF-error allowance.

    Returns:
        A ``CheckReport``; ``valid`` is False when any frame is malformed, any pair penetrates
        beyond its threshold, a successful disassembly step does not end separated, a part id is
        unknown or removed twice, or the plan claims success while a step failed.
    """
    t_start = time.perf_counter()
    problems: list[str] = []
    notes: list[str] = []

    if not isinstance(plan, dict):
        raise TypeError(f"plan must be a dict, got {type(plan).__name__}")
    plan_status = str(plan.get("status", "?"))
    if plan.get("schema") not in (None, "asmwarp.plan/1"):
        problems.append(f"schema is {plan.get('schema')!r}, not 'asmwarp.plan/1'")

    asm_info = plan.get("assembly") if isinstance(plan.get("assembly"), dict) else {}
    units = float(asm_info.get("units_per_sim_unit", 1.0))
    cfg = plan.get("config") if isinstance(plan.get("config"), dict) else {}
    sim_cfg = cfg.get("sim") if isinstance(cfg.get("sim"), dict) else {}
    margin = float(sim_cfg.get("collision_margin", SimConfig().collision_margin))
    allowance = (margin + config.tolerance) * units
    """Penetration allowed beyond the initial one [input units]."""

    # the parts the plan is about
    known = set(assembly.part_ids)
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

    diag = float(np.linalg.norm(np.ptp(assembly.bounds(), axis=0)))
    checker = _Checker(assembly, config, pad=allowance, trans_tol=RIGID_TOLERANCE * max(diag, units))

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
        sc = _check_step(checker, step, i, "disassembly", present, removed_at, allowance, known)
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
        sc = _check_step(checker, step, i, "assembly", placed, placed_at, allowance, known)
        steps_out.append(sc)
        if sc.status in OK_STATUSES:
            for p in sc.parts:
                if p in known and p not in placed:
                    placed.append(p)

    if plan_status == "success":
        for sc in steps_out:
            if sc.status not in OK_STATUSES:
                problems.append(f"plan status is success but {sc.label} has status {sc.status}")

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
        collision_margin=margin,
        tolerance=config.tolerance,
        points_per_part={p: len(g.points) for p, g in checker._geom.items()},
        time_s=time.perf_counter() - t_start,
    )


def _check_step(
    checker: _Checker,
    step: Any,
    index: int,
    kind: str,
    context: list[str],
    seen_at: dict[str, int],
    allowance: float,
    known: set[str],
) -> StepCheck:
    """Check one step.

    Args:
        checker: geometry caches.
        step: the step dict.
        index: its position in its list.
        kind: ``"disassembly"`` or ``"assembly"``.
        context: for disassembly, the parts still present (moving ones included); for assembly,
            the parts already placed. Not modified.
        seen_at: part id -> index of the step that already removed (placed) it; updated.
        allowance: penetration allowed beyond the initial one [input units].
        known: the assembly's part ids.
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
    if status in OK_STATUSES:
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
            T, why = _parse_matrix(frame[p])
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
            T, why = _parse_matrix(val)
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

    # thresholds from the assembled state (identity poses)
    eye = np.eye(4)
    pairs: list[tuple[str, str]] = [(m, f) for m in moving for f in fixed]
    pairs += [(a, b) for i, a in enumerate(moving) for b in moving[i + 1 :]]
    init: dict[tuple[str, str], float] = {pr: checker.penetration(pr[0], pr[1], eye) for pr in pairs}
    thr: dict[tuple[str, str], float] = {pr: max(v, 0.0) + allowance for pr, v in init.items()}
    for (a, b), v in init.items():
        sc.initial_penetration[b] = max(sc.initial_penetration.get(b, 0.0), v)
        sc.threshold[b] = min(sc.threshold.get(b, math.inf), thr[(a, b)])

    # penetration of every frame
    first_violation = None
    for f, poses in enumerate(parsed):
        if poses is None:
            continue
        sc.frames_checked += 1
        for a, b in pairs:
            if b in poses:  # moving vs moving: relative pose
                rel = _rigid_inverse(poses[b]) @ poses[a]
                pen = init[(a, b)] if checker.is_identity(rel) else checker.penetration(a, b, rel)
            else:
                pen = checker.penetration(a, b, poses[a])
            if pen > sc.max_penetration:
                sc.max_penetration, sc.max_frame, sc.max_part, sc.max_moving_part = pen, f, b, a
            if pen > thr[(a, b)]:
                sc.violations += 1
                if first_violation is None:
                    first_violation = {"frame": f, "moving": a, "other": b, "penetration": pen, "threshold": thr[(a, b)]}
    if first_violation is not None:
        fv = first_violation
        sc.first_violation = fv
        sc.problems.append(
            f"frame {fv['frame']}: {fv['moving']!r} penetrates {fv['other']!r} by {_fmt(fv['penetration'])} "
            f"> threshold {_fmt(fv['threshold'])} ({sc.violations} violation(s); worst {_fmt(sc.max_penetration)} "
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
    if source.startswith("builtin:"):
        name = source[len("builtin:") :]
        try:
            from asmwarp.fixtures import builtin
        except ImportError as exc:
            raise InputError(source, f"built-in assemblies are unavailable ({exc})") from exc
        try:
            return builtin(name)
        except InputError:
            raise
        except (KeyError, ValueError) as exc:
            raise InputError(source, f"is not a known built-in assembly ({exc})") from exc
    path = Path(source)
    if not path.exists():
        raise InputError(
            source, "the plan's assembly source does not exist (it was built in code, or moved); pass the assembly folder explicitly"
        )
    return load_assembly(path, allow_open=True)
