"""The search behind ``asmwarp.sequence.plan_sequence`` (paper Algorithm 2): the queue of parts,
the batched depth-1 probe, each part's depth and whether it is set aside or held, the
sub-assembly and interlocking moves tried when every part is set aside, and the blocking graph
the failed pushes record (see ``asmwarp.sequence`` for the algorithm in words).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from asmwarp.actions import action_set
from asmwarp.bfs import PlannerBfs
from asmwarp.config import PlanConfig, QueueOrder, SequenceConfig, SequencePlanner
from asmwarp.disassembly import StrictGate, removal_result
from asmwarp.kernels.types import MAX_BODIES
from asmwarp.plan import Step
from asmwarp.planners import run_planner
from asmwarp.rigid import RigidGroup
from asmwarp.search import Budget, PathResult, RemovalProblem
from asmwarp.simulation import Scene
from asmwarp.status import Status


@dataclass
class QueuedPart:
    """One unit of the sequence planner's queue (a part, or a rigid group): its BFS depth and
    whether, and why, it is set aside."""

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


class SequenceSearch:
    """One sequence planning run over a scene: the queue, the removals so far and the blocking
    each failed push recorded."""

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
        self.steps: list[Step] = []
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
        self.parts = {i: QueuedPart(i) for i in order}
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
            todo = [i for i in todo if out[i][1].status not in (Status.SUCCESS, Status.ALREADY_FREE)]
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
        if path.status == Status.TIMEOUT:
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
                return Status.TIMEOUT
            live = [i for i in self.queue if not self.parts[i].set_aside]
            if not live:
                if self._group_move():
                    continue
                return Status.FAILURE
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
            if path.status in (Status.SUCCESS, Status.ALREADY_FREE):
                self._remove(pick, problem, path)
            else:
                self._fail(pick, path, max_depth)
        return Status.SUCCESS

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
                if res.status in (Status.SUCCESS, Status.ALREADY_FREE):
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
                    if res.status in (Status.SUCCESS, Status.ALREADY_FREE):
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
            if path.status in (Status.SUCCESS, Status.ALREADY_FREE):
                self._remove(i, problem, path)
                gone.add(i)
            elif self._pushed_back(i, path) & gone:
                # _remove has reset its flags: the run loop probes it again
                self._saw(i, path)
            else:
                self.parts[i].probed = True
                self._fail(i, path, 1)
