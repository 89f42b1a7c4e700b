"""Removing one part (or a group) from an assembly: the path-planning entry point and its plan.

``plan_part_removal`` builds (or reuses) a simulation ``Scene``, runs a planner from
``asmwarp.planners`` and returns a ``asmwarp.plan.Step`` whose frames are already in the input
assembly's own units and frame. ``removal_plan`` wraps steps into a plan file (schema
``asmwarp.plan/1``, through ``asmwarp.plan.Plan``).

Every path a planner would report as a success is first re-checked by the independent checker
(``StrictGate``, ``asmwarp.check.StepVerifier``) exactly as ``asmwarp check`` will judge it; a
path that fails is not a success, and the search goes on (``Step.rejected_candidates`` counts them).
The frames are the simulated states: each planning step's end, and the states saved within it
(``SimConfig.saved_states``) wherever interpolating between frames would stray from them by more
than ``SearchConfig.frame_tolerance``.
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from asmwarp.actions import action_set
from asmwarp.assembly import Assembly
from asmwarp.bfs import PlannerBfs
from asmwarp.check import StepVerifier
from asmwarp.check_walk import CheckDeadline
from asmwarp.config import CheckConfig, PlanConfig, SimConfig
from asmwarp.overlap import overlaps_at_rest, refuse_overlaps
from asmwarp.parts import BUILTIN_PREFIX
from asmwarp.plan import Plan, Step
from asmwarp.planners import PLANNERS, run_planner
from asmwarp.search import Budget, PathResult, RemovalProblem, Segment, seconds_until
from asmwarp.simulation import Scene, default_worlds
from asmwarp.status import Status


def _states(scene: Scene, path: PathResult) -> tuple[list, list, list[float], list[int], list[bool]]:
    """Every simulated state of a path from the assembled state: positions, quaternions, times
    [s], the segment each belongs to (-1 for the start) and whether it ends a planning step."""
    sim = scene.sim
    pos, rot = path.states()
    P, Q, T, S, E = [pos[0]], [rot[0]], [0.0], [-1], [True]
    t = 0.0
    for k, seg in enumerate(path.segments):
        for j in range(len(seg.pos)):
            if seg.sub_pos is not None:
                # a step cut at an overshoot (``RemovalProblem.kept_step``) keeps its first n states
                n = len(seg.sub_pos[j])
                for i in range(n):
                    P.append(np.asarray(seg.sub_pos[j][i], float))
                    Q.append(np.asarray(seg.sub_rot[j][i], float))
                    T.append(t + sim.planning_dt * (i + 1) / sim.saved_states)
                    S.append(k)
                    E.append(i == n - 1)
                P[-1], Q[-1] = np.asarray(seg.pos[j], float), np.asarray(seg.rot[j], float)
                t += sim.planning_dt * n / sim.saved_states
            else:
                P.append(np.asarray(seg.pos[j], float))
                Q.append(np.asarray(seg.rot[j], float))
                T.append(t + sim.planning_dt)
                S.append(k)
                E.append(True)
                t += sim.planning_dt
    return P, Q, T, S, E


def frame_indices(P: list, Q: list, T: list[float], ends: list[bool], radius, tolerance: float) -> list[int]:
    """Indices of the states that become frames: every planning step's end, and the saved states
    between two of them wherever the checker's motion between the frames kept (each centre of
    mass on a straight line, each rotation by slerp) would pass farther than ``tolerance``
    [unit] from a state (distance of the centre plus angle x ``radius``). States are (3,) and
    (4,) for one body, or (B, 3) and (B, 4) for B bodies moving together, with ``radius`` (B,)."""
    P = np.asarray(P, float)
    Q = np.asarray(Q, float)
    if P.ndim == 2:
        P, Q = P[:, None], Q[:, None]
    radius = np.broadcast_to(np.asarray(radius, float), P.shape[1:2])
    rots = [Rotation.from_quat(Q[:, b]) for b in range(P.shape[1])]
    kept: set[int] = {i for i, e in enumerate(ends) if e}

    def split(a: int, b: int) -> None:
        if b - a < 2:
            return
        inner = np.arange(a + 1, b)
        off = np.zeros(len(inner))
        for body, (r, rad) in enumerate(zip(rots, radius)):
            p = P[:, body]
            # each state's place along the motion: its share of the way from a to b, by the
            # distance its centre and its rotation (times the radius) have covered, so that a
            # push that speeds up along a straight line or a screw turn matches its chord exactly
            way = np.linalg.norm(p[inner] - p[a], axis=1) + rad * (r[a].inv() * r[inner]).magnitude()
            total = float(np.linalg.norm(p[b] - p[a]) + rad * (r[a].inv() * r[b]).magnitude())
            s = np.clip(way / total, 0.0, 1.0) if total > 0.0 else (np.asarray(T)[inner] - T[a]) / (T[b] - T[a])
            line = p[a] + s[:, None] * (p[b] - p[a])
            turn = Slerp([0.0, 1.0], r[[a, b]])(s)
            off = np.maximum(off, np.linalg.norm(line - p[inner], axis=1) + rad * (turn.inv() * r[inner]).magnitude())
        worst = int(np.argmax(off))
        if off[worst] > tolerance:
            kept.add(int(inner[worst]))
            split(a, int(inner[worst]))
            split(int(inner[worst]), b)

    order = sorted(kept)
    for a, b in zip(order[:-1], order[1:]):
        split(a, b)
    return sorted(kept)


def _frames(scene: Scene, problem: RemovalProblem, path: PathResult) -> tuple[list[dict], list[float], list[dict]]:
    """A path's frames (part id -> (4, 4) input-frame pose, ``frame_indices``), their times [s]
    and its actions, each with the frames it spans."""
    P, Q, T, S, E = _states(scene, path)
    if len(np.shape(P[0])) == 1:
        verts = np.concatenate([scene.bodies[i].hull_vertices for i in problem.moving])
        radius = float(np.max(np.linalg.norm(verts - problem.com, axis=1)))
    else:  # several bodies (an interlocking move): each member about its own centre of mass
        radius = [float(np.max(np.linalg.norm(np.concatenate([scene.bodies[i].hull_vertices for i in v.moving])
                                               - v.com, axis=1))) for v in problem.views]
    keep = frame_indices(P, Q, T, E, radius, problem.config.frame_tolerance)
    ids = [scene.part_ids[i] for i in problem.moving]
    frames = [{scene.part_ids[i]: scene.to_input(m) for i, m in problem.part_poses(P[k], Q[k]).items()} for k in keep]
    frames[0] = {pid: np.eye(4) for pid in ids}  # exact identity, free of round-off
    seg_of = [S[k] for k in keep]
    actions = []
    for n, seg in enumerate(path.segments):
        entry = seg.action.to_dict()  # an interlocking move's JointAction lists one action per part
        if seg.action.kind == "wrench":  # BK-RRT: report the force and torque parts separately
            v = np.asarray(seg.action.axis)
            entry = {"kind": "force", "axis": list(v[:3]), "magnitude": problem.config.force,
                     "label": "random", "torque_axis": list(v[3:]), "torque_magnitude": problem.config.torque}
        mine = [f for f, k in enumerate(seg_of) if k == n]
        entry.update(start_frame=mine[0] - 1, end_frame=mine[-1])
        actions.append(entry)
    return frames, [T[k] for k in keep], actions


def removal_result(scene: Scene, problem: RemovalProblem, path: PathResult, *, like: Step | None = None) -> Step:
    """A path in simulation units as a removal step in the input's units and frame. ``like``: a
    step already made of the same segments (the candidate a gate checked), whose frames, times
    and actions are taken as they are."""
    frames, times, actions = (like.frames, like.times, like.actions) if like is not None \
        else _frames(scene, problem, path)
    ids = [scene.part_ids[i] for i in problem.moving]
    units = 1.0 / scene.scale
    thresholds = {scene.part_ids[f]: max(scene.threshold(m, f) for m in problem.moving) * units
                  for f in problem.fixed}
    return Step(parts=ids, status=path.status, frames=frames, times=times, actions=actions,
                depth=path.depth, nodes_expanded=path.nodes_expanded, sim_steps=path.sim_steps,
                max_penetration=path.max_penetration * units, penetration_threshold=thresholds,
                rejected_candidates=path.rejected, time_s=path.time_s, directions_tried=path.directions_tried,
                depth_reached=path.depth_reached,
                blocking={label: [scene.part_ids[i] for i in parts] for label, parts in path.blocking.items()})


class StrictGate:
    """The independent checker held to every candidate path of one scene before a planner reports
    it: ``problem`` builds removal problems whose ``accept`` re-checks a path's step (frames as
    ``removal_result`` writes them, and the motion between them) against the parts present."""

    def __init__(self, scene: Scene, config: CheckConfig = CheckConfig(), sim: SimConfig = SimConfig(), *,
                 elsewhere: Callable[[dict, list[str], float | None], Future] | None = None):
        """``config`` and ``sim`` are the judge's, as ``asmwarp check`` uses them (the paper's
        margin by default), not the planner's: a planner run with a looser margin is still held
        to the paper's. ``elsewhere``: starts the same check in another process, (step dict,
        parts present, seconds left or None) -> a Future of (valid or None, frame of the first
        violation or None), as ``check_verdict`` computes it; with it, BFS takes its verdicts
        in when they are back (``RemovalProblem.accept_later``) and steps other searches
        meanwhile."""
        self.scene = scene
        self.verifier = StepVerifier(scene.assembly, config, sim)
        self.elsewhere = elsewhere
        self.last: tuple[list[Segment], Step] | None = None
        """The candidate path checked last, and its step."""
        self.checks = 0
        """Candidate paths checked."""
        self.check_s = 0.0
        """Seconds spent checking them (here; not those checked elsewhere)."""

    def problem(self, moving: tuple[int, ...], absent: tuple[int, ...], config, *, rotation: bool) -> RemovalProblem:
        """A ``RemovalProblem`` whose candidate paths this gate re-checks."""
        problem = RemovalProblem(self.scene, moving, absent, config, rotation=rotation)
        problem.accept = lambda segments, deadline=None: self.accept(problem, segments, deadline)
        if self.elsewhere is not None:
            problem.accept_later = lambda segments, deadline=None: self.accept_later(problem, segments, deadline)
        return problem

    def removal(self, part_ids, removed, config, *, rotation: bool) -> RemovalProblem:
        """The problem of taking ``part_ids`` (a part id, or several moving as one body) out
        with the parts ``removed`` gone, as ``problem``; refuses a scene whose parts overlap
        beyond what planning can stand (``refuse_overlaps``)."""
        refuse_overlaps(self.scene)
        ids = [part_ids] if isinstance(part_ids, str) else list(part_ids)
        index = self.scene.assembly.index
        return self.problem(tuple(index(p) for p in ids), tuple(index(p) for p in removed), config, rotation=rotation)

    def candidate(self, problem: RemovalProblem, segments: list[Segment]) -> tuple[Step, list[str]]:
        """A candidate path as the step ``removal_result`` writes, and the parts present around it."""
        step = removal_result(self.scene, problem, PathResult(Status.SUCCESS, segments))
        self.last = (segments, step)
        return step, [self.scene.part_ids[i] for i in range(self.scene.nparts) if i not in problem.absent]

    def result(self, problem: RemovalProblem, path: PathResult) -> Step:
        """``removal_result`` of a search's path, with the frames of the candidate this gate
        checked last when the path is that candidate (a success)."""
        like = self.last[1] if self.last is not None and self.last[0] is path.segments else None
        return removal_result(self.scene, problem, path, like=like)

    def accept(self, problem: RemovalProblem, segments: list[Segment],
               deadline: float | None = None) -> tuple[bool | None, int | None]:
        """Whether the path ``segments`` passes the strict check, and the segment of its first
        violation (None when it passes or the violation is not one of penetration). Past
        ``deadline`` (a ``time.perf_counter()`` value: the search's budget) the check stops and
        the verdict is None: not judged, so the path cannot be reported."""
        t0 = time.perf_counter()
        step, present = self.candidate(problem, segments)
        try:
            valid, frame = check_verdict(self.verifier, step.to_dict(), present, deadline)
        finally:
            self.checks += 1
            self.check_s += time.perf_counter() - t0
        return valid, violated_segment(step, frame)

    def accept_later(self, problem: RemovalProblem, segments: list[Segment],
                     deadline: float | None = None) -> Future:
        """``accept``'s verdict as a Future, the check started ``elsewhere``."""
        step, present = self.candidate(problem, segments)
        left = seconds_until(deadline)
        self.checks += 1
        verdict: Future = Future()

        def take(inner: Future) -> None:
            try:
                valid, frame = inner.result()
            except BaseException as exc:  # the other process failed: the search records it
                verdict.set_exception(exc)
                return
            verdict.set_result((valid, violated_segment(step, frame)))

        self.elsewhere(step.to_dict(), present, left).add_done_callback(take)
        return verdict


def check_verdict(verifier: StepVerifier, step: dict, present: list[str],
                  deadline: float | None = None) -> tuple[bool | None, int | None]:
    """The strict check of one removal step: (valid, or None when it did not finish by
    ``deadline``; the frame of its first violation, or None)."""
    try:
        report = verifier.check_step(step, present, deadline=deadline)
    except CheckDeadline:
        return None, None
    frame = None if report.first_violation is None else int(report.first_violation["frame"])
    return report.valid, frame


def violated_segment(step: Step, frame: int | None) -> int | None:
    """The segment (action) of a step in which its frame ``frame`` lies, or None."""
    if frame is None:
        return None
    return next((n for n, a in enumerate(step.actions) if a["start_frame"] <= frame < a["end_frame"]), None)


def plan_part_removal(assembly: Assembly, part_ids, *, rotation: bool = False, planner: str = "bfs",
                      config: PlanConfig = PlanConfig(), rng: np.random.Generator,
                      device: str | None = None, removed=(), scene: Scene | None = None,
                      max_depth: int | None = None, max_time: float | None = None,
                      gate: StrictGate | None = None, progress: Callable[[str], None] | None = None) -> Step:
    """Search for a path that takes ``part_ids`` out of the assembly.

    Args:
        assembly: the assembly, in its assembled state.
        part_ids: a part id, or several moving together as one rigid body.
        rotation: allow rotation (12 actions: 6 forces and 6 torques) instead of 6 forces.
        planner: a name in ``asmwarp.planners.PLANNERS``: 'bfs' (Algorithm 1), 'bk-rrt', or a
            geometric baseline ('rrt', 'rrt-connect', 'birrt', 'trrt', 'matevec-trrt').
        config: simulation, SDF and search parameters.
        rng: the random generator (BK-RRT samples; BFS uses none but takes it for one interface).
        device: Warp device; default cuda when present, else cpu.
        removed: ids of parts already taken out (absent from the simulation).
        scene: a prebuilt Scene of the same assembly to reuse (SDFs stay resident).
        max_depth: overrides ``config.search.max_depth``.
        max_time: overrides ``config.search.max_time`` [s].
        gate: the strict re-check of ``scene`` to reuse (its geometry stays cached); default a
            new one.
        progress: told how far a BFS has got after each batch (``Budget.report``).

    Returns:
        A Step with frames in the input assembly's units and frame.
    """
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; use one of {', '.join(PLANNERS)}")
    t0 = time.perf_counter()
    scene = scene or Scene.build(assembly, sim=config.sim, sdf=config.sdf, device=device)
    search = config.search
    gate = gate if gate is not None and gate.scene is scene else StrictGate(scene)
    problem = gate.removal(part_ids, removed, search, rotation=rotation)
    budget = Budget(seconds=search.max_time if max_time is None else max_time,
                    expansions=search.max_expansions, report=progress)
    depth = search.max_depth if max_depth is None else max_depth
    path = run_planner(planner, problem, rng, budget, max_depth=depth)
    result = gate.result(problem, path)
    result.time_s = time.perf_counter() - t0
    return result


def two_part_moving(scene: Scene) -> str:
    """The part a two-part assembly's one path search takes out: the smaller by volume (the
    larger stays, as the base of a sequence does)."""
    return scene.part_ids[int(np.argmin([abs(float(b.mass)) for b in scene.bodies]))]


def plan_removals(jobs: list[tuple[Scene, Sequence[str]]], *, rotation: bool = False,
                  config: PlanConfig = PlanConfig(), max_time: float | None = None) -> list[Step]:
    """BFS removals of several assemblies planned together: job i takes ``part_ids`` out of
    its scene's assembly, and every search's worlds advance in the same launches (one per
    planning step for all of them, ``PlannerBfs.run_many``). Each search holds as many worlds as
    it would alone, so each step is the one ``plan_part_removal`` finds alone (bit for bit on
    the CPU). The scenes must share one ``SimConfig`` and device; the budget (``max_time``,
    default ``config.search.max_time``, and the expansions) is the batch's. A step's ``time_s``
    is the time from the batch's start to the end of its own search."""
    search = config.search
    gates = [StrictGate(scene) for scene, _ in jobs]
    problems = [gate.removal(part_ids, (), search, rotation=rotation) for gate, (_, part_ids) in zip(gates, jobs)]
    budget = Budget(seconds=search.max_time if max_time is None else max_time, expansions=search.max_expansions)
    nact = len(action_set(search, rotation=rotation))
    paths = PlannerBfs().run_many(problems, budget, max_depth=search.max_depth,
                                  slots=default_worlds(jobs[0][0].device, nact))
    return [gate.result(problem, path) for gate, problem, path in zip(gates, problems, paths)]


def plan_removal_file(assembly: Assembly, part_ids, *, scene: Scene, planner: str = "bfs", rotation: bool = False,
                      config: PlanConfig = PlanConfig(), rng: np.random.Generator, seed: int | None = None,
                      progress: Callable[[str], None] | None = None,
                      started: float | None = None) -> tuple[Step, dict]:
    """One part's (or one group's) removal planned on ``scene`` (``plan_part_removal``), and its
    plan file's dict (``removal_plan``): the single-part job of ``asmwarp plan-path``, ``asmwarp
    demo`` and ``asmwarp.sequence.plan_assembly`` for two parts. ``started``: the
    ``time.perf_counter()`` at which the job began, from which the plan's ``time_s`` counts
    (default: now)."""
    t0 = time.perf_counter() if started is None else started
    result = plan_part_removal(assembly, part_ids, rotation=rotation, planner=planner, config=config, rng=rng,
                               device=scene.device, scene=scene, progress=progress)
    plan = removal_plan(assembly, [result], planner=planner, config=config, seed=seed, device=scene.device,
                        time_s=time.perf_counter() - t0, scene=scene)
    return result, plan


def removal_plan(assembly: Assembly, steps: list[Step], *, planner: str, config: PlanConfig,
                 seed: int | None, device: str, time_s: float, scene: Scene | None = None,
                 status: str | None = None, error: str | None = None, extra: dict | None = None) -> dict:
    """A plan file's JSON (``Plan.to_dict``, schema asmwarp.plan/1) from removal steps in order; its
    status, unless given, is success when every step took its parts out, else timeout where a
    search timed out, else failure."""
    if status is None:
        if steps and all(s.success for s in steps):
            status = Status.SUCCESS
        elif any(s.status == Status.TIMEOUT for s in steps):
            status = Status.TIMEOUT
        else:
            status = Status.FAILURE
    src = assembly.source
    source = str(src.resolve()) if src is not None else f"{BUILTIN_PREFIX}{assembly.meta.get('builtin', assembly.name)}"
    info = {"name": assembly.name, "source": source}
    more = {}
    if scene is not None:
        info.update(units_per_sim_unit=1.0 / scene.scale, sim_center=scene.center.tolist())
        ids = scene.part_ids
        more["setup"] = dict(scene.timings)
        more["overlaps_at_rest"] = [{"parts": [ids[i], ids[j]], "depth": depth / scene.scale}
                                    for i, j, depth in overlaps_at_rest(scene)]
    if assembly.meta.get("repaired"):
        info["repaired"] = assembly.meta["repaired"]
    if assembly.meta.get("meters_per_unit"):  # a STEP or USD input says what its length unit is
        info["meters_per_unit"] = float(assembly.meta["meters_per_unit"])
        if assembly.meta.get("units"):
            info["units"] = str(assembly.meta["units"])
    if error is not None:
        more["error"] = error
    plan = Plan(assembly=info, parts=assembly.part_ids, status=Status(status), planner=planner,
                config=config.to_dict(), seed=seed, device=device, time_s=time_s, disassembly=list(steps),
                extra={**more, **(extra or {})})
    return plan.to_dict()
