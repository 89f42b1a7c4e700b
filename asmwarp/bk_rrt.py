"""BK-RRT (Zickler and Veloso 2009; paper App. C.1), the physics-guided RRT baseline: a tree of
states grown by one planning step under a random action from the node nearest a random sample.
States are those of ``asmwarp.search``: the moving body's centre-of-mass displacement and
rotation from the assembled pose, in simulation units."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.actions import action_set, random_action
from asmwarp.search import IDENTITY_QUAT, Budget, PathResult, RemovalProblem, Segment
from asmwarp.similarity import quat_distance
from asmwarp.simulation import BatchSim
from asmwarp.status import Status


class PlannerBkRrt:
    """BK-RRT (Zickler and Veloso 2009; paper App. C.1): sample a state in the bounds, extend the
    nearest tree node by one planning step under a random action. Batches of ``max_worlds``
    extensions are simulated together; by default one per action of the action set on every
    device, not a GPU's wide default: each batch extends the tree as it stood before the batch,
    so a wider one mostly adds nodes for the host to check (``benchmarks/RESULTS.md`` compares
    the widths)."""

    name = "bk-rrt"

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        cfg = problem.config
        if problem.separated(np.eye(4)):
            return PathResult(Status.ALREADY_FREE, [], time_s=budget.elapsed())
        lower, upper = problem.sampling_bounds()
        pos = [np.zeros(3)]
        rot = [IDENTITY_QUAT.copy()]
        parent: list[int] = [-1]
        segs: list[Segment | None] = [None]
        pens = [0.0]
        result = PathResult(Status.TIMEOUT, [], directions_tried=["random"])
        batch = cfg.max_worlds or len(action_set(cfg, rotation=problem.rotation))
        sim = BatchSim(problem.scene, batch, rotation=problem.rotation)
        unjudged = False
        """A candidate's check did not finish by the budget's deadline: the search ends."""
        while not unjudged and not budget.out_of_time() and not budget.out_of_expansions(result.nodes_expanded):
            P, Q = np.array(pos), np.array(rot)
            specs, picks = [], []
            for _ in range(batch):
                target = lower + rng.random(3) * (upper - lower)
                d = np.linalg.norm(P - target, axis=1)
                if problem.rotation:
                    qt = Rotation.random(random_state=rng).as_quat()
                    d = d + problem.size * quat_distance(Q, qt)
                i = int(np.argmin(d))
                a = random_action(cfg, rng, rotation=problem.rotation)
                specs.append(problem.spec(P[i], Q[i], a))
                picks.append((i, a))
            sim.load(specs)
            step = sim.step()
            result.sim_steps += len(specs)
            result.nodes_expanded += len(specs)
            def path_to(j: int) -> list[Segment]:
                path = []
                while j > 0:
                    path.append(segs[j])
                    j = parent[j]
                return path[::-1]

            for k, (i, a) in enumerate(picks):
                kept = problem.kept_step(step, k)
                if kept is None:  # it overshoots at once: no new node
                    continue
                p, q, sub_p, sub_q, _ = kept
                pos.append(p)
                rot.append(q)
                parent.append(i)
                segs.append(Segment(a, [p], [q], [sub_p], [sub_q]))
                pens.append(max(pens[i], float(step.part_pen[k].max())))
                if problem.separated(problem.pose(p, q)):
                    path = path_to(len(pos) - 1)
                    valid = problem.accept(path, budget.deadline())[0] if problem.accept is not None else True
                    if valid is None:  # the budget ran out while it was checked (status TIMEOUT)
                        unjudged = True
                        for column in (pos, rot, parent, segs, pens):
                            column.pop()
                        break
                    if not valid:  # a broken path: the node goes, and no extension starts from it
                        result.rejected += 1
                        for column in (pos, rot, parent, segs, pens):
                            column.pop()
                        continue
                    result.status = Status.SUCCESS
                    result.verified = problem.accept is not None
                    result.segments = path
                    result.max_penetration = pens[-1]
                    result.depth_reached = len(path)
                    result.time_s = budget.elapsed()
                    return result
        far = int(np.argmax(np.linalg.norm(np.array(pos), axis=1)))
        result.segments = path_to(far) if far > 0 else []
        result.max_penetration = pens[far]
        result.depth_reached = len(result.segments)
        result.time_s = budget.elapsed()
        return result
