"""Physics-guided search for a removal path (paper §4.2, Algorithm 1): breadth-first pushes.

BFS advances many *worlds* per launch: a world is one push (a search node and an action).
States are the moving body's centre-of-mass displacement and rotation from the assembled pose,
in simulation units.

BFS (Algorithm 1). Expanding a node starts one push per action. A push applies its action one
planning step (0.1 s, velocities zeroed first) at a time, and ends when
  - the body is disassembled: success;
  - it *cycles*: its state is similar (delta_t, delta_r) to one of its own earlier states from
    which it has since travelled more than twice the threshold along its action (a ring spun
    once around its shaft); rattling in place within the threshold is not a cycle;
  - it *stalls*: a step moved it along its action by less than ``stall_ratio`` of free flight
    (its first step, or ``stall_patience`` steps in a row later);
  - or it reaches ``max_push_steps``.
Every step's state enters a similarity index. A push that stalled or was cut at a state unlike
any searched before, by any branch (the paper's similarity test), is enqueued as a node one
level deeper; one that cycled, at a state unlike every node of the tree (a screw that has
threaded out and spins in place). The similarity test does not cut a push while it moves:
with the paper's delta_r = 0.5 rad, a screw turning 0.1 rad per step would look like the force pushes beside it
and be cut before it can unscrew. Frontier nodes are expanded concurrently, up to
``max_worlds`` pushes in flight, so a GPU stays full; the processing order is fixed, so a seed
gives one plan.
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field

import numpy as np

from asmwarp.actions import Action, action_set
from asmwarp.search import (
    IDENTITY_QUAT,
    ROOT_OWNER,
    Budget,
    PathResult,
    Push,
    RemovalProblem,
    Segment,
    ended_state_is_new,
    node_chain,
    node_path,
    seconds_until,
)
from asmwarp.similarity import StateIndex, quat_distance
from asmwarp.simulation import BatchSim, Scene, default_worlds
from asmwarp.status import Status


@dataclass
class _Node:
    parent: int | None
    pos: np.ndarray
    rot: np.ndarray
    depth: int
    segment: Segment | None


@dataclass
class Pending:
    """A candidate path whose strict check runs elsewhere (``RemovalProblem.accept_later``): its
    search holds every push until the verdict is back."""

    verdict: Future
    """Resolves to (valid, index of the segment of the first violation or None), as ``accept``."""
    push: Push
    segments: list[Segment]
    rest: list = field(default_factory=list)
    """(push, one-world StepResult) of the search's pushes after the candidate in its planning
    step, processed in order once the verdict is back, as they would have been at once."""


@dataclass
class BfsSearch:
    """One problem's BFS state inside a shared batch (``BfsBatch``)."""

    problem: RemovalProblem
    actions: list[Action]
    index: StateIndex
    nodes: list[_Node]
    queue: deque
    result: PathResult
    pen_of_node: dict
    node_index: StateIndex
    """The states of the tree's nodes (owner: node index)."""
    budget: Budget
    best: tuple = (0.0, 0)
    """(distance from the start, node index) of the best partial path."""
    tainted: set = field(default_factory=set)
    """Nodes whose segment broke a candidate path under the strict check: none of their
    descendants is expanded."""
    done: bool = False
    pending: Pending | None = None
    """A candidate path being checked elsewhere: the search's pushes wait for the verdict."""
    error: str | None = None
    """Why the search ended in ERROR: the check elsewhere raised (its message)."""

    @property
    def deadline(self) -> float | None:
        """When the search's budget runs out (``Budget.deadline``): a candidate's check stops there."""
        return self.budget.deadline()


class BfsBatch:
    """BFS searches sharing one batch of worlds, one launch per planning step for all of them:
    searches of one scene or of several assemblies, which join (``add``) and end (``step``
    returns them) each on its own budget, so a dataset's searches can stream through one GPU.

    Frontier nodes fill free world slots in the order the searches joined, then FIFO, so the
    outcome is deterministic; a search holds at most ``slots`` worlds, and given what it holds
    alone it expands its nodes as alone and finds the same path (bit for bit on the CPU). The
    worlds' ``BatchSim`` steps the live searches' scenes, merged again when a new scene joins.

    A problem with ``accept_later`` has its candidate paths checked elsewhere (a process pool):
    its search holds its pushes until the verdict is back while the other searches step on, and
    then goes on exactly as a search whose check returned at once.
    """

    def __init__(self, capacity: int, *, rotation: bool, slots: int | None = None, max_depth: int | None = None):
        """``capacity``: worlds per launch; ``rotation``: the batch's rotation mode (every
        search of the batch steps with it); ``max_depth``: pushes allowed along a path."""
        self.capacity = int(capacity)
        self.rotation = bool(rotation)
        self.slots = int(slots or capacity)
        self.max_depth = max_depth
        self.searches: list[BfsSearch] = []
        """The live searches, in the order they joined."""
        self.active: list[tuple[BfsSearch, Push]] = []
        self.sim: BatchSim | None = None
        self.launches = 0
        """Planning steps launched [-]."""
        self.sim_s = 0.0
        """Seconds spent simulating: loading the worlds, the launch and reading the step back."""
        self._pids = itertools.count()

    def add(self, problem: RemovalProblem, budget: Budget) -> BfsSearch:
        """Start a search of ``problem`` within ``budget``; its result is final once ``step``
        has returned it."""
        search = PlannerBfs.start(problem, budget)
        self.searches.append(search)
        return search

    @property
    def live(self) -> int:
        """Searches that have not ended [-]."""
        return len(self.searches)

    def step(self, *, block: bool = True) -> list[BfsSearch]:
        """One planning step of every live search that is not waiting for a verdict; when all
        are, with ``block``, wait for the first verdict (at most until the nearest deadline).
        Returns the searches that ended, in joining order; ``launches`` counts the steps."""
        self._resolve(block=False)
        for s in self.searches:
            if not s.done and s.budget.out_of_time():
                s.result.status = Status.TIMEOUT
                s.done = True
        self.active[:] = [(s, p) for s, p in self.active if not s.done]
        self._fill()
        stepping = [(s, p) for s, p in self.active if s.pending is None]
        if stepping:
            self._launch(stepping)
        elif any(s.pending is not None for s in self.searches):
            self._resolve(block=block)
        else:  # nothing can step: every live search has run out of nodes
            for s in self.searches:
                s.done = True
        ended = [s for s in self.searches if s.done]
        self.searches = [s for s in self.searches if not s.done]
        if not self.searches:
            self.sim = None  # free the worlds and the merged grids until searches join again
        for s in ended:
            PlannerBfs.finish(s)
        return ended

    def _launch(self, stepping: list[tuple[BfsSearch, Push]]) -> None:
        """Step the pushes ``stepping`` one planning step and process each world's result."""
        sim = self._batch_sim()
        where = {id(scene): i for i, scene in enumerate(sim.scenes)}
        specs = [s.problem.spec(p.pos, p.rot, p.action, where[id(s.problem.scene)]) for s, p in stepping]
        t0 = time.perf_counter()
        sim.load(specs)
        step = sim.step()
        self.sim_s += time.perf_counter() - t0
        self.launches += 1
        waiting = [(s, p) for s, p in self.active if s.pending is not None]
        still = []
        for k, (s, push) in enumerate(stepping):
            if s.done:
                continue
            if s.pending is not None:  # a candidate of this step awaits its verdict
                s.pending.rest.append((push, step.row(k)))
                continue
            s.result.sim_steps += 1
            if PlannerBfs.advance(s, push, step, k):
                still.append((s, push))
        self.active[:] = [(s, p) for s, p in waiting + still if not s.done]

    def _batch_sim(self) -> BatchSim:
        """The worlds of the live searches' scenes: the current ones, or new ones when a scene
        has joined since they were made."""
        scenes: list[Scene] = []
        for s in self.searches:
            if all(s.problem.scene is not c for c in scenes):
                scenes.append(s.problem.scene)
        if self.sim is not None and all(any(c is have for have in self.sim.scenes) for c in scenes):
            return self.sim
        if self.sim is not None and max(c.nparts for c in scenes) <= self.sim.columns:
            self.sim.set_scenes(scenes)  # the worlds' arrays stay; only the models are merged again
        else:
            self.sim = BatchSim(scenes, self.capacity, rotation=self.rotation)
        return self.sim

    def _fill(self) -> None:
        """Add whole frontier nodes' pushes to ``active`` while the batch has worlds free for them
        and their search holds at most ``slots``; a search that holds none, waits for no verdict
        and has no node left to expand has run out of nodes (EXHAUSTED) and ends."""
        held = {id(s): 0 for s in self.searches}
        for s, _ in self.active:
            held[id(s)] += 1
        for s in self.searches:
            if s.done or s.pending is not None:
                continue
            while (s.queue and len(self.active) + len(s.actions) <= self.capacity
                   and held[id(s)] + len(s.actions) <= self.slots):
                if s.budget.out_of_expansions(s.result.nodes_expanded):
                    break
                n = s.queue.popleft()
                if self.max_depth is not None and s.nodes[n].depth >= self.max_depth:
                    continue
                if s.tainted and s.tainted.intersection(node_chain(s.nodes, n)):
                    continue
                s.result.nodes_expanded += 1
                node = s.nodes[n]
                for a in s.actions:
                    self.active.append((s, Push(next(self._pids), n, a, node.pos, node.rot, Segment(a, [], [], [], []))))
                held[id(s)] += len(s.actions)
            if held[id(s)] == 0 and (not s.queue or s.budget.out_of_expansions(s.result.nodes_expanded)):
                s.done = True

    def verdicts(self) -> list[Future]:
        """The verdicts the live searches wait for (to wait on beside other work)."""
        return [s.pending.verdict for s in self.searches if s.pending is not None and not s.done]

    def next_deadline(self) -> float | None:
        """The ``time.perf_counter()`` at which the first live search's budget runs out, or None:
        a wait for verdicts ends there at the latest, for ``step`` to end that search."""
        deadlines = [s.deadline for s in self.searches if s.deadline is not None]
        return min(deadlines) if deadlines else None

    def _resolve(self, *, block: bool) -> None:
        """Take in the verdicts that are back (with ``block``, wait for the first, at most until
        the nearest deadline): a search ends on a valid path, or marks the broken branch and
        processes the pushes its candidate held back."""
        waiting = [s for s in self.searches if s.pending is not None and not s.done]
        if not waiting:
            return
        if block:
            wait(self.verdicts(), timeout=seconds_until(self.next_deadline()), return_when=FIRST_COMPLETED)
        for s in waiting:
            if not s.pending.verdict.done():
                continue
            pending, s.pending = s.pending, None
            try:
                valid, bad = pending.verdict.result()
            except Exception as exc:  # the other process failed: this search ends, the rest go on
                s.result.status, s.error, s.done = Status.ERROR, f"{type(exc).__name__}: {exc}", True
                continue
            PlannerBfs.judge(s, pending.push, pending.segments, valid, bad)
            for i, (push, row) in enumerate(pending.rest):
                if s.done:
                    break
                if s.pending is not None:  # another candidate among them: the rest wait again
                    s.pending.rest.extend(pending.rest[i:])
                    break
                s.result.sim_steps += 1
                if PlannerBfs.advance(s, push, row, 0):
                    self.active.append((s, push))


class PlannerBfs:
    """Algorithm 1 with batched pushes (see the module docstring)."""

    name = "bfs"

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        return self.run_many([problem], budget, max_depth=max_depth)[0]

    def run_many(self, problems: list[RemovalProblem], budget: Budget, *, max_depth: int | None = None,
                 capacity: int | None = None, slots: int | None = None) -> list[PathResult]:
        """Independent searches (every remaining part of an assembly, or a part of each of several
        assemblies) sharing one batch of worlds (``BfsBatch``) and one budget; each ends on its
        own success.

        Args:
            problems: removal problems, of one scene or of several: their worlds advance in the
                same launches, each world as it would alone.
            budget: shared wall-clock and expansion budget.
            max_depth: pushes allowed along a path (1 = the assembled state's pushes only).
            capacity: worlds per batch; default ``SearchConfig.max_worlds``, else ``slots`` per
                problem, else one world per problem and action on the CPU, ``GPU_WORLDS`` on a GPU.
            slots: the most worlds one search holds at once (None: the capacity). Given what a
                search holds alone, each expands its nodes as alone and finds the same path.
        """
        cfg = problems[0].config
        nact = max(len(action_set(p.config, rotation=p.rotation)) for p in problems)
        cap = (capacity or cfg.max_worlds or (slots * len(problems) if slots else None)
               or default_worlds(problems[0].scene.device, nact * len(problems)))
        batch = BfsBatch(cap, rotation=any(p.rotation for p in problems), slots=slots, max_depth=max_depth)
        searches = [batch.add(p, budget) for p in problems]
        while batch.live:
            batch.step()
            if budget.report is not None:
                depth = max(s.result.depth_reached for s in searches)
                budget.report(f"depth {depth} reached, {sum(s.result.nodes_expanded for s in searches)} nodes expanded")
        return [s.result for s in searches]

    @staticmethod
    def start(problem: RemovalProblem, budget: Budget) -> BfsSearch:
        """A new search of ``problem``: the assembled state as its root node, or ended at once
        (ALREADY_FREE) when the moving set is already apart."""
        cfg = problem.config
        actions = action_set(cfg, rotation=problem.rotation)
        index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        index.add(np.zeros(3), IDENTITY_QUAT, owner=ROOT_OWNER)
        node_index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        node_index.add(np.zeros(3), IDENTITY_QUAT, owner=0)
        search = BfsSearch(problem, actions, index, [_Node(None, np.zeros(3), IDENTITY_QUAT.copy(), 0, None)],
                           deque([0]), PathResult(Status.EXHAUSTED, [], directions_tried=[a.label for a in actions]),
                           {0: 0.0}, node_index, budget)
        if problem.separated(np.eye(4)):
            search.result.status = Status.ALREADY_FREE
            search.done = True
        return search

    @staticmethod
    def finish(s: BfsSearch) -> None:
        """Complete an ended search's result: the best partial path unless it succeeded, and
        the time its budget has run."""
        if s.result.status != Status.SUCCESS:
            s.result.segments = node_path(s.nodes, s.best[1])
            s.result.max_penetration = s.pen_of_node[s.best[1]]
        s.result.time_s = s.budget.elapsed()

    @staticmethod
    def judge(s: BfsSearch, push: Push, segments: list[Segment], valid: bool | None, bad: int | None) -> None:
        """Take the strict check's verdict on a candidate path (``RemovalProblem.accept``): a
        valid one ends the search in success; a broken one marks the node whose segment broke
        it (none of its descendants is expanded); one not judged within the budget ends it
        in TIMEOUT."""
        result = s.result
        if valid is None:  # the budget ran out while it was checked: nothing can be reported
            result.status = Status.TIMEOUT
            s.done = True
            return
        if not valid:
            result.rejected += 1
            chain = node_chain(s.nodes, push.node)
            if bad is not None and bad < len(chain):
                s.tainted.add(chain[bad])
            return
        result.status = Status.SUCCESS
        result.segments = segments
        result.verified = s.problem.accept is not None or s.problem.accept_later is not None
        result.max_penetration = max(s.pen_of_node[push.node], push.max_pen)
        result.depth_reached = max(result.depth_reached, s.nodes[push.node].depth + 1)
        s.done = True

    @staticmethod
    def advance(s: BfsSearch, push: Push, step, k: int) -> bool:
        """Process world ``k``'s planning step for ``push``; whether the push goes on."""
        problem, cfg, index, result = s.problem, s.problem.config, s.index, s.result
        push.max_pen = max(push.max_pen, float(step.part_pen[k].max()))
        push.touched |= problem.touched(step.part_excess[k])
        node = s.nodes[push.node]
        if node.depth == 0:
            result.blocking[push.action.label] = sorted(set(result.blocking.get(push.action.label, ())) | push.touched)
        kept = problem.kept_step(step, k)
        if kept is None:  # it overshoots within its first saved state: it stops where it was
            return PlannerBfs.stop(s, push, cycled=False)
        pos, rot, sub_pos, sub_rot, share = kept
        moved = problem.progress(push.action, push.pos, push.rot, pos, rot, share)
        push.pos, push.rot = pos, rot
        push.segment.pos.append(pos)
        push.segment.rot.append(rot)
        push.segment.sub_pos.append(sub_pos)
        push.segment.sub_rot.append(sub_rot)
        if problem.separated(problem.pose(pos, rot)):
            segments = node_path(s.nodes, push.node, push.segment)
            if problem.accept_later is not None:  # checked elsewhere: the search waits for it
                s.pending = Pending(problem.accept_later(segments, s.deadline), push, segments)
                return False
            valid, bad = problem.accept(segments, s.deadline) if problem.accept is not None else (True, None)
            PlannerBfs.judge(s, push, segments, valid, bad)
            return False
        push.travel += moved * problem.free_motion(push.action, push.rot) * share
        lag = 2.0 * (cfg.translation_threshold if push.action.kind == "force" else 2.0 * cfg.rotation_threshold)
        cycled = index.similar(pos, rot, keep=lambda i: i in push.travel_at and push.travel - push.travel_at[i] > lag)
        push.slow = push.slow + 1 if moved < cfg.stall_ratio else 0
        first = len(push.segment.pos) == 1
        stalled = push.slow >= (1 if first else cfg.stall_patience)
        capped = len(push.segment.pos) >= cfg.max_push_steps
        entry = index.add(pos, rot, owner=push.pid)
        push.travel_at[entry] = push.travel
        if not (cycled or stalled or capped):
            return True
        return PlannerBfs.stop(s, push, cycled=cycled)

    @staticmethod
    def stop(s: BfsSearch, push: Push, *, cycled: bool) -> bool:
        """End ``push`` at its current state: a node one level deeper if it moved there and the
        state is new (``ended_state_is_new``). Returns False."""
        if not push.segment.pos:
            return False
        pos, rot, node = push.pos, push.rot, s.nodes[push.node]
        if ended_state_is_new(s.index, s.node_index, pos, rot, push.pid, cycled=cycled):
            s.nodes.append(_Node(push.node, pos, rot, node.depth + 1, push.segment))
            idx = len(s.nodes) - 1
            s.node_index.add(pos, rot, owner=idx)
            s.pen_of_node[idx] = max(s.pen_of_node[push.node], push.max_pen)
            s.queue.append(idx)
            s.result.depth_reached = max(s.result.depth_reached, node.depth + 1)
            dist = float(np.linalg.norm(pos)) + s.problem.size * float(quat_distance(rot, IDENTITY_QUAT))
            if dist > s.best[0]:
                s.best = (dist, idx)
        return False
