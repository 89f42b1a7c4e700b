"""Geometric baselines of the paper (App. C): the SDF collider they share, T-RRT and MV+T-RRT.

These planners ignore physics: they search the moving body's configuration space (translation,
plus rotation with ``rotation=True``) for a collision-free path from the assembled state to a
disassembled one (``RemovalProblem.separated``). A state is valid when, for every fixed part,
its SDF penetration in both directions stays within the pair's initial penetration plus
``SearchConfig.geometric_margin_fraction`` of the collision margin (the rest is left for the
grid's interpolation error, which the strict check does not forgive); a motion is valid when
its states, interpolated so that no point of the body moves more than
``SearchConfig.collision_resolution`` between two of them, all are. Every edge is checked in one launch of ``kernels/collide.py``.

What runs where (the OMPL planners RRT, RRT-Connect and BiRRT, on this collider, are in
``asmwarp.ompl_planners``):
  - ``trrt``: targetless RRT (Aguinaga et al. 2008; paper App. C), our own, as the official
    code: with probability ``goal_bias`` (and on the first iteration) the tree extends from the
    node nearest to leaving the rest's bounding box straight out of it, along one axis; else
    towards a uniform sample, by at most ``extend_range``. Every checked state on an edge up to
    its first invalid one becomes a node.
  - ``matevec-trrt``: straight lines along the mating vectors first (the official code's: the
    face normals of the moving and the fixed parts, merged greedily when their dot product
    exceeds ``mating_merge_dot``), shortest escape first, each held to the strict check where the
    problem has one (a rejected line gives way to the next); T-RRT when no line works. Lines are
    tried with rotation too: a translation is a motion of SE(3).
Distances between states are ``|dp| + r * angle`` (r: the moving vertices' largest distance
from the centre of mass), which bounds how far any point of the body moves.

States are, as in ``asmwarp.search``, the centre-of-mass displacement and rotation from the
assembled pose, in simulation units. Paths are reported as segments of one straight motion
each, with actions of kind ``path``. T-RRT and MV+T-RRT are deterministic per seed.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.actions import Action
from asmwarp.config import DisassembledTest
from asmwarp.device_model import POSE_ROUND_OFF
from asmwarp.kernels.collide import pose_penetration
from asmwarp.kernels.types import PART_ABSENT, PART_FIXED, PART_MOVING
from asmwarp.search import IDENTITY_QUAT, Budget, PathResult, RemovalProblem, Segment, hold_to_check
from asmwarp.simulation import lanes_for
from asmwarp.status import Status

STRAIGHT_TOLERANCE = 1e-6
"""A waypoint within this of the straight motion between its neighbours is dropped from a
path, so that one straight motion is one segment [unit]."""
MIN_AXIS = 1e-12
"""Direction components below this do not bound a straight-line escape [-]."""


# ----------------------------------------------------------------------------------------------
# states and collision


class Collider:
    """Validity of poses of one problem's moving body, batched through ``kernels/collide.py``."""

    def __init__(self, problem: RemovalProblem):
        import warp as wp


        scene = problem.scene
        n = scene.nparts
        state = np.full(n, int(PART_ABSENT), np.int32)
        state[list(problem.fixed)] = int(PART_FIXED)
        state[list(problem.moving)] = int(PART_MOVING)
        # a point may sink this far beyond its depth at rest: the part of the margin the SDF's
        # error does not need, and the round-off of re-posing it
        allowance = problem.config.geometric_margin_fraction * scene.sim.collision_margin + POSE_ROUND_OFF
        self.problem = problem
        self.resolution = problem.config.collision_resolution
        self.device = scene.device
        self.lanes = lanes_for(scene.device)
        self.part_state = wp.array(state, dtype=int, device=self.device)
        self.allowance = float(allowance)
        self.com = wp.vec3(*np.asarray(problem.com, np.float32))
        verts = np.concatenate([scene.bodies[i].vertices for i in problem.moving])
        # the largest distance of a moving vertex from the centre of mass [unit]: how far a turn
        # of one radian moves any point (0 without rotation)
        self.radius = float(np.max(np.linalg.norm(verts - problem.com, axis=1))) if problem.rotation else 0.0
        self.states_checked = 0

    def penetration(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """(N, nparts) deepest penetration per fixed part [unit] of N poses ((N, 3) displacements
        [unit], (N, 4) quaternions xyzw)."""
        return self._launch(pos, rot, prefix=False)[0]

    def valid_prefix(self, pos: np.ndarray, rot: np.ndarray) -> int:
        """How many of N poses, in order, are valid before the first invalid one (N if none is);
        the poses after it are skipped."""
        return self._launch(pos, rot, prefix=True)[1]

    def _launch(self, pos: np.ndarray, rot: np.ndarray, *, prefix: bool) -> tuple[np.ndarray, int]:
        import warp as wp


        n, nparts = len(pos), self.problem.scene.nparts
        d = self.device
        pen = wp.empty((n, nparts), dtype=float, device=d)
        excess = wp.empty((n, nparts), dtype=float, device=d)
        first_invalid = wp.empty(1, dtype=int, device=d)
        pose_penetration(self.problem.scene.model, self.part_state, self.allowance, self.com,
                         wp.array(np.asarray(pos, np.float32), dtype=wp.vec3, device=d),
                         wp.array(np.asarray(rot, np.float32), dtype=wp.quat, device=d), pen, excess,
                         first_invalid, lanes=self.lanes, prefix=prefix)
        self.states_checked += n
        return pen.numpy().astype(np.float64), int(first_invalid.numpy()[0])

    def distance(self, p0, q0, p1, q1) -> np.ndarray:
        """Bound on how far any point of the body moves between two states [unit]; broadcasts."""
        dp = np.linalg.norm(np.asarray(p1) - np.asarray(p0), axis=-1)
        if self.radius == 0.0:
            return dp
        dot = np.abs(np.sum(np.asarray(q0) * np.asarray(q1), axis=-1))
        return dp + self.radius * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))

    def edge(self, p0, q0, p1, q1, spacing: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """States along the straight motion from (p0, q0) to (p1, q1), the start excluded and the
        end included, at most ``spacing`` apart (default: the collision resolution)."""
        step = self.resolution if spacing is None else spacing
        n = max(1, math.ceil(float(self.distance(p0, q0, p1, q1)) / step))
        return interpolate(p0, q0, p1, q1, np.arange(1, n + 1) / n)

    def edge_prefix(self, p0, q0, p1, q1) -> tuple[np.ndarray, np.ndarray]:
        """The valid states along a straight motion up to its first invalid one (one launch)."""
        pos, rot = self.edge(p0, q0, p1, q1)
        k = self.valid_prefix(pos, rot)
        return pos[:k], rot[:k]

    def edge_valid(self, p0, q0, p1, q1) -> bool:
        """Whether every state of a straight motion is valid (one launch)."""
        pos, rot = self.edge(p0, q0, p1, q1)
        return self.valid_prefix(pos, rot) == len(pos)


def interpolate(p0, q0, p1, q1, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions (linear) and (T, 4) quaternions (shortest-arc slerp) at fractions t."""
    t = np.asarray(t, float)[:, None]
    pos = np.asarray(p0, float) + t * (np.asarray(p1, float) - np.asarray(p0, float))
    r0 = Rotation.from_quat(q0)
    turn = (Rotation.from_quat(q1) * r0.inv()).as_rotvec()
    rot = (Rotation.from_rotvec(t * turn) * r0).as_quat()
    return pos, rot


def sample_state(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray, *,
                 rotation: bool) -> tuple[np.ndarray, np.ndarray]:
    """A uniform displacement within the bounds, with a uniform rotation or none."""
    pos = lower + rng.random(3) * (upper - lower)
    rot = Rotation.random(random_state=rng).as_quat() if rotation else IDENTITY_QUAT.copy()
    return pos, rot


def exit_gap(problem: RemovalProblem) -> float:
    """How far beyond the rest's bounding box a straight escape ends [unit]: one resolution step,
    so that the boxes are disjoint, plus the STRICT test's clearance when that test is used."""
    cfg = problem.config
    strict = cfg.strict_clearance if cfg.disassembled == DisassembledTest.STRICT else 0.0
    return cfg.collision_resolution + strict


def moving_boxes(problem: RemovalProblem, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) lower and upper corners of the moving body's bounding box at N states [unit]."""
    hull = problem.separated.hull_moving - problem.com
    world = np.einsum("nij,hj->nhi", Rotation.from_quat(rot).as_matrix(), hull) + (problem.com + pos)[:, None, :]
    return world.min(axis=1), world.max(axis=1)


# ----------------------------------------------------------------------------------------------
# paths


def straight_waypoints(collider: Collider, pos: list, rot: list) -> tuple[list, list]:
    """Drop every waypoint that lies on the straight motion between its neighbours."""
    keep_p, keep_r = [pos[0]], [rot[0]]
    for i in range(1, len(pos) - 1):
        a_p, a_r = keep_p[-1], keep_r[-1]
        whole = float(collider.distance(a_p, a_r, pos[i + 1], rot[i + 1]))
        part = float(collider.distance(a_p, a_r, pos[i], rot[i]))
        if whole > 0.0:
            on_p, on_r = interpolate(a_p, a_r, pos[i + 1], rot[i + 1], [part / whole])
            if float(collider.distance(on_p[0], on_r[0], pos[i], rot[i])) <= STRAIGHT_TOLERANCE:
                continue
        keep_p.append(pos[i])
        keep_r.append(rot[i])
    if len(pos) > 1:
        keep_p.append(pos[-1])
        keep_r.append(rot[-1])
    return keep_p, keep_r


def path_segments(collider: Collider, pos: list, rot: list, label: str) -> list[Segment]:
    """One ``path`` segment per edge between waypoints, framed every ``path_frame_step``; the
    action's axis is the edge's translation direction (0 if none)."""
    step = collider.problem.config.path_frame_step
    segments = []
    for (p0, q0), (p1, q1) in zip(zip(pos[:-1], rot[:-1]), zip(pos[1:], rot[1:])):
        move = np.asarray(p1) - np.asarray(p0)
        length = float(np.linalg.norm(move))
        axis = tuple(float(x) for x in (move / length if length > 0.0 else np.zeros(3)))
        fp, fr = collider.edge(p0, q0, p1, q1, spacing=step)
        segments.append(Segment(Action(label, "path", axis, 0.0), list(fp), list(fr)))
    return segments


def path_result(collider: Collider, status: Status, pos: list, rot: list, label: str,
                budget: Budget, *, expansions: int, tried: list[str]) -> PathResult:
    """A PathResult of a waypoint path, one segment per straight motion; its deepest penetration
    measured along every edge at the collision resolution, in one launch."""
    pos, rot = straight_waypoints(collider, pos, rot)
    segments = path_segments(collider, pos, rot, label)
    max_pen = 0.0
    if segments:
        parts = [collider.edge(p0, q0, p1, q1) for p0, q0, p1, q1 in zip(pos[:-1], rot[:-1], pos[1:], rot[1:])]
        pen = collider.penetration(np.concatenate([p for p, _ in parts]), np.concatenate([r for _, r in parts]))
        max_pen = float(pen.max(initial=0.0))
    return PathResult(status, segments, nodes_expanded=expansions, max_penetration=max_pen,
                      depth_reached=len(segments), directions_tried=tried, time_s=budget.elapsed())


def already_free(problem: RemovalProblem, budget: Budget) -> PathResult | None:
    """The ALREADY_FREE result when the assembled state is disassembled, else None."""
    if problem.separated(np.eye(4)):
        return PathResult(Status.ALREADY_FREE, [], time_s=budget.elapsed())
    return None


# ----------------------------------------------------------------------------------------------
# T-RRT and MV+T-RRT


class _Tree:
    """A T-RRT tree: states, parents and the moving body's bounding box per node."""

    def __init__(self, problem: RemovalProblem):
        self.problem = problem
        self.pos = np.zeros((1, 3))
        self.rot = IDENTITY_QUAT[None].copy()
        self.parent = np.array([-1])
        self.lo, self.hi = moving_boxes(problem, self.pos, self.rot)

    def __len__(self) -> int:
        return len(self.parent)

    def add_chain(self, node: int, pos: np.ndarray, rot: np.ndarray) -> None:
        """Append states as a chain hanging from ``node``."""
        first = len(self)
        self.pos = np.concatenate([self.pos, pos])
        self.rot = np.concatenate([self.rot, rot])
        self.parent = np.concatenate([self.parent, [node], np.arange(first, first + len(pos) - 1)])
        lo, hi = moving_boxes(self.problem, pos, rot)
        self.lo = np.concatenate([self.lo, lo])
        self.hi = np.concatenate([self.hi, hi])

    def branch(self, node: int) -> tuple[list, list]:
        """States from the root to ``node``."""
        idx = []
        while node >= 0:
            idx.append(node)
            node = int(self.parent[node])
        idx.reverse()
        return list(self.pos[idx]), list(self.rot[idx])

    def nearest_exit(self, rest_lo: np.ndarray, rest_hi: np.ndarray, gap: float) -> tuple[int, np.ndarray]:
        """The official code's targetless goal: over every node and each side of each axis, the
        shortest straight shift that takes the moving body's box out of the rest's box (by
        ``gap``); ties go to the upper side, then the first node. Returns (node, target pos)."""
        up = rest_hi - self.lo + gap  # (N, 3) shift along +axis that clears the upper face
        down = self.hi - rest_lo + gap  # (N, 3) shift along -axis that clears the lower face
        node, axis = np.unravel_index(np.argmin(up), up.shape)
        shift = up[node, axis]
        low_node, low_axis = np.unravel_index(np.argmin(down), down.shape)
        if down[low_node, low_axis] < shift:
            node, axis, shift = low_node, low_axis, -down[low_node, low_axis]
        target = self.pos[node].copy()
        target[axis] += shift
        return int(node), target


class PlannerTrrt:
    """Targetless RRT (paper App. C; see the module docstring)."""

    name = "trrt"

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        """Plan a removal path; ``max_depth`` does not apply to a geometric path and is ignored."""
        free = already_free(problem, budget)
        if free is not None:
            return free
        return self.grow(problem, Collider(problem), rng, budget, tried=[])

    def grow(self, problem: RemovalProblem, collider: Collider, rng: np.random.Generator, budget: Budget,
             *, tried: list[str]) -> PathResult:
        """The T-RRT loop from the assembled state; ``tried`` lists the extensions before it (the
        mating vectors), which count against the budget's expansions."""
        cfg = problem.config
        expanded = len(tried)
        tried = [*tried, self.name]
        lower, upper = problem.sampling_bounds()
        rest_lo, rest_hi = problem.separated.rest_lo, problem.separated.rest_hi
        gap = exit_gap(problem)
        tree = _Tree(problem)
        first = True
        while not budget.out_of_time() and not budget.out_of_expansions(expanded):
            to_goal = first or rng.random() < cfg.goal_bias  # the official code's first is a goal
            first = False
            expanded += 1
            if to_goal:
                node, target = tree.nearest_exit(rest_lo, rest_hi, gap)
                target_rot = tree.rot[node]
            else:
                target, target_rot = sample_state(rng, lower, upper, rotation=problem.rotation)
                dist = collider.distance(tree.pos, tree.rot, target, target_rot)
                node = int(np.argmin(dist))
                if dist[node] > cfg.extend_range:
                    (target,), (target_rot,) = interpolate(tree.pos[node], tree.rot[node], target, target_rot,
                                                           [cfg.extend_range / dist[node]])
            pos, rot = collider.edge_prefix(tree.pos[node], tree.rot[node], target, target_rot)
            if not len(pos):
                continue
            start = len(tree)
            tree.add_chain(node, pos, rot)
            for k in range(len(pos)):
                if problem.separated(problem.pose(pos[k], rot[k])):
                    bp, br = tree.branch(start + k)
                    return path_result(collider, Status.SUCCESS, bp, br, self.name, budget,
                                       expansions=expanded, tried=tried)
        far = int(np.argmax(np.linalg.norm(tree.pos, axis=1)))
        bp, br = tree.branch(far)
        return path_result(collider, Status.TIMEOUT, bp, br, self.name, budget, expansions=expanded,
                           tried=tried)


def mating_vectors(problem: RemovalProblem) -> np.ndarray:
    """(K, 3) unit mating vectors: the face normals of the moving and the fixed parts, merged
    greedily (in lexicographic order, as the official code's ``np.unique``) when their dot
    product exceeds ``mating_merge_dot``."""
    normals = []
    for i in (*problem.moving, *problem.fixed):
        body = problem.scene.bodies[i]
        tri = body.vertices[body.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1)
        normals.append(n[length > 0.0] / length[length > 0.0, None])
    normals = np.unique(np.concatenate(normals), axis=0)
    merged: list[np.ndarray] = []
    for n in normals:
        if not merged or np.max(np.asarray(merged) @ n) <= problem.config.mating_merge_dot:
            merged.append(n)
    return np.asarray(merged)


def escape_length(problem: RemovalProblem, direction: np.ndarray) -> float:
    """How far the moving body must translate along a unit direction from the assembled pose
    until its bounding box is outside the rest's (by ``exit_gap``) [unit]."""
    m_lo, m_hi = moving_boxes(problem, np.zeros((1, 3)), IDENTITY_QUAT[None])
    r_lo, r_hi = problem.separated.rest_lo, problem.separated.rest_hi
    gap = exit_gap(problem)
    best = math.inf
    for i in range(3):
        if direction[i] > MIN_AXIS:
            best = min(best, (r_hi[i] - m_lo[0, i] + gap) / direction[i])
        elif direction[i] < -MIN_AXIS:
            best = min(best, (r_lo[i] - m_hi[0, i] - gap) / direction[i])
    return best


class PlannerMateVecTrrt:
    """MV+T-RRT (Ebinger et al. 2018; paper App. C): straight lines along the mating vectors,
    then T-RRT (see the module docstring)."""

    name = "matevec-trrt"

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        """Plan a removal path; ``max_depth`` does not apply to a geometric path and is ignored."""
        free = already_free(problem, budget)
        if free is not None:
            return free
        collider = Collider(problem)
        vectors = mating_vectors(problem)
        lengths = np.array([escape_length(problem, v) for v in vectors])
        tried = []
        rejected = 0
        start_p, start_r = np.zeros(3), IDENTITY_QUAT.copy()
        for k in np.argsort(lengths, kind="stable"):
            if budget.out_of_time() or budget.out_of_expansions(len(tried)):
                return PathResult(Status.TIMEOUT, [], nodes_expanded=len(tried), directions_tried=tried,
                                  time_s=budget.elapsed())
            v = vectors[k]
            label = "mating ({:+.3f}, {:+.3f}, {:+.3f})".format(*v)
            tried.append(label)
            pos, rot = collider.edge_prefix(start_p, start_r, v * lengths[k], start_r)
            out = next((j for j in range(len(pos)) if problem.separated(problem.pose(pos[j], rot[j]))), None)
            if out is None:
                continue
            line = path_result(collider, Status.SUCCESS, [start_p, pos[out]], [start_r, rot[out]],
                               "mating vector", budget, expansions=len(tried), tried=tried)
            # a line the strict check rejects gives way to the next one
            if hold_to_check(problem, line, budget) or line.status != Status.REJECTED:
                line.rejected = rejected
                return line
            rejected += 1
        result = PlannerTrrt().grow(problem, collider, rng, budget, tried=tried)
        result.rejected += rejected
        return result


GEOMETRIC_PLANNERS = {p.name: p for p in (PlannerTrrt, PlannerMateVecTrrt)}
"""Our own App. C baselines by name (``asmwarp.planners.PLANNERS`` holds every planner)."""
