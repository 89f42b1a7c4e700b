"""Every path planner by name, and the one way to run any of them under the strict gate.

The physics-guided planners (BFS, Algorithm 1, and BK-RRT) are in ``asmwarp.search``, the
geometric baselines of the paper's App. C in ``asmwarp.geometric``; this module only names them,
so neither of the two imports the other.
"""

from __future__ import annotations

import numpy as np

from asmwarp.geometric import GEOMETRIC_PLANNERS
from asmwarp.search import Budget, PathResult, PlannerBfs, PlannerBkRrt, PlanStatus, RemovalProblem

PLANNERS = {PlannerBfs.name: PlannerBfs, PlannerBkRrt.name: PlannerBkRrt, **GEOMETRIC_PLANNERS}
"""Path planner name -> class (``run(problem, rng, budget, max_depth=...) -> PathResult``)."""


def run_planner(name: str, problem: RemovalProblem, rng: np.random.Generator, budget: Budget,
                max_depth: int | None = None) -> PathResult:
    """Run the planner ``name`` of ``PLANNERS`` on one problem, and hold a successful path that
    the planner did not re-check itself to ``problem.accept``: a rejected one ends ``REJECTED``,
    one whose check did not finish within the budget ``TIMEOUT``."""
    result = PLANNERS[name]().run(problem, rng, budget, max_depth=max_depth)
    if result.status == PlanStatus.SUCCESS and problem.accept is not None and not result.verified:
        valid, _ = problem.accept(result.segments, budget.deadline())
        result.verified = valid is not None
        if valid is None:
            result.status = PlanStatus.TIMEOUT
        elif not valid:
            result.status = PlanStatus.REJECTED
            result.rejected += 1
    return result
