"""Interlocking moves (paper §6.4): two parts pushed by different actions at the same time.

When neither part of an interlocked pair comes out alone, nor the pair as one rigid body, each
member gets its own action and the simulator integrates both bodies together
(``BatchSim(bodies=2)``: a contact between them acts on both, so one can turn the other). The
search is Algorithm 1 over *joint* actions, with the BFS planner's push rules
(``asmwarp.bfs``): a push ends when it stalls, cycles or is cut, and a new state unlike any
searched before becomes a node one level deeper. A joint state is both members' displacements
and rotations, similar to another when each member's is.

The move succeeds when every member is out of the rest (each member's own ``SeparationTest``
against the parts still present). A member that comes out ends the push; from then on it holds
still (zero wrench) while the others keep searching, so a node there branches 12 ways, not 138,
and such nodes are expanded first. The pushes that give both members the same force are left
out: they are the rigid pair's push, which the sub-assembly move has tried.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from asmwarp.actions import Action, action_set, wrench
from asmwarp.config import SearchConfig
from asmwarp.kernels.types import MAX_BODIES
from asmwarp.search import (
    IDENTITY_QUAT,
    ROOT_OWNER,
    Budget,
    PathResult,
    Push,
    RemovalProblem,
    Segment,
    ended_state_is_new,
    node_path,
)
from asmwarp.similarity import StateIndex, quat_distance
from asmwarp.simulation import BatchSim, BodySpec, Scene, WorldSpec, default_worlds
from asmwarp.status import Status

HOLD = Action("hold", "force", (0.0, 0.0, 0.0), 0.0)
"""The action of a member that is already out: no wrench, so it stays where it is."""


@dataclass(frozen=True)
class JointAction:
    """One action per member of an interlocking move."""

    actions: tuple[Action, ...]
    names: tuple[str, ...]
    """Part ids of the members, in member order."""
    kind: str = "joint"

    @property
    def label(self) -> str:
        return "; ".join(f"{n} {a.label}" for n, a in zip(self.names, self.actions))

    def to_dict(self) -> dict:
        """The plan file's action entry: kind 'joint', no axis of its own, and each member's action."""
        return {"kind": self.kind, "axis": [0.0, 0.0, 0.0], "magnitude": 0.0, "label": self.label,
                "members": {n: a.to_dict() for n, a in zip(self.names, self.actions)}}


def joint_actions(config: SearchConfig, names: tuple[str, ...], active: list[bool], *,
                  rotation: bool) -> list[JointAction]:
    """Every combination of one action per active member (HOLD for the others), in a fixed
    order, less those giving all active members the same force (the rigid group's push)."""
    single = action_set(config, rotation=rotation)
    choices = [single if a else [HOLD] for a in active]
    out = []
    for combo in itertools.product(*choices):
        moving = [a for a, on in zip(combo, active) if on]
        if len(moving) > 1 and all(a == moving[0] for a in moving) and moving[0].kind == "force":
            continue
        out.append(JointAction(tuple(combo), names))
    return out


class InterlockProblem:
    """A pair of parts moved by different actions against the parts still present.

    Each member is also seen as a single-part ``RemovalProblem`` with the other member absent:
    its mass properties, free-flight motion, progress and separation from the rest.
    """

    def __init__(self, scene: Scene, members: tuple[int, ...], absent: tuple[int, ...], config: SearchConfig,
                 *, rotation: bool):

        if len(members) != MAX_BODIES:
            raise ValueError(f"an interlocking move takes {MAX_BODIES} parts, not {len(members)}")
        self.scene = scene
        self.members = tuple(members)
        self.moving = self.members
        self.absent = tuple(absent)
        self.config = config
        self.rotation = rotation
        self.views = [RemovalProblem(scene, (m,), self.absent + tuple(o for o in self.members if o != m), config,
                                     rotation=rotation) for m in self.members]
        self.fixed = self.views[0].fixed
        self.names = tuple(scene.part_ids[m] for m in self.members)
        self.size = max(v.size for v in self.views)
        self.overshoot_limit = self.views[0].overshoot_limit
        self.accept = None
        """As ``RemovalProblem.accept``: when set, the strict re-check of a candidate joint path."""

    kept_step = RemovalProblem.kept_step
    """World ``k``'s planning step as the search keeps it, for B bodies (``RemovalProblem.kept_step``)."""

    def part_poses(self, pos: np.ndarray, rot: np.ndarray) -> dict[int, np.ndarray]:
        """Part index -> (4, 4) pose of each member at a joint state (B, 3), (B, 4)."""
        return {m: v.pose(pos[b], rot[b]) for b, (m, v) in enumerate(zip(self.members, self.views))}

    def out(self, pos: np.ndarray, rot: np.ndarray) -> list[bool]:
        """Whether each member is out of the rest at a joint state."""
        return [v.separated(v.pose(pos[b], rot[b])) for b, v in enumerate(self.views)]

    def spec(self, pos: np.ndarray, rot: np.ndarray, joint: JointAction) -> WorldSpec:
        bodies = []
        for b, (m, a) in enumerate(zip(self.members, joint.actions)):
            force, torque = wrench(a, self.config)
            bodies.append(BodySpec((m,), tuple(pos[b]), tuple(rot[b]), force, torque))
        first = bodies[0]
        return WorldSpec(moving=first.moving, absent=self.absent, pos=first.pos, rot=first.rot, force=first.force,
                         torque=first.torque, others=tuple(bodies[1:]))

    def motion(self, joint: JointAction, pos0, rot0, pos1, rot1) -> tuple[float, np.ndarray]:
        """One planning step's motion: the largest progress of a pushed member along its action,
        as a fraction of its free flight [-], and (B,) each member's travel along its action
        [unit or rad] (0 for a held member)."""
        progress, travel = -np.inf, np.zeros(len(self.views))  # every joint action pushes a member
        for b, (v, a) in enumerate(zip(self.views, joint.actions)):
            if a is not HOLD:
                fraction = v.progress(a, pos0[b], rot0[b], pos1[b], rot1[b])
                progress = max(progress, float(fraction))
                travel[b] = fraction * v.free_motion(a, rot0[b])
        return progress, travel


@dataclass
class _Node:
    parent: int | None
    pos: np.ndarray
    rot: np.ndarray
    out: list[bool]
    depth: int
    segment: Segment | None


class PlannerInterlock:
    """Algorithm 1 over joint actions (see the module docstring); one node's pushes per batch."""

    name = "bfs-interlock"

    def run(self, problem: InterlockProblem, budget: Budget, max_depth: int | None = None) -> PathResult:
        cfg = problem.config
        nb = len(problem.members)
        start_pos, start_rot = np.zeros((nb, 3)), np.tile(IDENTITY_QUAT, (nb, 1))
        index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        index.add(start_pos, start_rot, owner=ROOT_OWNER)
        node_index = StateIndex(cfg.translation_threshold, cfg.rotation_threshold, rotation=problem.rotation)
        node_index.add(start_pos, start_rot, owner=0)
        out0 = problem.out(start_pos, start_rot)
        nodes = [_Node(None, start_pos, start_rot, out0, 0, None)]
        pen_of = {0: 0.0}
        result = PathResult(Status.EXHAUSTED, [])
        if all(out0):
            result.status = Status.ALREADY_FREE
            return result
        queue = [0]
        pid = 0
        sim = None
        while queue:
            if budget.out_of_time():
                result.status = Status.TIMEOUT
                break
            # a node with a member out branches 12 ways, not 138, and is nearer the goal: first
            n = queue.pop(next((k for k, i in enumerate(queue) if any(nodes[i].out)), 0))
            node = nodes[n]
            if max_depth is not None and node.depth >= max_depth:
                continue
            result.nodes_expanded += 1
            joints = joint_actions(cfg, problem.names, [not o for o in node.out], rotation=problem.rotation)
            cap = cfg.max_worlds or default_worlds(problem.scene.device, len(joints))
            if sim is None or sim.capacity < min(cap, len(joints)):
                sim = BatchSim(problem.scene, min(cap, len(joints)), rotation=problem.rotation, bodies=nb)
            pushes = []
            for j in joints:
                # the push's travel is per member here: (B,) [unit or rad]
                pushes.append(Push(pid, n, j, node.pos, node.rot, Segment(j, [], [], [], []), travel=np.zeros(nb)))
                pid += 1
            while pushes:
                if budget.out_of_time():
                    break
                batch, rest = pushes[: sim.capacity], pushes[sim.capacity:]
                sim.load([problem.spec(p.pos, p.rot, p.action) for p in batch])
                step = sim.step()
                result.sim_steps += len(batch)
                still = []
                for k, push in enumerate(batch):
                    state = self._advance(problem, (index, node_index), nodes, pen_of, queue, result, push, step,
                                          k, budget.deadline())
                    if state == "success":
                        result.time_s = budget.elapsed()
                        return result
                    if state == "unjudged":  # the budget ran out while a candidate was checked
                        result.status = Status.TIMEOUT
                        queue.clear()  # its time is out: the loops end at their budget tests
                        break
                    if state == "going":
                        still.append(push)
                pushes = still + rest
        # the best partial path: to the node furthest from the start
        best = max(range(len(nodes)), key=lambda i: float(np.linalg.norm(nodes[i].pos, axis=-1).sum())
                   + problem.size * float(quat_distance(nodes[i].rot, start_rot).sum()))
        result.segments = node_path(nodes, best)
        result.max_penetration = pen_of[best]
        result.time_s = budget.elapsed()
        return result

    @staticmethod
    def _advance(problem: InterlockProblem, indices: tuple[StateIndex, StateIndex], nodes: list[_Node], pen_of: dict,
                 queue: list, result: PathResult, push: Push, step, k: int, deadline: float | None = None) -> str:
        """Process world ``k``'s planning step for ``push``: 'success', 'going', 'ended', or
        'unjudged' (a candidate whose strict check did not finish by ``deadline``). ``indices``
        are every push's states and the tree's nodes (``search.ended_state_is_new``)."""
        cfg = problem.config
        index = indices[0]
        push.max_pen = max(push.max_pen, float(step.part_pen[k].max()))
        node = nodes[push.node]
        kept = problem.kept_step(step, k)
        if kept is None:  # it overshoots within its first saved state: it ends where it was
            if push.segment.pos:
                return PlannerInterlock._end(problem, indices, nodes, pen_of, queue, result, push, cycled=False,
                                             came_out=False)
            return "ended"
        pos, rot, sub_pos, sub_rot, share = kept
        moved, travel = problem.motion(push.action, push.pos, push.rot, pos, rot)
        moved /= share  # of the free flight of the kept substeps
        push.travel = push.travel + travel
        push.pos, push.rot = pos, rot
        push.segment.pos.append(pos)
        push.segment.rot.append(rot)
        push.segment.sub_pos.append(sub_pos)
        push.segment.sub_rot.append(sub_rot)
        out = problem.out(pos, rot)
        if all(out):
            segments = node_path(nodes, push.node, push.segment)
            valid = problem.accept(segments, deadline)[0] if problem.accept is not None else True
            if valid is None:
                return "unjudged"
            if not valid:
                result.rejected += 1
                return "ended"
            result.status = Status.SUCCESS
            result.segments = segments
            result.verified = problem.accept is not None
            result.max_penetration = max(pen_of[push.node], push.max_pen)
            result.depth_reached = max(result.depth_reached, node.depth + 1)
            return "success"
        came_out = any(o and not was for o, was in zip(out, node.out))
        lag = np.array([2.0 * (cfg.translation_threshold if a.kind == "force" else 2.0 * cfg.rotation_threshold)
                        for a in push.action.actions])
        cycled = index.similar(pos, rot, keep=lambda i: i in push.travel_at
                               and bool(np.any(push.travel - push.travel_at[i] > lag)))
        push.slow = push.slow + 1 if moved < cfg.stall_ratio else 0
        first = len(push.segment.pos) == 1
        stalled = push.slow >= (1 if first else cfg.stall_patience)
        capped = len(push.segment.pos) >= cfg.max_push_steps
        entry = index.add(pos, rot, owner=push.pid)
        push.travel_at[entry] = push.travel.copy()
        if not (came_out or cycled or stalled or capped):
            return "going"
        return PlannerInterlock._end(problem, indices, nodes, pen_of, queue, result, push, cycled=cycled,
                                     came_out=came_out)

    @staticmethod
    def _end(problem: InterlockProblem, indices: tuple[StateIndex, StateIndex], nodes: list[_Node], pen_of: dict,
             queue: list, result: PathResult, push: Push, *, cycled: bool, came_out: bool) -> str:
        """End ``push`` at its current state: a node one level deeper where a member came out
        or the state is new by BFS's rule (``search.ended_state_is_new``). Returns 'ended'."""
        pos, rot, node = push.pos, push.rot, nodes[push.node]
        index, node_index = indices
        if came_out or ended_state_is_new(index, node_index, pos, rot, push.pid, cycled=cycled):
            nodes.append(_Node(push.node, pos, rot, problem.out(pos, rot), node.depth + 1, push.segment))
            node_index.add(pos, rot, owner=len(nodes) - 1)
            pen_of[len(nodes) - 1] = max(pen_of[push.node], push.max_pen)
            queue.append(len(nodes) - 1)
            result.depth_reached = max(result.depth_reached, node.depth + 1)
        return "ended"

