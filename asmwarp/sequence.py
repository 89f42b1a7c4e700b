"""Disassembly sequence planning (paper §4.3, Algorithm 2), with the random and queue baselines.

``plan_sequence`` removes parts one at a time until one part (the base: by default the largest,
which never moves) is left. Each removal is a path search (``asmwarp.search``) with the parts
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
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from asmwarp.actions import action_set
from asmwarp.assembly import Assembly
from asmwarp.check import DISASSEMBLED, PLAN_OK_STATUSES, check_plan
from asmwarp.config import PlanConfig, QueueOrder, SequenceConfig, SequencePlanner
from asmwarp.disassembly import RemovalResult, StrictGate, removal_plan, removal_result
from asmwarp.errors import InputError
from asmwarp.planners import PLANNERS, run_planner
from asmwarp.prepare import refuse_overlaps, volume_overlaps
from asmwarp.rigid import RigidGroup, rigid_groups
from asmwarp.search import Budget, PathResult, PlannerBfs, PlanStatus, RemovalProblem
from asmwarp.simulation import Scene

PLAN_SUCCESS = "success"
"""Plan status: taken apart and, where assembly steps were asked for, every one planned."""
PLAN_DISASSEMBLED = DISASSEMBLED
"""Plan status: taken apart completely (every removal checkable), but some assembly step is
``unplanned`` (no path from its start pose, ``asmwarp.reverse``)."""
PLAN_FAILURE = "failure"
"""Plan status: not taken apart, or a claimed success that failed the strict check."""
PLAN_STATUSES = (PLAN_SUCCESS, PLAN_DISASSEMBLED, PLAN_FAILURE, "timeout", "error")
"""Every plan-level status (``asmwarp/schemas/plan.schema.json``); the last three as the
sequence's, or the path search's for two parts, or a job that raised."""
CHECK_PROBLEMS_KEPT = 5
"""Problems of a failed final check a plan's ``check`` keeps [-]."""


@dataclass
class SequenceResult:
    """A disassembly sequence, possibly partial."""

    status: str
    """'success' (one part left), 'failure' (no remaining part could be removed) or 'timeout'."""
    steps: list[RemovalResult]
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


@dataclass
class _Part:
    index: int
    depth: int = 1
    set_aside: bool = False
    probed: bool = False
    """Its depth-1 pushes were probed with every part that pushed back on them as it is now."""
    held: bool = False
    """Set aside because every first push stalled at once, against ``blockers`` only: the same
    pushes end the same way until one of them is removed (the physics is deterministic and no
    other part touched it), so only such a removal makes it worth another try."""
    blockers: set = field(default_factory=set)
    blocking: dict = field(default_factory=dict)
    """Force action label -> the parts that pushed back on its latest first push that way (the
    directional blocking graph's edges from this part; parts since removed are ignored)."""
    reason: str = ""


class _Planner:
    def __init__(self, scene: Scene, config: PlanConfig, seq: SequenceConfig, *, rotation: bool,
                 planner: str, path_planner: str, rng: np.random.Generator,
                 progress: Callable[[str], None] | None = None, rigid: Sequence[RigidGroup] = ()):
        self.scene, self.config, self.seq = scene, config, seq
        self.progress = progress or (lambda message: None)
        """Told, in a line, what the planner does: each probe, search, removal, part set aside and
        group phase (``_tell``)."""
        self.rotation, self.planner, self.rng = rotation, planner, rng
        self.path_planner = path_planner
        self.gate = StrictGate(scene)
        """Every removal is re-checked by the independent checker before it counts."""
        self.budget = Budget(seconds=seq.sequence_time)
        """The whole sequence's budget (``run`` replaces it with the caller's)."""
        self.removed: list[int] = []
        self.steps: list[RemovalResult] = []
        self.attempts = 0
        self.probes = 0
        self.sim_steps = 0
        # a unit is a part, or a rigid group of parts, by its lowest part index
        index = {pid: i for i, pid in enumerate(scene.part_ids)}
        grouped = {index[p]: g for g in rigid for p in g.parts}
        self.members: dict[int, tuple[int, ...]] = {}
        self.group_name: dict[int, str] = {}
        for i in range(scene.nparts):
            members = tuple(sorted(index[p] for p in grouped[i].parts)) if i in grouped else (i,)
            if members[0] == i:
                self.members[i] = members
                if i in grouped:
                    self.group_name[i] = grouped[i].name
        self.unit_of = {m: u for u, ms in self.members.items() for m in ms}
        """Part index -> its unit (the lowest part index of its rigid group, or itself)."""
        volume = {u: sum(abs(float(scene.bodies[m].mass)) for m in ms) for u, ms in self.members.items()}
        order = sorted(self.members, key=lambda u: (volume[u], scene.part_ids[u]))
        self.base = order.pop() if seq.keep_base else None
        if seq.queue_order == QueueOrder.SHUFFLED:
            order = [order[k] for k in rng.permutation(len(order))]
        self.parts = {i: _Part(i) for i in order}
        self.queue: deque[int] = deque(order)
        self.forces = {a.label for a in action_set(config.search, rotation=False)}
        """The force actions' labels: the directions a rigid group is pulled out along."""

    @property
    def remaining(self) -> list[int]:
        """The units left, the base last."""
        return list(self.queue) + ([self.base] if self.base is not None else [])

    def parts_of(self, units) -> tuple[int, ...]:
        """The part indices of a unit or of several."""
        return tuple(m for u in ((units,) if isinstance(units, int) else units) for m in self.members[u])

    def name(self, unit: int) -> str:
        """A unit's name: its part id, or its rigid group's name."""
        return self.group_name.get(unit, self.scene.part_ids[unit])

    def _problem(self, moving, rotation: bool) -> RemovalProblem:
        return self.gate.problem(self.parts_of(moving), tuple(self.removed), self.config.search, rotation=rotation)

    def _modes(self) -> list[bool]:
        return [False, True] if self.rotation else [False]

    def _search(self, parts: list[int], max_depth: int | None) -> dict[int, tuple[RemovalProblem, PathResult]]:
        """Search the parts' removals (one batch), translation first, then rotation for failures."""
        out: dict[int, tuple[RemovalProblem, PathResult]] = {}
        todo = list(parts)
        for rotation in self._modes():
            if not todo:
                break
            problems = [self._problem(i, rotation) for i in todo]
            results = self._run(problems, max_depth)
            for i, prob, res in zip(todo, problems, results):
                self.sim_steps += res.sim_steps
                prev = out.get(i)
                out[i] = (prob, res)
                if prev is not None:  # keep the translation result's blockers and depth too
                    res.blocking = {**prev[1].blocking, **res.blocking}
                    res.depth_reached = max(res.depth_reached, prev[1].depth_reached)
            todo = [i for i in todo if out[i][1].status not in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE)]
        return out

    def _run(self, problems: list[RemovalProblem], max_depth: int | None) -> list[PathResult]:
        """BFS searches share one batch of worlds and one budget, a path budget per problem (as
        many as the part-by-part loop would spend) within what is left of the sequence's; another
        path planner (the baselines of paper §6.3) searches one problem after another, each with
        its own path budget."""
        if self.path_planner == PlannerBfs.name:
            left = self.budget.left()
            seconds = self.seq.path_time * len(problems)
            seconds = seconds if left is None else min(seconds, left)
            return PlannerBfs().run_many(problems, Budget(seconds=seconds), max_depth=max_depth)
        return [run_planner(self.path_planner, p, self.rng, Budget(seconds=self.seq.path_time), max_depth=max_depth)
                for p in problems]

    def _remove(self, moving, problem: RemovalProblem, path: PathResult) -> None:
        self.steps.append(removal_result(self.scene, problem, path))
        units = (moving,) if isinstance(moving, int) else moving
        for u in units:
            self.removed.extend(self.members[u])
            self.queue.remove(u)
        self._tell(f"removed {'+'.join(self.name(u) for u in units)} in {len(path.segments)} action(s)")
        gone = set(units)
        for p in self.parts.values():
            # a part's depth-1 probe stands while every part that pushed back on it stays (its
            # first pushes end the same way); one held only by them stays aside; any other part
            # set aside is worth another try, deeper, now that the assembly changed
            touched = bool(p.blockers & gone)
            if touched or not p.held:
                p.set_aside = p.held = False
            if touched:
                p.probed = False

    def _tell(self, doing: str) -> None:
        """Pass ``progress`` a line: the parts out of those that can come out, then ``doing``."""
        total = self.scene.nparts - (len(self.members[self.base]) if self.base is not None else 0)
        self.progress(f"{len(self.removed)} of {total} parts out; {doing}")

    def _pushed_back(self, i: int, path: PathResult) -> set[int]:
        """The units that pushed back on unit i's failed first pushes of ``path``."""
        return {self.unit_of[b] for parts in path.blocking.values() for b in parts} - {i}

    def _saw(self, i: int, path: PathResult) -> None:
        """Keep the parts that pushed back on part i's failed first pushes."""
        part = self.parts[i]
        unit = self.unit_of
        part.blockers |= self._pushed_back(i, path)
        part.blocking.update({label: {unit[b] for b in parts} - {i} for label, parts in path.blocking.items()
                              if label in self.forces})

    def _fail(self, i: int, path: PathResult, max_depth: int | None) -> None:
        part = self.parts[i]
        self._saw(i, path)
        names = ", ".join(self.name(b) for b in sorted(part.blockers)) or "nothing"
        if path.status == PlanStatus.TIMEOUT:
            part.set_aside, part.reason = True, f"path search timed out at depth {part.depth} (blocked by {names})"
        elif path.depth_reached == 0:
            # held only by the parts that pushed back (with none recorded, by nothing known)
            part.set_aside, part.held, part.reason = True, bool(part.blockers), f"blocked by {names} in every direction"
        elif max_depth is None or path.depth_reached < max_depth:
            part.set_aside, part.reason = True, f"search exhausted at depth {path.depth_reached} (blocked by {names})"
        else:
            part.reason = f"not out within depth {part.depth} (blocked by {names})"
        part.depth = max(part.depth, (max_depth or part.depth) + 1)
        self.queue.remove(i)
        self.queue.append(i)
        if part.set_aside:
            self._tell(f"{self.name(i)} waits: {part.reason}")

    def _done(self) -> bool:
        return len(self.queue) <= (0 if self.base is not None else 1)

    def run(self, budget: Budget) -> str:
        self.budget = budget
        while not self._done():
            if budget.out_of_time():
                return "timeout"
            live = [i for i in self.queue if not self.parts[i].set_aside]
            if not live:
                if self._group_move():
                    continue
                return "failure"
            if self.planner == SequencePlanner.PROG_QUEUE:
                fresh = [i for i in live if not self.parts[i].probed]
                if fresh and self.seq.batched_probe and self.path_planner == PlannerBfs.name:
                    self._probe(fresh)
                    continue
                pick, max_depth = live[0], self.parts[live[0]].depth
            elif self.planner == SequencePlanner.QUEUE:
                pick, max_depth = live[0], self.config.search.max_depth
            else:
                pick, max_depth = live[int(self.rng.integers(len(live)))], self.config.search.max_depth
            self.attempts += 1
            self._tell(f"searching {self.name(pick)} to depth {max_depth if max_depth is not None else 'any'}")
            problem, path = self._search([pick], max_depth)[pick]
            if path.status in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE):
                self._remove(pick, problem, path)
            else:
                self._fail(pick, path, max_depth)
        return "success"

    def _groups(self, size: int) -> list[tuple[int, ...]]:
        """Connected sets of ``size`` remaining parts in the contact graph (parts that pushed
        back on one another), in a fixed order, at most ``max_groups``."""
        nodes = list(self.queue)
        linked = {i: {j for j in nodes if j != i and (j in self.parts[i].blockers or i in self.parts[j].blockers)}
                  for i in nodes}
        groups = {(i,) for i in nodes}
        for _ in range(size - 1):
            groups = {tuple(sorted(g + (j,))) for g in groups for i in g for j in linked[i] if j not in g}
        return sorted(groups)[: self.seq.max_groups]

    def _closed_groups(self) -> list[tuple[int, ...]]:
        """Sub-assemblies the directional blocking graph lets out: for each remaining part and
        force direction, the part with everything that pushed back on its push that way, and on
        theirs, and so on (the set its edges reach, which holds the strongly connected component
        the part is in). Such a set has no blocker outside it along that direction, so it may
        come out as one rigid body however many parts it holds (a frame of legs and rails whose
        tenons let go only of the parts behind it). A set that reaches the base, or that is every
        remaining part, is no move. Smallest first, in a fixed order."""
        remaining = set(self.queue)
        groups = set()
        for label in sorted(self.forces):
            for start in sorted(remaining):
                group = self._reach(start, label, remaining)
                if group is not None and 1 < len(group) < len(remaining) + (self.base is not None):
                    groups.add(tuple(sorted(group)))
        return sorted(groups, key=lambda g: (len(g), g))

    def _reach(self, start: int, label: str, remaining: set[int]) -> set[int] | None:
        """The remaining units that ``start`` reaches along direction ``label``'s blocking edges
        (itself included), or None where they reach the base."""
        group, todo = {start}, [start]
        while todo:
            for b in self.parts[todo.pop()].blocking.get(label, ()):
                if b == self.base:
                    return None
                if b in remaining and b not in group:
                    group.add(b)
                    todo.append(b)
        return group

    def _move_rigid(self, groups: list[tuple[int, ...]]) -> bool:
        """Search the removal of each group as one rigid body (one batch per mode, translation
        first); removes the first that comes out."""
        for rotation in self._modes():
            if not groups:
                return False
            problems = [self._problem(g, rotation) for g in groups]
            self.attempts += len(groups)
            results = self._run(problems, self.config.search.max_depth)
            for g, prob, res in zip(groups, problems, results):
                self.sim_steps += res.sim_steps
                if res.status in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE):
                    self._remove(g, prob, res)
                    return True
        return False

    def _group_move(self) -> bool:
        """Paper §6.4: when no single part comes out, move groups as one rigid body: first the
        sets the directional blocking graph lets out (``_closed_groups``, any size), then the
        other connected groups of 2..``max_group`` parts; a pair that does not come out so is
        then tried as an interlocking move (one action per part, ``asmwarp.interlock``; BFS
        only, as the paper's extension is of its own planner)."""
        from asmwarp.interlock import InterlockProblem, PlannerInterlock
        from asmwarp.kernels.types import MAX_BODIES

        if self.seq.max_group < 2:
            return False
        self._tell(f"no single part of {len(self.queue)} comes out: trying groups")
        closed = self._closed_groups()
        if closed and self._move_rigid(closed):
            return True
        for size in range(2, self.seq.max_group + 1):
            groups = self._groups(size)
            if not groups:
                continue
            if self._move_rigid([g for g in groups if g not in closed]):
                return True
            if size != MAX_BODIES or not self.seq.interlock or self.path_planner != PlannerBfs.name:
                continue
            for rotation in self._modes():
                for g in groups:
                    if len(self.parts_of(g)) != len(g):
                        continue  # a rigid group is no single body of an interlocking move
                    prob = InterlockProblem(self.scene, g, tuple(self.removed), self.config.search, rotation=rotation)
                    prob.accept = lambda segments, deadline=None, prob=prob: self.gate.accept(prob, segments, deadline)
                    self.attempts += 1
                    res = PlannerInterlock().run(prob, Budget(seconds=self.seq.interlock_time),
                                                 max_depth=self.config.search.max_depth)
                    self.sim_steps += res.sim_steps
                    if res.status in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE):
                        self._remove(g, prob, res)
                        return True
        return False

    def _probe(self, parts: list[int]) -> None:
        """Depth-1 pushes of several parts in one batch, all made with every part present;
        removes every part that came out.

        A failure is stale once a part that pushed back on it has come out before it in this
        batch: it was pushed against a part that is gone (a cover against the screws over it),
        so it is not set aside; it keeps the contacts it saw (they did push back, so they stay
        its blockers for the precedence graph) and is probed again, with the next batch, in the
        new state. A failure that touched none of the parts removed stands: its pushes (all of
        them first pushes, every contact recorded) end the same way without them. A success
        stands: its path was free with every probed part present, so it stays free without
        them."""
        self.probes += 1
        self.attempts += len(parts)
        self._tell(f"probing {len(parts)} part(s) at depth 1")
        found = self._search(parts, 1)
        gone: set[int] = set()
        for i in parts:
            if self._done():
                break
            problem, path = found[i]
            if path.status in (PlanStatus.SUCCESS, PlanStatus.ALREADY_FREE):
                self._remove(i, problem, path)
                gone.add(i)
            elif self._pushed_back(i, path) & gone:
                # _remove has reset its flags: the run loop probes it again
                self._saw(i, path)
            else:
                self.parts[i].probed = True
                self._fail(i, path, 1)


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
    if seq_planner not in SequencePlanner.ALL:
        raise ValueError(f"unknown sequence planner {seq_planner!r}; use one of {', '.join(SequencePlanner.ALL)}")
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
    run = _Planner(scene, config, seq, rotation=rotation, planner=seq_planner, path_planner=planner, rng=rng,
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
    from asmwarp.reverse import PLANNED, assembly_steps

    t0 = time.perf_counter()
    plan["assembly_steps"] = assembly_steps(assembly, plan["disassembly"], start_poses=start_poses, seed=seed)
    plan["time_s"] += time.perf_counter() - t0
    if plan["status"] == PLAN_SUCCESS and any(s["status"] != PLANNED for s in plan["assembly_steps"]):
        plan["status"] = PLAN_DISASSEMBLED  # every such step is UNPLANNED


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
    successful one with an ``unplanned`` assembly step is 'disassembled' (``PLAN_STATUSES``).
    """
    scene = scene or Scene.build(assembly, sim=config.sim, sdf=config.sdf, device=device)
    if len(assembly.parts) == 2:
        from asmwarp.disassembly import plan_part_removal

        t0 = time.perf_counter()
        volume = [abs(float(b.mass)) for b in scene.bodies]
        moving = assembly.part_ids[int(np.argmin(volume))]
        news = None if progress is None else (lambda text: progress(f"searching {moving}: {text}"))
        result = plan_part_removal(assembly, moving, rotation=rotation, planner=planner, config=config, rng=rng,
                                   device=scene.device, scene=scene, progress=news)
        plan = removal_plan(assembly, [result], planner=planner, config=config, seed=seed, device=scene.device,
                            time_s=time.perf_counter() - t0, scene=scene)
        if assemble and result.success:
            _add_assembly_steps(plan, assembly, start_poses=start_poses, seed=seed)
        return _held_to_check(plan, assembly)
    result = plan_sequence(assembly, seq_planner=seq_planner, rotation=rotation, config=config, seq=seq, rng=rng,
                           device=scene.device, scene=scene, planner=planner, progress=progress, rigid=rigid)
    plan = sequence_plan(assembly, result, config=config, seed=seed, device=scene.device, scene=scene,
                         assemble=assemble, start_poses=start_poses)
    return _held_to_check(plan, assembly)


def _held_to_check(plan: dict, assembly: Assembly) -> dict:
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
        plan["status"] = PLAN_FAILURE
    return plan
