"""Disassembly sequence planning (paper §4.3, Algorithm 2), with the random and queue baselines.

``plan_sequence`` removes parts one at a time until one part (the base: by default the largest,
which never moves) is left. Each removal is a path search (``asmwarp.planners``) with the parts
already removed absent.

prog-queue (the paper's): every part starts at BFS depth 1; a part that fails comes back at the
end of the queue with depth + 1. Translation is tried first, then rotation when enabled. With
``batched_probe`` every queued part is probed at depth 1 in one batch of worlds (their first
pushes are independent), again after each removal, and deeper search is spent only on parts
that moved: a part whose every first push stalled at once is blocked until a part that pushed
back on it is removed (the same pushes end the same way while those stay). Every probe of a
batch is made with all its parts present, so once a part has come out, the failures after it in
the batch that it pushed back on are stale (a cover pushed against the screws that just came
out): they are probed again, with the next batch, not set aside. A part whose search
tree was exhausted below its depth limit, or that timed out, is likewise set aside until the
assembly changes. Parts are queued smallest first (by volume), or shuffled
(``SequenceConfig.queue_order``). When every remaining part is
set aside, groups are tried as rigid sub-assemblies (paper §6.4): first every set that the
directional blocking graph lets out along a force direction (a part with all that pushed back on
its push that way, and on theirs: no blocker is left outside it), of any size, then the other
connected groups of 2..``max_group`` parts; with ``interlock`` a pair that does not come out so
is then tried as an interlocking move, a different action per member integrated together
(``asmwarp.interlock``). A rigid group (``asmwarp.rigid``) is one unit of the queue throughout.

Blocking: every failed push records the parts that pushed back; the plan's precedence graph
lists, for each removed part, the blockers that were removed before it, and a plan that stops
names its blocking cycles (the graph's strongly connected components among the parts left).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from asmwarp.assembly import Assembly
from asmwarp.bfs import PlannerBfs
from asmwarp.check import check_plan
from asmwarp.config import PlanConfig, QueueOrder, SequenceConfig, SequencePlanner
from asmwarp.disassembly import plan_removal_file, removal_plan, two_part_moving
from asmwarp.errors import InputError
from asmwarp.overlap import refuse_overlaps, volume_overlaps
from asmwarp.plan import Step
from asmwarp.planners import PLANNERS
from asmwarp.rigid import rigid_groups
from asmwarp.search import Budget
from asmwarp.sequence_search import SequenceSearch
from asmwarp.simulation import Scene
from asmwarp.status import PLAN_OK_STATUSES, Status

CHECK_PROBLEMS_KEPT = 5
"""Problems of a failed final check a plan's ``check`` keeps [-]."""


@dataclass
class SequenceResult:
    """A disassembly sequence, possibly partial."""

    status: str
    """'success' (one part left), 'failure' (no remaining part could be removed) or 'timeout'."""
    steps: list[Step]
    """Removals in order (input units)."""
    remaining: list[str]
    """Parts still in place; the last one is the base."""
    reasons: dict[str, str]
    """Why each remaining part (but a lone base) was not removed."""
    blocked_by: dict[str, list[str]]
    """Part -> every part that pushed back in one of its failed pushes."""
    precedence: dict[str, list[str]]
    """Removed part -> the blockers that had to go first (removed before it)."""
    rigid: list[dict] = field(default_factory=list)
    """The rigid groups (``asmwarp.rigid.RigidGroup.to_dict``): parts moved as one body, and why."""
    cycles: list[list[str]] = field(default_factory=list)
    """The blocking cycles among the parts left: each strongly connected component of two or
    more parts of the graph part -> the parts that pushed back on it, sorted."""
    attempts: int = 0
    """Path searches run (a batched probe counts once per part)."""
    probes: int = 0
    """Batched depth-1 probes run."""
    sim_steps: int = 0
    time_s: float = 0.0
    planner: str = SequencePlanner.PROG_QUEUE
    path_planner: str = PlannerBfs.name
    queue_order: str = QueueOrder.VOLUME
    """``SequenceConfig.queue_order``: how the parts first entered the queue."""

    @property
    def order(self) -> list[str]:
        return [pid for s in self.steps for pid in s.parts]

    def to_dict(self) -> dict:
        return {"planner": self.planner, "path_planner": self.path_planner, "queue_order": self.queue_order,
                "status": self.status,
                "order": self.order, "remaining": self.remaining,
                "reasons": self.reasons, "blocked_by": self.blocked_by, "blocking_cycles": self.cycles,
                "rigid_groups": self.rigid,
                "precedence": self.precedence,
                "attempts": self.attempts, "probes": self.probes, "sim_steps": self.sim_steps,
                "time_s": self.time_s}


def blocking_cycles(blocked_by: dict[str, list[str]], parts: list[str]) -> list[list[str]]:
    """The strongly connected components of two or more of ``parts`` in the graph part -> its
    blockers (``blocked_by``, restricted to ``parts``): sets in which every part is held, directly
    or through the others, by every other. Each sorted; the list by size, largest first."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    index = {pid: k for k, pid in enumerate(parts)}
    edges = [(index[a], index[b]) for a in parts for b in blocked_by.get(a, ()) if b in index and b != a]
    if not edges:
        return []
    rows, cols = zip(*edges)
    graph = csr_matrix((np.ones(len(edges)), (rows, cols)), shape=(len(parts), len(parts)))
    count, label = connected_components(graph, directed=True, connection="strong")
    comps = [sorted(parts[k] for k in np.nonzero(label == c)[0]) for c in range(count)]
    return sorted((c for c in comps if len(c) > 1), key=lambda c: (-len(c), c))


def plan_sequence(assembly: Assembly, *, seq_planner: str = SequencePlanner.PROG_QUEUE, rotation: bool = False,
                  config: PlanConfig = PlanConfig(), seq: SequenceConfig = SequenceConfig(),
                  rng: np.random.Generator, device: str | None = None, scene: Scene | None = None,
                  planner: str = PlannerBfs.name, progress: Callable[[str], None] | None = None,
                  rigid: Sequence[str] = ()) -> SequenceResult:
    """Plan the order and paths that take an assembly apart, one part (or rigid group) at a time.

    Args:
        assembly: the assembled state.
        seq_planner: 'prog-queue' (the paper's), 'queue' or 'random'.
        planner: the path planner of each removal (``asmwarp.planners.PLANNERS``); only 'bfs' has
            a depth to progress, so with another planner prog-queue behaves as queue (paper
            §6.3: the baselines use Algorithm 2 without progressive BFS).
        rotation: allow torques (12 actions) after translation (6) has failed.
        config: simulation, SDF and search parameters.
        seq: path and sequence budgets, and the batched probe switch.
        rng: the random generator ('random' picks parts with it).
        device: Warp device; default cuda when present, else cpu.
        scene: a prebuilt Scene of this assembly (SDFs stay resident).
        progress: called with one line of news at every removal, every part set aside and every
            group phase (``asmwarp plan`` prints them), so a long search shows it is alive.
        rigid: ``--rigid`` patterns of sub-assemblies (or part ids) that move as one body; parts
            overlapping inside one sub-assembly of a STEP tree join one too (``asmwarp.rigid``).

    Raises:
        InputError: two parts overlap beyond ``PrepareConfig.overlap_fraction`` outside any
            rigid group, a ``rigid`` pattern matches nothing, or the groups leave one body.
    """
    if seq_planner not in SequencePlanner.values():
        raise ValueError(f"unknown sequence planner {seq_planner!r}; use one of {', '.join(SequencePlanner.values())}")
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; use one of {', '.join(PLANNERS)}")
    t0 = time.perf_counter()
    scene = scene or Scene.build(assembly, sim=config.sim, sdf=config.sdf, device=device)
    ids = scene.part_ids
    overlaps = volume_overlaps(scene)
    try:
        groups = rigid_groups(assembly, rigid, [(ids[i], ids[j], f) for i, j, f in overlaps])
    except ValueError as exc:
        raise InputError(assembly.source or assembly.name, str(exc)) from None
    refuse_overlaps(scene, rigid=[g.parts for g in groups], overlaps=overlaps)
    run = SequenceSearch(scene, config, seq, rotation=rotation, planner=seq_planner, path_planner=planner, rng=rng,
                   progress=progress, rigid=groups)
    if len(run.members) < 2:
        raise InputError(assembly.source or assembly.name, "its rigid groups leave one body: nothing to take apart")
    status = run.run(Budget(seconds=seq.sequence_time))
    order = [i for i in run.removed]
    position = {i: k for k, i in enumerate(order)}
    before = {i: run.parts_of(tuple(run.parts[run.unit_of[i]].blockers)) for i in order}
    precedence = {ids[i]: sorted(ids[b] for b in before[i] if position.get(b, len(order)) < position[i]) for i in order}
    remaining = run.parts_of(tuple(run.remaining))
    reasons = {ids[m]: p.reason for u, p in run.parts.items() if u in run.remaining and p.reason for m in run.members[u]}
    blocked_by = {ids[m]: sorted(ids[b] for b in run.parts_of(tuple(p.blockers)))
                  for u, p in run.parts.items() if p.blockers for m in run.members[u]}
    return SequenceResult(
        status=status, steps=run.steps, remaining=[ids[i] for i in remaining], reasons=reasons,
        blocked_by=blocked_by, cycles=blocking_cycles(blocked_by, [ids[i] for i in remaining]),
        rigid=[g.to_dict() for g in groups],
        precedence=precedence, attempts=run.attempts, probes=run.probes, sim_steps=run.sim_steps,
        time_s=time.perf_counter() - t0, planner=seq_planner, path_planner=planner, queue_order=seq.queue_order,
    )


def sequence_plan(assembly: Assembly, result: SequenceResult, *, config: PlanConfig, seed: int | None,
                  device: str, scene: Scene | None = None, assemble: bool = False,
                  start_poses: dict | None = None) -> dict:
    """The plan file (schema asmwarp.plan/1) of a sequence: its removals plus a ``sequence`` block,
    and, with ``assemble``, the ``assembly_steps`` of Algorithm 3 (``asmwarp.reverse``)."""
    plan = removal_plan(assembly, result.steps, planner=f"{result.path_planner}/{result.planner}", config=config,
                        seed=seed, device=device, time_s=result.time_s, scene=scene, status=result.status,
                        extra={"sequence": result.to_dict()})
    if assemble and result.steps:
        _add_assembly_steps(plan, assembly, start_poses=start_poses, seed=seed)
    return plan


def _add_assembly_steps(plan: dict, assembly: Assembly, *, start_poses: dict | None, seed: int | None) -> None:
    """Algorithm 3 on a plan's removals. A successful plan stays one only if every assembly step
    is planned; where a step's connection from its start pose was not found (``unplanned``), the
    disassembly is still solved and the plan's status is ``disassembled``."""
    from asmwarp.reverse import assembly_steps

    t0 = time.perf_counter()
    plan["assembly_steps"] = assembly_steps(assembly, plan["disassembly"], start_poses=start_poses, seed=seed)
    plan["time_s"] += time.perf_counter() - t0
    if plan["status"] == Status.SUCCESS and any(s["status"] != Status.SUCCESS for s in plan["assembly_steps"]):
        plan["status"] = Status.DISASSEMBLED  # every such step is unplanned


def plan_assembly(assembly: Assembly, *, planner: str = PlannerBfs.name,
                  seq_planner: str = SequencePlanner.PROG_QUEUE, rotation: bool = False,
                  config: PlanConfig = PlanConfig(), seq: SequenceConfig = SequenceConfig(),
                  rng: np.random.Generator, seed: int | None = None, device: str | None = None,
                  scene: Scene | None = None, assemble: bool = True, start_poses: dict | None = None,
                  progress: Callable[[str], None] | None = None, rigid: Sequence[str] = ()) -> dict:
    """Plan a whole assembly into a plan file's dict (schema asmwarp.plan/1).

    Two parts: one path search (paper §6.2) for the smaller part (by volume) out of the larger,
    with the path budget ``config.search.max_time``. More parts: sequence planning (Algorithm 2)
    within ``seq``'s budgets. With ``assemble``, the plan also holds the assembly steps from start
    poses (Algorithm 3).

    Args:
        assembly: the assembled state.
        planner: the path planner (``asmwarp.planners.PLANNERS``).
        seq_planner: 'prog-queue', 'queue' or 'random' (three or more parts).
        rotation: allow torques after forces have failed.
        config: simulation, SDF and search parameters.
        seq: sequence budgets and switches.
        rng: the random generator.
        seed: recorded in the plan (and seeds the connection planner of the assembly steps).
        device: Warp device; default cuda when present, else cpu.
        scene: a prebuilt Scene of this assembly.
        assemble: add ``assembly_steps``.
        start_poses: part id -> (4, 4) start pose for the assembly steps (default: rings around
            the assembly, ``asmwarp.reverse.default_start_poses``).
        progress: ``plan_sequence``'s news lines (three parts or more); for two, how far the
            one path search has got (``Budget.report``).
        rigid: ``plan_sequence``'s rigid-group patterns (three parts or more).

    The plan's status is the disassembly's ('success', 'failure' or 'timeout'), except that a
    successful one with an ``unplanned`` assembly step is 'disassembled' (``asmwarp.status.PLAN_STATUSES``).
    """
    scene = scene or Scene.build(assembly, sim=config.sim, sdf=config.sdf, device=device)
    if len(assembly.parts) == 2:
        moving = two_part_moving(scene)
        news = None if progress is None else (lambda text: progress(f"searching {moving}: {text}"))
        result, plan = plan_removal_file(assembly, moving, scene=scene, planner=planner, rotation=rotation,
                                         config=config, rng=rng, seed=seed, progress=news)
        if assemble and result.success:
            _add_assembly_steps(plan, assembly, start_poses=start_poses, seed=seed)
        return checked_plan(plan, assembly)
    result = plan_sequence(assembly, seq_planner=seq_planner, rotation=rotation, config=config, seq=seq, rng=rng,
                           device=scene.device, scene=scene, planner=planner, progress=progress, rigid=rigid)
    plan = sequence_plan(assembly, result, config=config, seed=seed, device=scene.device, scene=scene,
                         assemble=assemble, start_poses=start_poses)
    return checked_plan(plan, assembly)


def checked_plan(plan: dict, assembly: Assembly) -> dict:
    """The plan, re-checked whole by the independent checker when it claims success (the
    removals are checked one by one as they are found; this also covers interlocking moves and
    the assembly steps): one that fails becomes a ``failure`` whose ``check`` says why."""
    if plan["status"] not in PLAN_OK_STATUSES:
        return plan
    t0 = time.perf_counter()
    report = check_plan(plan, assembly)
    plan["time_s"] += time.perf_counter() - t0
    plan["check"] = {"valid": report.valid, "problems": report.problems[:CHECK_PROBLEMS_KEPT]}
    if not report.valid:
        plan["status"] = Status.FAILURE
    return plan
