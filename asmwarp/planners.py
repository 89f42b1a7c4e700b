"""Every path planner by name, and the one way to run any of them under the strict gate.

The physics-guided planners are in ``asmwarp.bfs`` (BFS, Algorithm 1) and ``asmwarp.bk_rrt``,
the geometric baselines of the paper's App. C in ``asmwarp.geometric``; this module only names
them, so none of them imports another.
"""

from __future__ import annotations

import numpy as np

from asmwarp.bfs import PlannerBfs
from asmwarp.bk_rrt import PlannerBkRrt
from asmwarp.geometric import GEOMETRIC_PLANNERS
from asmwarp.ompl_planners import OMPL_PLANNERS
from asmwarp.search import Budget, PathResult, RemovalProblem, hold_to_check
from asmwarp.status import Status

PLANNERS = {PlannerBfs.name: PlannerBfs, PlannerBkRrt.name: PlannerBkRrt, **OMPL_PLANNERS, **GEOMETRIC_PLANNERS}
"""Path planner name -> class (``run(problem, rng, budget, max_depth=...) -> PathResult``)."""


def run_planner(name: str, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
                max_depth: int | None = None) -> PathResult:
    """Run the planner ``name`` of ``PLANNERS`` on one problem, and hold a successful path that
    the planner did not re-check itself to ``problem.accept``. A rejected candidate is dropped and
    the planner runs again, drawing on the same ``rng``, for what is left of the budget (its time
    and expansions); the last run's result is returned, ``REJECTED`` when its path failed the
    check, ``TIMEOUT`` when the check did not finish within the budget. ``rejected`` and
    ``nodes_expanded`` count over every run."""
    rejected = expanded = 0
    left = budget
    while True:
        result = PLANNERS[name]().run(problem, rng, left, max_depth=max_depth)
        expanded += result.nodes_expanded
        hold_to_check(problem, result, budget)
        rejected += result.rejected
        result.rejected, result.nodes_expanded = rejected, expanded
        if result.status != Status.REJECTED or budget.out_of_time() or budget.out_of_expansions(expanded):
            result.time_s = budget.elapsed()
            return result
        left = Budget(seconds=budget.seconds, start=budget.start, report=budget.report,
                      expansions=None if budget.expansions is None else budget.expansions - expanded)
