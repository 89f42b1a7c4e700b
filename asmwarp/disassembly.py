"""Removing one part (or a group) from an assembly: the path-planning entry point and its plan.

``plan_part_removal`` builds (or reuses) a simulation ``Scene``, runs a planner from
``asmwarp.search`` and returns a ``RemovalResult`` whose frames are already in the input
assembly's own units and frame. ``removal_plan`` wraps results into a plan file (schema
``asmwarp.plan/1``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from asmwarp.assembly import Assembly
from asmwarp.config import PlanConfig
from asmwarp.io import PLAN_SCHEMA
from asmwarp.prepare import refuse_overlaps
from asmwarp.search import PLANNERS, Budget, PathResult, PlanStatus, RemovalProblem
from asmwarp.simulation import Scene


@dataclass
class RemovalResult:
    """One removal step in input units (see the plan schema's ``step``)."""

    parts: list[str]
    status: PlanStatus
    frames: list[dict[str, np.ndarray]]
    """Per planning step, part id -> (4, 4) assembled -> current transform, input units."""
    times: list[float]
    """Simulated time of each frame [s]."""
    actions: list[dict]
    depth: int
    nodes_expanded: int
    sim_steps: int
    max_penetration: float
    """Input units."""
    thresholds: dict[str, float]
    """Fixed part id -> adaptive threshold, input units (the largest over the moving parts)."""
    time_s: float
    depth_reached: int = 0
    directions_tried: list[str] = field(default_factory=list)
    blocking: dict[str, list[str]] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE)

    def to_dict(self) -> dict:
        d = {
            "parts": self.parts,
            "status": self.status.value,
            "frames": [{pid: m.tolist() for pid, m in f.items()} for f in self.frames],
            "times": self.times,
            "actions": self.actions,
            "depth": self.depth,
            "nodes_expanded": self.nodes_expanded,
            "sim_steps": self.sim_steps,
            "max_penetration": self.max_penetration,
            "penetration_threshold": self.thresholds,
            "time_s": self.time_s,
        }
        if not self.success:
            d.update(directions_tried=self.directions_tried, depth_reached=self.depth_reached,
                     blocking=self.blocking)
        return d


def removal_result(scene: Scene, problem: RemovalProblem, path: PathResult) -> RemovalResult:
    pos, rot = path.states()
    ids = [scene.part_ids[i] for i in problem.moving]
    frames = []
    for p, q in zip(pos, rot):
        frames.append({scene.part_ids[i]: scene.to_input(m) for i, m in problem.part_poses(p, q).items()})
    frames[0] = {pid: np.eye(4) for pid in ids}  # exact identity, free of round-off
    planning_dt = scene.sim.planning_dt
    actions, start = [], 0
    for seg in path.segments:
        entry = seg.action.to_dict()  # an interlocking move's JointAction lists one action per part
        if seg.action.kind == "wrench":  # BK-RRT: report the force and torque parts separately
            v = np.asarray(seg.action.axis)
            entry = {"kind": "force", "axis": list(v[:3]), "magnitude": problem.config.force,
                     "label": "random", "torque_axis": list(v[3:]), "torque_magnitude": problem.config.torque}
        entry.update(start_frame=start, end_frame=start + len(seg.pos))
        actions.append(entry)
        start += len(seg.pos)
    units = 1.0 / scene.scale
    thresholds = {scene.part_ids[f]: max(scene.threshold(m, f) for m in problem.moving) * units
                  for f in problem.fixed}
    return RemovalResult(
        parts=ids, status=path.status, frames=frames,
        times=[k * planning_dt for k in range(len(frames))], actions=actions, depth=path.depth,
        nodes_expanded=path.nodes_expanded, sim_steps=path.sim_steps,
        max_penetration=path.max_penetration * units, thresholds=thresholds, time_s=path.time_s,
        depth_reached=path.depth_reached, directions_tried=path.directions_tried,
        blocking={label: [scene.part_ids[i] for i in parts] for label, parts in path.blocking.items()},
    )


def plan_part_removal(assembly: Assembly, part_ids, *, rotation: bool = False, planner: str = "bfs",
                      config: PlanConfig = PlanConfig(), rng: np.random.Generator,
                      device: str | None = None, removed=(), scene: Scene | None = None,
                      max_depth: int | None = None, max_time: float | None = None) -> RemovalResult:
    """Search for a path that takes ``part_ids`` out of the assembly.

    Args:
        assembly: the assembly, in its assembled state.
        part_ids: a part id, or several moving together as one rigid body.
        rotation: allow rotation (12 actions: 6 forces and 6 torques) instead of 6 forces.
        planner: a name in ``asmwarp.search.PLANNERS``: 'bfs' (Algorithm 1), 'bk-rrt', or a
            geometric baseline ('rrt', 'rrt-connect', 'birrt', 'trrt', 'matevec-trrt').
        config: simulation, SDF and search parameters.
        rng: the random generator (BK-RRT samples; BFS uses none but takes it for one interface).
        device: Warp device; default cuda when present, else cpu.
        removed: ids of parts already taken out (absent from the simulation).
        scene: a prebuilt Scene of the same assembly to reuse (SDFs stay resident).
        max_depth: overrides ``config.search.max_depth``.
        max_time: overrides ``config.search.max_time`` [s].

    Returns:
        A RemovalResult with frames in the input assembly's units and frame.
    """
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; use one of {', '.join(PLANNERS)}")
    t0 = time.perf_counter()
    ids = [part_ids] if isinstance(part_ids, str) else list(part_ids)
    scene = scene or Scene.build(assembly, sim=config.sim, sdf=config.sdf, device=device)
    refuse_overlaps(scene)
    moving = tuple(assembly.index(p) for p in ids)
    absent = tuple(assembly.index(p) for p in removed)
    search = config.search
    problem = RemovalProblem(scene, moving, absent, search, rotation=rotation)
    budget = Budget(seconds=search.max_time if max_time is None else max_time,
                    expansions=search.max_expansions)
    depth = search.max_depth if max_depth is None else max_depth
    path = PLANNERS[planner]().run(problem, rng, budget, max_depth=depth)
    result = removal_result(scene, problem, path)
    result.time_s = time.perf_counter() - t0
    return result


def removal_plan(assembly: Assembly, steps: list[RemovalResult], *, planner: str, config: PlanConfig,
                 seed: int | None, device: str, time_s: float, scene: Scene | None = None,
                 status: str | None = None, error: str | None = None, extra: dict | None = None) -> dict:
    """A plan file's dict (schema asmwarp.plan/1) from removal steps in order."""
    if status is None:
        if steps and all(s.success for s in steps):
            status = "success"
        elif any(s.status == PlanStatus.TIMEOUT for s in steps):
            status = "timeout"
        else:
            status = "failure"
    src = assembly.source
    source = str(src.resolve()) if src is not None else f"builtin:{assembly.meta.get('builtin', assembly.name)}"
    plan = {
        "schema": PLAN_SCHEMA,
        "assembly": {"name": assembly.name, "source": source},
        "parts": assembly.part_ids,
        "status": status,
        "planner": planner,
        "config": config.to_dict(),
        "seed": seed,
        "device": device,
        "time_s": time_s,
        "disassembly": [s.to_dict() for s in steps],
    }
    if scene is not None:
        plan["assembly"].update(units_per_sim_unit=1.0 / scene.scale, sim_center=scene.center.tolist())
        plan["setup"] = {k: v for k, v in scene.timings.items()}
    if error is not None:
        plan["error"] = error
    if extra:
        plan.update(extra)
    return plan
