"""Several assemblies in one launch: worlds of different scenes share one ``BatchSim`` (their
models merged, ``device_model.merge_models``), each visiting only its own scene's parts. Every
world then steps bit for bit as it does alone (a world's arithmetic is its own, on the CPU and
in a GPU block), and searches of several assemblies planned together (``PlannerBfs.run_many``)
find the same paths as each planned by itself, also when they join a batch already stepping and
wait for verdicts checked elsewhere (``BfsBatch``, the batched executor of ``asmwarp bench``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from asmwarp import fixtures
from asmwarp.actions import action_set
from asmwarp.bfs import PlannerBfs
from asmwarp.config import PlanConfig, SimConfig
from asmwarp.disassembly import StrictGate
from asmwarp.search import Budget
from asmwarp.simulation import BatchSim, Scene, WorldSpec, default_worlds
from asmwarp.status import Status

NAMES = ("peg_in_hole", "l_channel", "washer_on_shaft")
"""Two-part built-ins of different part sizes and contact: a blind hole, an L-shaped channel, a
tilted shaft."""
PUSH = (("+z", (0.0, 0.0, 100.0)), ("+x", (100.0, 0.0, 0.0)), ("-y", (0.0, -100.0, 0.0)))
"""Pushes of the step comparison, as (label, acceleration [unit/s^2])."""


@pytest.fixture(scope="module")
def scenes(device):
    return [Scene.build(getattr(fixtures, name)(), device=device) for name in NAMES]


def _worlds(scenes, indexed: bool) -> list[WorldSpec]:
    """Every scene's part pushed each way of PUSH, from a small offset (so that contact acts),
    the scene index set when ``indexed``."""
    out = []
    for i, scene in enumerate(scenes):
        moving = (scene.assembly.index(scene.assembly.meta["removal"]["part"]),)
        for _, force in PUSH:
            out.append(WorldSpec(moving=moving, pos=(0.01, -0.02, 0.0), force=force, scene=i if indexed else 0))
    return out


def test_worlds_of_several_scenes_step_as_alone(scenes):
    together = BatchSim(scenes, 16, rotation=True)
    together.load(_worlds(scenes, indexed=True))
    steps = [together.step() for _ in range(3)]
    for i, scene in enumerate(scenes):
        alone = BatchSim(scene, len(PUSH), rotation=True)
        alone.load(_worlds([scene], indexed=False))
        rows = slice(i * len(PUSH), (i + 1) * len(PUSH))
        for t, mine in enumerate(alone.step() for _ in range(3)):
            both = steps[t]
            for name in ("pos", "rot", "traj_pos", "traj_rot", "traj_excess", "contact_count"):
                assert np.array_equal(getattr(both, name)[rows], getattr(mine, name)), (NAMES[i], t, name)
            for name in ("part_pen", "part_excess"):  # its own parts' columns, zero beyond them
                got = getattr(both, name)[rows]
                assert np.array_equal(got[:, :scene.nparts], getattr(mine, name)), (NAMES[i], t, name)
                assert not got[:, scene.nparts:].any()
            assert mine.contact_count.any() or t > 0  # the pushes touch: the comparison is of contact


def test_scenes_of_other_settings_are_refused(scenes):
    other = replace(scenes[0], sim=SimConfig(dt=2e-3))
    with pytest.raises(ValueError, match="share their SimConfig and device"):
        BatchSim([scenes[1], other], 4, rotation=False)


def test_searches_of_several_assemblies_find_the_paths_they_find_alone(scenes):
    config = PlanConfig().search

    def problems():
        out = []
        for scene in scenes:
            part = scene.assembly.index(scene.assembly.meta["removal"]["part"])
            out.append(StrictGate(scene).problem((part,), (), config, rotation=False))
        return out

    alone = [PlannerBfs().run(p, np.random.default_rng(0), Budget(seconds=300.0)) for p in problems()]
    # each search holds as many worlds as it does alone (on the CPU, one per action)
    slots = default_worlds(scenes[0].device, len(action_set(config, rotation=False)))
    together = PlannerBfs().run_many(problems(), Budget(seconds=300.0), slots=slots)
    for name, a, t in zip(NAMES, alone, together, strict=True):
        assert a.status == t.status == Status.SUCCESS and t.verified, name
        assert (t.nodes_expanded, t.sim_steps, t.depth_reached) == (a.nodes_expanded, a.sim_steps, a.depth_reached)
        assert [s.action.label for s in t.segments] == [s.action.label for s in a.segments], name
        for sa, st in zip(a.segments, t.segments, strict=True):
            assert all(np.array_equal(x, y) for x, y in zip(sa.pos + sa.rot, st.pos + st.rot, strict=True)), name


def test_removals_planned_together_are_the_removals_planned_alone(scenes):
    """``plan_removals``: the steps of several assemblies planned in one batch are the steps each
    gets from ``plan_part_removal`` alone, frame for frame, and each passes the checker."""
    from asmwarp.check import check_plan
    from asmwarp.disassembly import plan_part_removal, plan_removals, removal_plan

    jobs = [(scene, scene.assembly.meta["removal"]["part"]) for scene in scenes]
    together = plan_removals(jobs)
    for (scene, part), step in zip(jobs, together, strict=True):
        alone = plan_part_removal(scene.assembly, part, rng=np.random.default_rng(0), device=scene.device, scene=scene)
        assert step.status == alone.status == Status.SUCCESS and step.actions == alone.actions
        assert len(step.frames) == len(alone.frames)
        assert all(np.array_equal(f[part], g[part]) for f, g in zip(step.frames, alone.frames, strict=True))
        plan = removal_plan(scene.assembly, [step], planner="bfs", config=PlanConfig(), seed=0, device=scene.device,
                            time_s=step.time_s, scene=scene)
        assert check_plan(plan, scene.assembly).valid


class _FirstRefused:
    """A strict check that refuses the first candidate path it is given and judges the rest
    with the independent checker: the same rule for a check run at once and one run elsewhere."""

    def __init__(self, scene):
        from asmwarp.check import StepVerifier

        self.verifier = StepVerifier(scene.assembly)
        self.calls = 0

    def __call__(self, step: dict, present: list[str], left: float | None):
        from asmwarp.disassembly import check_verdict

        self.calls += 1
        if self.calls == 1:
            return False, 0  # its first frame: the first push's segment broke it
        return check_verdict(self.verifier, step, present)


def _at_once(gate, problem, rule):
    """``rule`` as the check a gate runs at once (``RemovalProblem.accept``)."""
    from asmwarp.disassembly import violated_segment

    def accept(segments, deadline=None):
        step, present = gate.candidate(problem, segments)
        valid, frame = rule(step.to_dict(), present, None)
        return valid, violated_segment(step, frame)

    return accept


def test_searches_that_join_late_and_wait_for_verdicts_find_the_paths_they_find_alone(scenes):
    """``BfsBatch``: searches that join a running batch, and whose candidates are checked in
    another thread (``StrictGate(elsewhere=...)``: BFS holds the search's pushes until the
    verdict is back and steps the others meanwhile), end exactly as each search alone with the
    check run at once; each refuses its first candidate, so the held pushes are taken up again."""
    from concurrent.futures import ThreadPoolExecutor

    from asmwarp.bfs import BfsBatch

    config = PlanConfig().search
    slots = default_worlds(scenes[0].device, len(action_set(config, rotation=False)))
    alone = []
    for scene in scenes:
        rule = _FirstRefused(scene)
        gate = StrictGate(scene)
        part = scene.assembly.index(scene.assembly.meta["removal"]["part"])
        problem = gate.problem((part,), (), config, rotation=False)
        problem.accept = _at_once(gate, problem, rule)
        alone.append(PlannerBfs().run(problem, np.random.default_rng(0), Budget(seconds=300.0)))
    with ThreadPoolExecutor(2) as pool:
        batch = BfsBatch(slots * len(scenes), rotation=False, slots=slots)
        searches = []
        for i, scene in enumerate(scenes):
            rule = _FirstRefused(scene)
            gate = StrictGate(scene, elsewhere=lambda step, present, left, rule=rule: pool.submit(rule, step, present, left))
            part = scene.assembly.index(scene.assembly.meta["removal"]["part"])
            searches.append(batch.add(gate.problem((part,), (), config, rotation=False), Budget(seconds=300.0)))
            for _ in range(2 * i):  # the later ones join a batch that is already stepping
                batch.step()
        while batch.live:
            batch.step()
    for name, a, s in zip(NAMES, alone, searches, strict=True):
        t = s.result
        assert t.status == a.status and t.rejected == a.rejected == 1, name
        assert (t.nodes_expanded, t.sim_steps, t.depth_reached) == (a.nodes_expanded, a.sim_steps, a.depth_reached)
        assert [g.action.label for g in t.segments] == [g.action.label for g in a.segments], name
        for sa, st in zip(a.segments, t.segments, strict=True):
            assert all(np.array_equal(x, y) for x, y in zip(sa.pos + sa.rot, st.pos + st.rot, strict=True)), name
    assert sum(a.status == Status.SUCCESS for a in alone) >= 2  # paths found after the refusal
