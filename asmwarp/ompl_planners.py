"""The OMPL baselines of the paper's App. C: RRT, RRT-Connect and BiRRT, on the SDF collider
of ``asmwarp.geometric``.

  - ``rrt``: OMPL's RRT. Its goal, as the paper's, is a region: any disassembled state ends the
    search, and the goal-biased samples (``goal_bias``, the official code's 0.2) are one
    disassembled state drawn at random before planning (App. C: "a randomly selected
    disassembled state as the goal").
  - ``rrt-connect``: OMPL's RRTConnect, from the start and from that random disassembled state.
  - ``birrt``: the official code's BiRRT (caelan/motion-planners) is RRT-Connect followed by
    ``shortcut_steps`` random shortcuts; here OMPL's RRTConnect, then OMPL's PathSimplifier
    ``reduceVertices`` for as many steps; where the strict check rejects the shortened path, the
    path before shortcuts is the candidate. Of OMPL's other bidirectional planners, BiTRRT has no
    Python binding in OMPL 2.0, and the bound (L)BKPIECE1 are no RRT.

OMPL seeds one generator per process, once (shared with ``asmwarp.reverse``): these planners are
deterministic per process, not per seed.
"""

from __future__ import annotations

import functools

import numpy as np

from asmwarp.geometric import Collider, already_free, path_result, sample_state
from asmwarp.search import IDENTITY_QUAT, Budget, PathResult, RemovalProblem, hold_to_check
from asmwarp.status import Status

OMPL_SEED_LIMIT = 2**31 - 1
"""OMPL takes a positive 32-bit seed (it rejects 0)."""




def seed_ompl(rng: np.random.Generator) -> None:
    """Seed OMPL's generator from ``rng``, once per process (OMPL fixes its seed at the first random
    number). A seed is drawn every call, so that ``rng`` advances alike whether or not it is used."""
    from asmwarp.reverse import seed_ompl_once

    seed_ompl_once(int(rng.integers(1, OMPL_SEED_LIMIT)))


class _OmplStates:
    """The configuration space in OMPL: R^3 without rotation, SE(3) with it."""

    def __init__(self, collider: Collider, lower: np.ndarray, upper: np.ndarray, *, rotation: bool):
        from ompl import base as ob

        self.rotation = rotation
        self.space = ob.SE3StateSpace() if rotation else ob.RealVectorStateSpace(3)
        bounds = ob.RealVectorBounds(3)
        for i in range(3):
            bounds.setLow(i, float(lower[i]))
            bounds.setHigh(i, float(upper[i]))
        self.space.setBounds(bounds)
        if rotation:
            # OMPL's SO(3) distance is half the rotation angle: weighting it by 2 r makes OMPL's
            # metric the collider's |dp| + r * angle
            self.space.setSubspaceWeight(1, 2.0 * collider.radius)

    def read(self, state) -> tuple[np.ndarray, np.ndarray]:
        if not self.rotation:
            return np.array([state[0], state[1], state[2]]), IDENTITY_QUAT.copy()
        r = state.rotation()
        return np.array([state.getX(), state.getY(), state.getZ()]), np.array([r.x, r.y, r.z, r.w])

    def write(self, state, pos: np.ndarray, rot: np.ndarray) -> None:
        if not self.rotation:
            for i in range(3):
                state[i] = float(pos[i])
            return
        state.setXYZ(*(float(v) for v in pos))
        r = state.rotation()
        r.x, r.y, r.z, r.w = (float(v) for v in rot)


def random_goal(problem: RemovalProblem, collider: Collider, rng: np.random.Generator, budget: Budget,
                lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A uniform random state that is valid and disassembled (the paper's RRT goal), or None when
    the budget ran out first."""
    while not budget.out_of_time():
        pos, rot = sample_state(rng, lower, upper, rotation=problem.rotation)
        if problem.separated(problem.pose(pos, rot)) and collider.valid_prefix(pos[None], rot[None]) == 1:
            return pos, rot
    return None


class PlannerOmpl:
    """An OMPL planner on the SDF collider; subclasses name the planner and set it up."""

    name = ""
    shortcut = False
    """Try ``SearchConfig.shortcut_steps`` shortcuts between the found path's waypoints."""

    def make(self, si, config):
        """The OMPL planner on SpaceInformation ``si``."""
        raise NotImplementedError

    def run(self, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
            max_depth: int | None = None) -> PathResult:
        """Plan a removal path; ``max_depth`` does not apply to a geometric path and is ignored."""
        from ompl import base as ob
        from ompl import geometric as og

        free = already_free(problem, budget)
        if free is not None:
            return free
        seed_ompl(rng)
        collider = Collider(problem)
        lower, upper = problem.sampling_bounds()
        goal = random_goal(problem, collider, rng, budget, lower, upper)
        if goal is None:
            return PathResult(Status.TIMEOUT, [], directions_tried=[self.name], time_s=budget.elapsed())
        states = _OmplStates(collider, lower, upper, rotation=problem.rotation)
        si = ob.SpaceInformation(states.space)
        si.setStateValidityChecker(lambda s: collider.valid_prefix(*(a[None] for a in states.read(s))) == 1)
        edge_validator, disassembled_goal = _ompl_callbacks()
        validator = edge_validator(si, collider, states)
        si.setMotionValidator(validator)
        si.setup()
        goal_region = disassembled_goal(si, problem, states, goal)
        ss = og.SimpleSetup(si)
        start = si.allocState()
        states.write(start, np.zeros(3), IDENTITY_QUAT)
        ss.setStartState(start)
        ss.setGoal(goal_region)
        ss.setPlanner(self.make(si, problem.config))
        ptc = ob.PlannerTerminationCondition(
            lambda: budget.out_of_time() or budget.out_of_expansions(validator.calls))
        outcome = ss.solve(ptc).getStatus()
        found = ss.haveExactSolutionPath()
        if found:
            status = Status.SUCCESS
        elif outcome in (ob.PlannerStatus.TIMEOUT, ob.PlannerStatus.APPROXIMATE_SOLUTION):
            status = Status.TIMEOUT
        else:
            status = Status.ERROR
        pos, rot = [np.zeros(3)], [IDENTITY_QUAT.copy()]
        if ss.haveSolutionPath():  # exact, or the approximate branch nearest the goal
            pos, rot = _read_path(states, og.PathGeometric(ss.getSolutionPath()))

        def result_of(waypoints: tuple[list, list]) -> PathResult:
            return path_result(collider, status, *waypoints, self.name, budget, expansions=validator.calls,
                               tried=[self.name])

        if not (found and self.shortcut):
            return result_of((pos, rot))
        # any two waypoints may be joined (range ratio 1), as motion-planners' smoothing; a
        # shortcut grazes more than the path it cuts, so where the strict check rejects the
        # shortened path the path as planned is the candidate
        path = og.PathGeometric(ss.getSolutionPath())
        og.PathSimplifier(si, goal_region).reduceVertices(path, problem.config.shortcut_steps, 0, 1.0)
        short = result_of(_read_path(states, path))
        if hold_to_check(problem, short, budget) or short.status != Status.REJECTED:
            return short
        result = result_of((pos, rot))
        result.rejected = short.rejected
        return result


def _read_path(states: _OmplStates, path) -> tuple[list, list]:
    """The waypoints of an OMPL ``PathGeometric``: positions and quaternions."""
    read = [states.read(path.getState(i)) for i in range(path.getStateCount())]
    return [p for p, _ in read], [q for _, q in read]


@functools.cache
def _ompl_callbacks() -> tuple[type, type]:
    """The OMPL subclasses (motion validator, goal), defined once OMPL is imported."""
    from ompl import base as ob

    class EdgeValidator(ob.MotionValidator):
        """OMPL motion validity: every state of a motion at the collision resolution, one launch."""

        def __init__(self, si, collider: Collider, states: _OmplStates):
            super().__init__(si)
            self.collider = collider
            self.states = states
            self.calls = 0

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            self.calls += 1
            (p0, q0), (p1, q1) = self.states.read(s1), self.states.read(s2)
            return self.collider.edge_valid(p0, q0, p1, q1)

    class DisassembledGoal(ob.GoalSampleableRegion):
        """The goal region of the paper's RRT: every disassembled state satisfies it; its one
        sample is the random disassembled goal state."""

        def __init__(self, si, problem: RemovalProblem, states: _OmplStates, goal: tuple[np.ndarray, np.ndarray]):
            super().__init__(si)
            self.si = si
            self.problem = problem
            self.states = states
            self.goal = goal
            self.goal_state = si.allocState()
            states.write(self.goal_state, *goal)

        def distanceGoal(self, state) -> float:  # noqa: N802 (OMPL's name)
            pos, rot = self.states.read(state)
            if self.problem.separated(self.problem.pose(pos, rot)):
                return 0.0  # below OMPL's threshold (machine epsilon): satisfied
            return float(self.si.distance(state, self.goal_state))

        def sampleGoal(self, state) -> None:  # noqa: N802 (OMPL's name)
            self.states.write(state, *self.goal)

        def maxSampleCount(self) -> int:  # noqa: N802 (OMPL's name)
            return 1

    return EdgeValidator, DisassembledGoal


class PlannerRrt(PlannerOmpl):
    """OMPL's RRT towards a random disassembled state, ending in any disassembled state."""

    name = "rrt"

    def make(self, si, config):
        from ompl import geometric as og

        planner = og.RRT(si)
        planner.setRange(config.extend_range)
        planner.setGoalBias(config.goal_bias)
        return planner


class PlannerRrtConnect(PlannerOmpl):
    """OMPL's RRTConnect between the assembled state and a random disassembled state."""

    name = "rrt-connect"

    def make(self, si, config):
        from ompl import geometric as og

        planner = og.RRTConnect(si)
        planner.setRange(config.extend_range)
        return planner


class PlannerBiRrt(PlannerRrtConnect):
    """The official code's BiRRT: RRT-Connect, then shortcuts between random waypoints (OMPL's
    PathSimplifier.reduceVertices)."""

    name = "birrt"
    shortcut = True


OMPL_PLANNERS = {p.name: p for p in (PlannerRrt, PlannerRrtConnect, PlannerBiRrt)}
"""The OMPL baselines by name (``asmwarp.planners.PLANNERS`` holds every planner)."""
