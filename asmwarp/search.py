"""Physics-guided search for a removal path (paper §4.2, Algorithm 1): the problem, its budget
and its result, shared by every planner, and BFS itself (BK-RRT is in ``asmwarp.bk_rrt``).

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
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.actions import Action, action_set, wrench
from asmwarp.config import SearchConfig, StallMeasure
from asmwarp.separation import SeparationTest
from asmwarp.similarity import StateIndex, quat_distance
from asmwarp.simulation import BatchSim, Scene, WorldSpec, default_worlds, pose_matrix
from asmwarp.status import Status

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])
ROOT_OWNER = -1
"""Owner id of the assembled state in the similarity index."""


@dataclass
class Budget:
    """Search limits; ask ``exhausted()``."""

    seconds: float | None = None
    expansions: int | None = None
    start: float = field(default_factory=time.perf_counter)
    report: Callable[[str], None] | None = None
    """Told, in a few words, how far a BFS has got after each of its batches (the depth reached
    and the nodes expanded), for a live status line; None: nobody asks."""

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def out_of_time(self) -> bool:
        return self.seconds is not None and self.elapsed() >= self.seconds

    def left(self) -> float | None:
        """Seconds left (never below 0), or None without a time limit."""
        return None if self.seconds is None else max(self.seconds - self.elapsed(), 0.0)

    def deadline(self) -> float | None:
        """The ``time.perf_counter()`` value at which the time runs out, or None."""
        return None if self.seconds is None else self.start + self.seconds

    def out_of_expansions(self, expanded: int) -> bool:
        return self.expansions is not None and expanded >= self.expansions


def hold_to_check(problem: "RemovalProblem", result: "PathResult", budget: Budget) -> bool:
    """Hold a successful path that its planner did not re-check itself to ``problem.accept``: it
    stays ``SUCCESS`` and becomes ``verified`` when it passes, ends ``REJECTED`` (``rejected`` + 1)
    when it fails and ``TIMEOUT`` when the check did not finish within ``budget``. Returns whether
    the result is a success after it (a problem with no ``accept`` holds nothing)."""
    if result.status == Status.SUCCESS and problem.accept is not None and not result.verified:
        valid, _ = problem.accept(result.segments, budget.deadline())
        result.verified = valid is not None
        if valid is None:
            result.status = Status.TIMEOUT
        elif not valid:
            result.status = Status.REJECTED
            result.rejected += 1
    return result.status == Status.SUCCESS


@dataclass
class Segment:
    """Part of a path driven by one action: the states after each of its planning steps."""

    action: Action
    pos: list[np.ndarray]
    rot: list[np.ndarray]
    sub_pos: list[np.ndarray] | None = None
    """Per planning step, the (K, 3) states saved within it (``SimConfig.saved_states``; the last
    is that step's ``pos``), or None where only the step's end states are known."""
    sub_rot: list[np.ndarray] | None = None
    """Per planning step, the (K, 4) quaternions of those states."""


@dataclass
class PathResult:
    """What a path search found, in simulation units."""

    status: Status
    segments: list[Segment]
    """The path from the assembled state, one segment per push (the best partial on failure)."""
    nodes_expanded: int = 0
    sim_steps: int = 0
    """Planning steps simulated, summed over worlds."""
    max_penetration: float = 0.0
    """Deepest SDF penetration along the returned path [unit]."""
    depth_reached: int = 0
    directions_tried: list[str] = field(default_factory=list)
    blocking: dict[str, list[int]] = field(default_factory=dict)
    """Action label -> indices of the parts that pushed back during that action's root push."""
    rejected: int = 0
    """Candidate paths that reached a disassembled state but failed the strict check."""
    verified: bool = False
    """Whether a successful path already passed ``RemovalProblem.accept`` inside the planner."""
    time_s: float = 0.0

    @property
    def depth(self) -> int:
        return len(self.segments)

    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, 3) positions and (F, 4) quaternions, frame 0 = assembled state; (F, B, 3) and
        (F, B, 4) for a joint path of B bodies (``asmwarp.interlock``)."""
        shape = np.shape(self.segments[0].pos[0]) if self.segments and self.segments[0].pos else (3,)
        pos = [np.zeros(shape)] + [p for s in self.segments for p in s.pos]
        rot = [np.tile(IDENTITY_QUAT, shape[:-1] + (1,))] + [q for s in self.segments for q in s.rot]
        return np.array(pos), np.array(rot)


Acceptor = Callable[[list[Segment], "float | None"], "tuple[bool | None, int | None]"]
"""A strict re-check of a candidate path (``disassembly.StrictGate``): (segments, deadline) ->
(valid, index of the segment of the first violation or None); valid is None when the check did
not finish by the deadline (a ``time.perf_counter()`` value, the search's budget)."""
"""A strict re-check of a candidate path from the assembled state: (valid, index of the first
segment that breaks it, or None when it is the last or unknown)."""


class RemovalProblem:
    """One moving set against the parts still present, with its simulator and tests.

    ``accept``, when set, re-checks every path that reaches a disassembled state before a planner
    reports it (``asmwarp.disassembly.StrictGate``); a rejected path is not a success, and BFS
    and BK-RRT go on searching."""

    def __init__(self, scene: Scene, moving: tuple[int, ...], absent: tuple[int, ...], config: SearchConfig,
                 *, rotation: bool, accept: Acceptor | None = None):
        self.accept = accept
        self.scene = scene
        self.moving = tuple(moving)
        self.absent = tuple(absent)
        self.config = config
        self.rotation = rotation
        self.fixed = tuple(i for i in range(scene.nparts) if i not in self.moving and i not in self.absent)
        if not self.fixed:
            raise ValueError("nothing is left to remove the part from")
        self.mass, self.com, self.inertia = scene.body(self.moving)
        verts_m = np.concatenate([scene.bodies[i].hull_vertices for i in self.moving])
        verts_r = np.concatenate([scene.bodies[i].hull_vertices for i in self.fixed])
        self.separated = SeparationTest(verts_m, verts_r, mode=config.disassembled, clearance=config.strict_clearance)
        self.size = float(np.linalg.norm(verts_m.max(axis=0) - verts_m.min(axis=0)))
        sim = scene.sim
        # backward Euler from rest: after n steps x = a h^2 n (n + 1) / 2
        self.free_factor = sim.dt * sim.dt * sim.substeps * (sim.substeps + 1) / 2.0
        self.overshoot_limit = config.overshoot_fraction * sim.collision_margin
        """Excess over a point's limit [unit] beyond which a planning step's saved states are cut."""

    def pose(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        return pose_matrix(self.com, pos, rot)

    def part_poses(self, pos: np.ndarray, rot: np.ndarray) -> dict[int, np.ndarray]:
        """Part index -> (4, 4) simulation-frame pose of every moving part at a state."""
        m = self.pose(pos, rot)
        return {i: m for i in self.moving}

    def spec(self, pos: np.ndarray, rot: np.ndarray, action: Action, scene: int = 0) -> WorldSpec:
        """The world of one push from (pos, rot); ``scene``: this problem's scene's index among
        a ``BatchSim``'s."""
        force, torque = wrench(action, self.config)
        return WorldSpec(moving=self.moving, absent=self.absent, pos=tuple(pos), rot=tuple(rot),
                         force=force, torque=torque, scene=scene)

    def kept_step(self, step, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float] | None:
        """World ``k``'s planning step as a planner may keep it: the end state, the saved states
        and the share of the step's free flight they cover [-], cut before the first saved state
        whose substeps let a point overshoot its limit by more than ``overshoot_limit`` (an impact:
        a contact's force acts only once the point is inside, after up to its speed x dt of
        travel). None when even the first saved state overshoots. States are (3,) and (4,), saved
        ones (n, 3) and (n, 4); with B bodies a world (``asmwarp.interlock``) they are (B, 3),
        (B, 4), (n, B, 3) and (n, B, 4)."""
        kept = step.kept_states(k, self.overshoot_limit)
        if kept == 0:
            return None
        sub_pos = np.moveaxis(step.traj_pos[k], -2, 0)[:kept]  # saved states first
        sub_rot = np.moveaxis(step.traj_rot[k], -2, 0)[:kept]
        sub_rot = sub_rot / np.linalg.norm(sub_rot, axis=-1, keepdims=True)
        total = self.scene.sim.substeps
        n = kept * total // step.traj_pos.shape[-2]
        return sub_pos[-1], sub_rot[-1], sub_pos, sub_rot, n * (n + 1) / (total * (total + 1))

    def free_motion(self, action: Action, rot=None) -> float:
        """How far one planning step from rest carries the body in free flight along the action:
        a distance [unit] for a force, an angle [rad] for a torque. Actions are accelerations
        (``SearchConfig.force``), so it is the same for every body and orientation."""
        return action.magnitude * self.free_factor

    def progress(self, action: Action, pos0, rot0, pos1, rot1, share: float = 1.0) -> float:
        """Motion of one planning step as a fraction of free flight [-]; of the free flight of
        its first ``share`` (``kept_step``) where the step was cut. ``SearchConfig.stall_measure``
        'axis' (the default): along the action only; 'motion': the larger of the translation's
        and the rotation's length over a force's and a torque's free flight, so that a push a
        channel deflects sideways, or turns, still moves."""
        motion = self.config.stall_measure == StallMeasure.MOTION
        shift = np.asarray(pos1) - np.asarray(pos0)
        # the turn is needed for a torque or for the motion measure only (the host's hot loop)
        turn = (Rotation.from_quat(rot1) * Rotation.from_quat(rot0).inv()).as_rotvec() \
            if motion or action.kind == "torque" else None
        if motion:
            free = self.free_factor * share
            return max(float(np.linalg.norm(shift)) / (self.config.force * free),
                       float(np.linalg.norm(turn)) / (self.config.torque * free))
        moved = turn if action.kind == "torque" else shift
        return float(moved @ np.asarray(action.axis)) / (self.free_motion(action, rot0) * share)

    def touched(self, excess_row: np.ndarray) -> set[int]:
        return {int(i) for i in np.nonzero(excess_row > 0.0)[0]}

    def sampling_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) lower and upper displacement bounds of random sampling [unit]: the rest's box
        grown by the moving part's box, plus ``bounds_margin`` of the moving part's size (the
        official BK-RRT's bounds, which the geometric baselines share)."""
        verts = np.concatenate([self.scene.bodies[i].vertices for i in self.moving])
        m_lo, m_hi = verts.min(axis=0), verts.max(axis=0)
        r_lo, r_hi = self.separated.rest_lo, self.separated.rest_hi
        margin = self.config.bounds_margin * (m_hi - m_lo)
        return (r_lo - m_hi) - margin, (r_hi - m_lo) + margin


@dataclass
class _Node:
    parent: int | None
    pos: np.ndarray
    rot: np.ndarray
    depth: int
    segment: Segment | None


@dataclass
class Push:
    """One push in flight: an action applied from a tree node, one planning step at a time
    (BFS here; ``asmwarp.interlock`` pushes several bodies with one joint action)."""

    pid: int
    node: int
    action: Action
    pos: np.ndarray
    rot: np.ndarray
    segment: Segment
    max_pen: float = 0.0
    touched: set = field(default_factory=set)
    slow: int = 0
    """Consecutive steps with too little progress."""
    travel: float = 0.0
    """Distance [unit] or angle [rad] travelled along the action so far."""
    travel_at: dict = field(default_factory=dict)
    """Index entry -> ``travel`` when this push stored it."""


def _chain(nodes: list[_Node], idx: int | None) -> list[int]:
    """Indices of the nodes from the root's child down to ``idx``, one per segment of its path."""
    out = []
    while idx is not None and nodes[idx].segment is not None:
        out.append(idx)
        idx = nodes[idx].parent
    return out[::-1]


def ended_state_is_new(index: StateIndex, node_index: StateIndex, pos, rot, pid: int, *, cycled: bool) -> bool:
    """Whether a push that ended at state (pos, rot) makes a new node of the tree (Algorithm 1's
    similarity test, for one body or, in ``asmwarp.interlock``, a joint state of several): one
    that stalled or was cut is new when unlike any other push's states in ``index`` (this push
    is ``pid``); one that cycled is, by definition, like its own earlier states, and is new when
    unlike every node of the tree (``node_index``): a screw that has threaded out of its hole
    and spins in place there."""
    if cycled:
        return not node_index.similar(pos, rot)
    return not index.similar(pos, rot, keep=lambda i: index.owner(i) != pid)


def node_path(nodes: list, idx: int, tail: Segment | None = None) -> list[Segment]:
    """The segments from the root of a search tree down to node ``idx`` (each node has
    ``parent`` and ``segment``, the push that reached it), then ``tail`` if given."""
    return [nodes[i].segment for i in _chain(nodes, idx)] + ([] if tail is None else [tail])


@dataclass
class _Search:
    """One problem's BFS state inside a shared batch."""

    problem: RemovalProblem
    actions: list[Action]
    index: StateIndex
    nodes: list[_Node]
    queue: deque
    result: PathResult
    pen_of_node: dict
    node_index: StateIndex
    """The states of the tree's nodes (owner: node index)."""
    best: tuple = (0.0, 0)
    """(distance from the start, node index) of the best partial path."""
    tainted: set = field(default_factory=set)
    """Nodes whose segment broke a candidate path under the strict check: none of their
    descendants is expanded."""
    done: bool = False
    deadline: float | None = None
    """When the search's budget runs out (``Budget.deadline``): a candidate's check stops there."""


class PlannerBfs:
    """Algorithm 1 with batched pushes (see the module docstring)."""

    name = "bfs"

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        return self.run_many([problem], budget, max_depth=max_depth)[0]

    def run_many(self, problems: list[RemovalProblem], budget: Budget, *, max_depth: int | None = None,
                 capacity: int | None = None, slots: int | None = None) -> list[PathResult]:
        """Independent searches (every remaining part of an assembly, or a part of each of several
        assemblies) sharing one batch of worlds; each ends on its own success. Frontier nodes fill
        free world slots in problem order, then FIFO, so the outcome is deterministic.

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
        searches = [self._start(p) for p in problems]
        for s in searches:
            s.deadline = budget.deadline()
        scenes = []
        for p in problems:
            if all(p.scene is not s for s in scenes):
                scenes.append(p.scene)
        where = {id(s): i for i, s in enumerate(scenes)}
        cfg = problems[0].config
        nact = max(len(s.actions) for s in searches)
        cap = (capacity or cfg.max_worlds or (slots * len(problems) if slots else None)
               or default_worlds(scenes[0].device, nact * len(problems)))
        sim = BatchSim(scenes, cap, rotation=any(p.rotation for p in problems))
        active: list[tuple[_Search, Push]] = []
        pids = itertools.count()
        while True:
            if budget.out_of_time():
                for s in searches:
                    if not s.done:
                        s.result.status = Status.TIMEOUT
                break
            self._fill(searches, active, cap, slots or cap, budget, max_depth, pids)
            if not active:
                break
            sim.load([s.problem.spec(p.pos, p.rot, p.action, where[id(s.problem.scene)]) for s, p in active])
            step = sim.step()
            still = []
            for k, (s, push) in enumerate(active):
                if s.done:
                    continue
                s.result.sim_steps += 1
                if self._advance(s, push, step, k):
                    still.append((s, push))
            active[:] = [(s, p) for s, p in still if not s.done]
            if budget.report is not None:
                depth = max(s.result.depth_reached for s in searches)
                budget.report(f"depth {depth} reached, {sum(s.result.nodes_expanded for s in searches)} nodes expanded")
        out = []
        for s in searches:
            if not s.done:
                s.result.segments = node_path(s.nodes, s.best[1])
                s.result.max_penetration = s.pen_of_node[s.best[1]]
            s.result.time_s = budget.elapsed()
            out.append(s.result)
        return out

    @staticmethod
    def _fill(searches: list[_Search], active: list, cap: int, slots: int, budget: Budget, max_depth: int | None,
              pids) -> None:
        """Add whole frontier nodes' pushes to ``active`` (search, push) while the batch has
        ``cap`` worlds free for them and their search holds at most ``slots``; ``pids`` numbers
        the pushes."""
        held = {id(s): 0 for s in searches}
        for s, _ in active:
            held[id(s)] += 1
        for s in searches:
            while (not s.done and s.queue and len(active) + len(s.actions) <= cap
                   and held[id(s)] + len(s.actions) <= slots):
                if budget.out_of_expansions(s.result.nodes_expanded):
                    break
                n = s.queue.popleft()
                if max_depth is not None and s.nodes[n].depth >= max_depth:
                    continue
                if s.tainted and s.tainted.intersection(_chain(s.nodes, n)):
                    continue
                s.result.nodes_expanded += 1
                node = s.nodes[n]
                for a in s.actions:
                    active.append((s, Push(next(pids), n, a, node.pos, node.rot, Segment(a, [], [], [], []))))
                held[id(s)] += len(s.actions)

    @staticmethod
    def _start(problem: RemovalProblem) -> _Search:
        cfg = problem.config
        actions = action_set(cfg, rotation=problem.rotation)
        index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        index.add(np.zeros(3), IDENTITY_QUAT, owner=ROOT_OWNER)
        node_index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        node_index.add(np.zeros(3), IDENTITY_QUAT, owner=0)
        search = _Search(problem, actions, index, [_Node(None, np.zeros(3), IDENTITY_QUAT.copy(), 0, None)],
                         deque([0]), PathResult(Status.EXHAUSTED, [], directions_tried=[a.label for a in actions]),
                         {0: 0.0}, node_index)
        if problem.separated(np.eye(4)):
            search.result.status = Status.ALREADY_FREE
            search.done = True
        return search

    @staticmethod
    def _advance(s: _Search, push: Push, step, k: int) -> bool:
        """Process world ``k``'s planning step for ``push``; whether the push goes on."""
        problem, cfg, index, result = s.problem, s.problem.config, s.index, s.result
        push.max_pen = max(push.max_pen, float(step.part_pen[k].max()))
        push.touched |= problem.touched(step.part_excess[k])
        node = s.nodes[push.node]
        if node.depth == 0:
            result.blocking[push.action.label] = sorted(set(result.blocking.get(push.action.label, ())) | push.touched)
        kept = problem.kept_step(step, k)
        if kept is None:  # it overshoots within its first saved state: it stops where it was
            return PlannerBfs._stop(s, push, cycled=False)
        pos, rot, sub_pos, sub_rot, share = kept
        moved = problem.progress(push.action, push.pos, push.rot, pos, rot, share)
        push.pos, push.rot = pos, rot
        push.segment.pos.append(pos)
        push.segment.rot.append(rot)
        push.segment.sub_pos.append(sub_pos)
        push.segment.sub_rot.append(sub_rot)
        if problem.separated(problem.pose(pos, rot)):
            segments = node_path(s.nodes, push.node, push.segment)
            valid, bad = problem.accept(segments, s.deadline) if problem.accept is not None else (True, None)
            if valid is None:  # the budget ran out while it was checked: nothing can be reported
                result.status = Status.TIMEOUT
                s.done = True
                return False
            if not valid:
                result.rejected += 1
                chain = _chain(s.nodes, push.node)
                if bad is not None and bad < len(chain):
                    s.tainted.add(chain[bad])
                return False
            result.status = Status.SUCCESS
            result.segments = segments
            result.verified = problem.accept is not None
            result.max_penetration = max(s.pen_of_node[push.node], push.max_pen)
            result.depth_reached = max(result.depth_reached, node.depth + 1)
            s.done = True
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
        return PlannerBfs._stop(s, push, cycled=cycled)

    @staticmethod
    def _stop(s: _Search, push: Push, *, cycled: bool) -> bool:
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
