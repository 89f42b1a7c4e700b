"""Several assemblies' searches in one launch per planning step against the same searches one at a
time, on one device, in one run.

``disassembly.plan_removals`` plans the removal of one part of each of N two-part assemblies with
every search's worlds in the same launches; ``plan_part_removal`` plans them one after another.
Both get the same scenes (built first, SDF caches warm), so what is timed is the searching and
the re-check of each candidate path. Before the times are reported, every plan of both ways is
checked (``asmwarp check``'s ``check_plan``) and the two ways' frames are compared; a plan that
fails the check fails the benchmark (exit 2).

    python benchmarks/bench_many.py --device cuda --count 24 --out F

The assemblies are built-in two-part families at several sizes and clearances (``ASSEMBLIES``).
Output lines: ``alone_s``, ``together_s``, ``speedup`` (alone / together), ``identical`` (steps
with the same frames both ways), ``valid``, ``count``, and ``launches_alone`` /
``launches_together`` (planning steps launched).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time

import numpy as np

from asmwarp import fixtures
from asmwarp.check import check_plan
from asmwarp.config import PlanConfig
from asmwarp.disassembly import plan_part_removal, plan_removals, removal_plan
from asmwarp.simulation import BatchSim, Scene, resolve_device

import report

ASSEMBLIES = (
    [("peg_in_hole", {"clearance": c, "peg_radius": r}) for c in (0.05, 0.1, 0.2) for r in (0.6, 1.0, 1.4)]
    + [("l_channel", {"clearance": c}) for c in (0.05, 0.1, 0.2)]
    + [("washer_on_shaft", {"tilt_deg": t}) for t in (0.0, 15.0, 30.0, 45.0)]
    + [("keyed_peg", {"clearance": c}) for c in (0.05, 0.1)]
    + [("nested_shells", {"clearance": c}) for c in (0.05, 0.1)]
    + [("dovetail", {"clearance": c}) for c in (0.05, 0.1)]
)
"""(built-in family, its parameters) of each assembly, cycled through up to ``--count``."""


class _Launches:
    """Counts ``BatchSim.advance`` calls (one launch each) while active."""

    def __enter__(self):
        self.count, self._advance = 0, BatchSim.advance

        def counted(sim):
            self.count += 1
            return self._advance(sim)

        BatchSim.advance = counted
        return self

    def __exit__(self, *exc):
        BatchSim.advance = self._advance


def _frames_equal(a, b, part: str) -> bool:
    return len(a.frames) == len(b.frames) and all(np.array_equal(f[part], g[part]) for f, g in zip(a.frames, b.frames))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when present)")
    ap.add_argument("--count", type=int, default=len(ASSEMBLIES), help="assemblies (cycling through ASSEMBLIES)")
    ap.add_argument("--out", default=None, help="JSON output file")
    args = ap.parse_args(argv)
    device = resolve_device(args.device)
    results = {}
    doc = {"meta": report.machine_meta(device), "metrics": results}
    report.emit(results, "warm_up_s", report.warm_up(device))
    specs = list(itertools.islice(itertools.cycle(ASSEMBLIES), args.count))
    t0 = time.perf_counter()
    scenes = [Scene.build(getattr(fixtures, name)(**params), device=device) for name, params in specs]
    report.emit(results, "scenes_s", time.perf_counter() - t0)
    jobs = [(scene, scene.assembly.meta["removal"]["part"]) for scene in scenes]
    plan_removals(jobs[:1])  # the searches' own first launches, outside the timings

    with _Launches() as launches:
        t0 = time.perf_counter()
        alone = [plan_part_removal(s.assembly, part, rng=np.random.default_rng(0), device=device, scene=s)
                 for s, part in jobs]
        alone_s = time.perf_counter() - t0
    launches_alone = launches.count
    with _Launches() as launches:
        t0 = time.perf_counter()
        together = plan_removals(jobs)
        together_s = time.perf_counter() - t0
    launches_together = launches.count

    valid = 0  # successful plans that pass the check
    for (scene, _), a, t in zip(jobs, alone, together):
        for step in (a, t):
            plan = removal_plan(scene.assembly, [step], planner="bfs", config=PlanConfig(), seed=0, device=device,
                                time_s=step.time_s, scene=scene)
            valid += int(step.success and check_plan(plan, scene.assembly).valid)
    report.emit(results, "count", len(jobs))
    report.emit(results, "succeeded_alone", sum(a.success for a in alone))
    report.emit(results, "succeeded_together", sum(t.success for t in together))
    report.emit(results, "valid", valid)
    report.emit(results, "identical", sum(_frames_equal(a, t, part) for (_, part), a, t in zip(jobs, alone, together)))
    report.emit(results, "launches_alone", launches_alone)
    report.emit(results, "launches_together", launches_together)
    report.emit(results, "alone_s", alone_s)
    report.emit(results, "together_s", together_s)
    report.emit(results, "speedup", alone_s / together_s)
    if args.out:
        report.write_doc(args.out, doc)
    claimed = sum(a.success for a in alone) + sum(t.success for t in together)
    if valid < claimed:
        print(f"VALIDATION FAILED: {claimed - valid} successful plan(s) failed the check", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
