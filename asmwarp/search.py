"""What every removal planner shares: the problem (``RemovalProblem``), its budget, the path it
finds (``Segment``, ``PathResult``), the strict gate held to a path (``hold_to_check``) and the
tree helpers of the physics-guided searches. The planners themselves are BFS (Algorithm 1,
``asmwarp.bfs``), BK-RRT (``asmwarp.bk_rrt``) and the geometric baselines (``asmwarp.planners``
names them all).

States are the moving body's centre-of-mass displacement and rotation from the assembled pose,
in simulation units.
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.actions import Action, wrench
from asmwarp.config import SearchConfig, StallMeasure
from asmwarp.separation import SeparationTest
from asmwarp.similarity import StateIndex
from asmwarp.simulation import Scene, WorldSpec, pose_matrix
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


def seconds_until(deadline: float | None) -> float | None:
    """Seconds from now until a ``time.perf_counter()`` deadline (never below 0), None for none:
    the timeout of a wait that must end by the deadline."""
    return None if deadline is None else max(deadline - time.perf_counter(), 0.0)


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


class RemovalProblem:
    """One moving set against the parts still present, with its simulator and tests.

    ``accept``, when set, re-checks every path that reaches a disassembled state before a planner
    reports it (``asmwarp.disassembly.StrictGate``); a rejected path is not a success, and BFS
    and BK-RRT go on searching. ``accept_later``, when set, is the same check started elsewhere
    (a process pool): it returns a Future of ``accept``'s verdict, and BFS takes it in when it
    is back (``BfsBatch``); the other planners use ``accept``."""

    def __init__(self, scene: Scene, moving: tuple[int, ...], absent: tuple[int, ...], config: SearchConfig,
                 *, rotation: bool, accept: Acceptor | None = None):
        self.accept = accept
        self.accept_later: Callable[[list[Segment], float | None], Future] | None = None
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


def node_chain(nodes: list, idx: int | None) -> list[int]:
    """Indices of the nodes (each with ``parent`` and ``segment``) from the root's child down to
    ``idx``, one per segment of its path."""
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
    return [nodes[i].segment for i in node_chain(nodes, idx)] + ([] if tail is None else [tail])
