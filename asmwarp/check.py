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
import time
from collections import OrderedDict
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from asmwarp.assembly import Assembly
from asmwarp.check_geometry import ExactChecker, Motion, PairState, clear_geometry_cache
from asmwarp.check_report import CheckReport, StepCheck
from asmwarp.check_stability import check_stability
from asmwarp.check_walk import walk_pair
from asmwarp.config import CheckConfig, GravityConfig, SimConfig
from asmwarp.plan import RIGID_TOLERANCE, parse_matrix
from asmwarp.status import OK_STATUSES, PLAN_OK_STATUSES, Status

STEP_CACHE = 256
"""Step checks a process keeps [-]: a step checked again with the same frames against the same
parts and tolerances (a planner's own re-check, then ``asmwarp check`` in the same process) gets
the same deterministic verdict without the work."""



# --------------------------------------------------------------------------------------------
# report


# --------------------------------------------------------------------------------------------
# structure


def _fmt(x: float) -> str:
    return f"{x:.6g}"



# --------------------------------------------------------------------------------------------
# public API


def plan_units(assembly: Assembly, sim: SimConfig = SimConfig()) -> float:
    """Input units per simulation unit of an assembly [input unit / sim unit]: the longest edge of
    its bounding box over ``SimConfig.box_size``, the normalisation every planner applies."""
    lo, hi = assembly.bounds()
    return float(np.max(hi - lo)) / sim.box_size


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
        self.checker = ExactChecker(assembly, config, self.units, self.allowance,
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
                if done.status in OK_STATUSES + (Status.UNPLANNED,):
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
    clear_geometry_cache()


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
               sim: SimConfig = SimConfig(), gravity: GravityConfig = GravityConfig(),
               deadline: float | None = None) -> CheckReport:
    """Re-check every step of a plan, its frames and the motion between them, against the
    assembly's meshes with exact distances.

    Args:
        plan: a plan dict (schema ``asmwarp.plan/1``, see ``asmwarp/schemas/plan.schema.json``);
            frames are (4, 4) row-major rigid transforms from a moving part's assembled coordinates
            to world coordinates, in the input assembly's units.
        assembly: the plan's assembly, in the same frame and units (``load_plan_assembly``).
        config: the checker's sampling.
        sim: the simulation parameters whose ``collision_margin`` and ``box_size`` set the
            threshold; the plan's own copies are never read.
        gravity: the stability check's parameters, for a gravity-aware plan (one with a
            ``gravity`` block): every step's stand is simulated again (``check_stability``).
        deadline: a ``time.perf_counter()`` past which it raises ``CheckDeadline`` (None: none).

    Returns:
        A ``CheckReport``; ``valid`` is False when any frame is malformed, any point penetrates
        beyond its limit at a frame or between two, a successful disassembly step does not end
        separated, a part id is unknown or removed twice, the plan claims success while a step
        failed, a successful sequence leaves more than its base in place, or a gravity-aware
        plan's step does not stand.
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
    notes.extend(_stated_tolerances(plan, units, sim))
    universe = _plan_universe(plan, assembly, known, problems, notes)

    steps_out: list[StepCheck] = []

    disassembly = plan.get("disassembly")
    if not isinstance(disassembly, list):
        problems.append("plan has no 'disassembly' list")
        disassembly = []
    assembly_steps = plan.get("assembly_steps", []) or []
    if not isinstance(assembly_steps, list):
        problems.append("'assembly_steps' is not a list")
        assembly_steps = []

    removed_at: dict[str, int] = {}
    present = _disassembly_checks(verifier, disassembly, universe, removed_at, steps_out, deadline)
    placed_at: dict[str, int] = {}
    _assembly_checks(verifier, assembly_steps, universe, placed_at, steps_out, deadline)

    if plan_status in PLAN_OK_STATUSES:
        unplaced = [p for p in universe if p in removed_at and p not in placed_at] if assembly_steps else []
        _claimed_success(plan_status, "sequence" in plan, steps_out, present, unplaced, problems, notes)

    for sc in steps_out:
        problems.extend(f"{sc.label}: {p}" for p in sc.problems)
    if "gravity" in plan and plan_status in PLAN_OK_STATUSES:
        problems.extend(check_stability(plan, assembly, gravity, sim))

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
        points_per_part={p: len(g.points) for p, g in checker.geometries.items()},
        time_s=time.perf_counter() - t_start,
    )


def _disassembly_checks(verifier: StepVerifier, steps: list, universe: list[str], removed_at: dict[str, int],
                        out: list[StepCheck], deadline: float | None) -> list[str]:
    """Check the disassembly steps in order, the parts removed by earlier steps absent; appends
    their checks to ``out``, records ``removed_at`` and returns the parts left in place."""
    present = list(universe)
    for i, step in enumerate(steps):
        sc = verifier.check_step(step, present, "disassembly", i, removed_at, deadline)
        out.append(sc)
        if sc.status in OK_STATUSES:
            for p in sc.parts:
                if p in present:
                    present.remove(p)
    return present


def _assembly_checks(verifier: StepVerifier, steps: list, universe: list[str], placed_at: dict[str, int],
                     out: list[StepCheck], deadline: float | None) -> None:
    """Check the assembly steps in order: the parts no step moves (the base) are in place from the
    start, and each step adds its parts to the fixed set of the steps after it. Appends their
    checks to ``out`` and records ``placed_at``."""
    stepped = {p for step in steps if isinstance(step, dict) for p in step.get("parts", []) or []}
    placed: list[str] = [p for p in universe if p not in stepped] if steps else []
    for i, step in enumerate(steps):
        sc = verifier.check_step(step, placed, "assembly", i, placed_at, deadline)
        out.append(sc)
        if sc.status in OK_STATUSES + (Status.UNPLANNED,):
            for p in sc.parts:
                if p in verifier.known and p not in placed:
                    placed.append(p)


def _stated_tolerances(plan: dict, units: float, sim: SimConfig) -> list[str]:
    """Notes on the units and the margin a plan states for itself, which the check never uses."""
    notes = []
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
    return notes


def _plan_universe(plan: dict, assembly: Assembly, known: set[str], problems: list[str], notes: list[str]) -> list[str]:
    """The assembly's parts the plan is about, in the assembly's order: its ``parts`` list where
    it has one (an unknown id is a problem, an assembly part not in it is ignored), else all."""
    plan_parts = plan.get("parts")
    if not (isinstance(plan_parts, list) and plan_parts):
        return list(assembly.part_ids)
    for p in plan_parts:
        if p not in known:
            problems.append(f"plan part {p!r} is not in assembly {assembly.name!r} (parts: {', '.join(assembly.part_ids)})")
    extra = [p for p in assembly.part_ids if p not in set(plan_parts)]
    if extra:
        notes.append(f"assembly parts not in the plan's part list are ignored: {', '.join(extra)}")
    return [p for p in assembly.part_ids if p in set(plan_parts)]


def _claimed_success(plan_status: str, sequence: bool, steps: list[StepCheck], present: list[str],
                     unplaced: list[str], problems: list[str], notes: list[str]) -> None:
    """The problems of a plan that claims success: a step that did not succeed, parts a sequence
    left besides its base (``present``), parts removed that no assembly step places."""
    for sc in steps:
        allowed = OK_STATUSES + ((Status.UNPLANNED,) if plan_status == Status.DISASSEMBLED and sc.kind == "assembly" else ())
        if sc.status not in allowed:
            problems.append(f"plan status is {plan_status} but {sc.label} has status {sc.status}")
    if sequence and len(present) > 1:
        problems.append(f"plan status is {plan_status} but {len(present)} parts were never removed "
                        f"({', '.join(present)}); a sequence leaves only its base")
    if unplaced:
        problems.append(f"plan status is {plan_status} but no assembly step places {', '.join(unplaced)}")
    if plan_status == Status.DISASSEMBLED and not any(sc.status == Status.UNPLANNED for sc in steps):
        notes.append("plan status is disassembled although every assembly step is planned")


def _check_step(
    checker: ExactChecker,
    step: Any,
    index: int,
    kind: str,
    context: list[str],
    seen_at: dict[str, int],
    known: set[str],
    deadline: float | None = None,
) -> StepCheck:
    """Check one step: its parts, its frames, the motion along them and where it ends.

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
    sc, frames, geometry_ok = _step_parts(step, index, kind, context, seen_at, known)
    if not geometry_ok:
        sc.time_s = time.perf_counter() - t0
        return sc
    moving = list(dict.fromkeys(sc.parts))
    fixed = [p for p in context if p not in moving]
    parsed = _parse_frames(checker, sc, frames, moving, known)
    if not frames:
        if sc.status == Status.ALREADY_FREE and kind == "disassembly":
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
    _check_motion(checker, sc, parsed, moving, fixed, deadline)
    # separation at the end of the path
    sep_index = len(parsed) - 1 if kind == "disassembly" else 0
    sc.separation_required = kind == "disassembly" and sc.status in OK_STATUSES
    if parsed and parsed[sep_index] is not None:
        sc.separated, sc.separation_detail = checker.separation(parsed[sep_index], fixed)
        if sc.separation_required and not sc.separated:
            sc.problems.append(f"ends at frame {sep_index} not disassembled: {sc.separation_detail}")
    elif sc.separation_required:
        sc.problems.append("separation cannot be tested: the final frame is malformed or missing")
    sc.time_s = time.perf_counter() - t0
    return sc


def _step_parts(step: dict, index: int, kind: str, context: list[str], seen_at: dict[str, int],
                known: set[str]) -> tuple[StepCheck, list, bool]:
    """A step's check begun from its parts, status, frames and times: the StepCheck, its frames,
    and whether its parts are known and present, so that its geometry can be checked. Records in
    ``seen_at`` the parts it removes (places)."""
    parts = step.get("parts")
    status = str(step.get("status", "?"))
    sc = StepCheck(index=index, kind=kind, parts=[str(p) for p in parts] if isinstance(parts, list) else [], status=status)
    if not isinstance(parts, list) or not parts:
        sc.problems.append("has no moving parts ('parts' must be a non-empty list)")
        return sc, [], False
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
    if status in OK_STATUSES + (Status.UNPLANNED,):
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
    return sc, frames, geometry_ok


def _parse_frames(checker: ExactChecker, sc: StepCheck, frames: list, moving: list[str],
                  known: set[str]) -> list[dict[str, np.ndarray] | None]:
    """Each frame's poses of the moving parts, None for a malformed frame (reported in ``sc``); a
    frame may name another part only at its assembled pose."""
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
    return parsed


def _check_motion(checker: ExactChecker, sc: StepCheck, parsed: list[dict[str, np.ndarray] | None],
                  moving: list[str], fixed: list[str], deadline: float | None) -> None:
    """Walk every (moving, other) pair along each run of well-formed frames: a malformed frame
    breaks the run (it is reported already), and the runs on either side are checked on their
    own. Records the pairs' thresholds, the maxima and the first violation in ``sc``."""
    pivots, rigid = checker.pivots(moving, parsed)
    pairs: list[tuple[str, str]] = [(m, f) for m in moving for f in fixed]
    if not rigid:  # moving parts that share every frame keep their relative pose
        pairs += [(a, b) for i, a in enumerate(moving) for b in moving[i + 1 :]]
    states = {pr: PairState(checker, *pr) for pr in pairs}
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
        motions = {m: [Motion.between(run[k][m], run[k + 1][m], pivots[m], checker.geom(m).points)
                       for k in range(len(run) - 1)] for m in moving}
        for st in states.values():
            fv = walk_pair(checker, st, run, {p: motions[p] for p in (st.a, st.b) if p in motions}, pivots, start, sc,
                           budget, deadline)
            if fv is not None and (first_violation is None or (fv["frame"], fv["s"]) < (first_violation["frame"], first_violation["s"])):
                first_violation = fv
    if budget[0] > checker.config.max_poses:
        sc.problems.append(f"needs more than {checker.config.max_poses} rounds of measurement (CheckConfig.max_poses): "
                           "not checked")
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


