"""Real assemblies from ../shared/data (the paper's own two-part data in metres, and a furniture
kit): prepared, planned and re-checked. Skipped when the data is not beside the checkout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from asmwarp import check_plan, load_assembly, plan_part_removal, prepare, removal_plan
from asmwarp.config import CheckConfig, PlanConfig
from asmwarp.simulation import Scene

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f"no shared data at {DATA}")


# 01129: Warp's pseudo-normal signs once read the plug's points 0.25 unit outside the socket
# as inside it, and the plan went through the wall; the winding-number sign keeps it out
@pytest.mark.parametrize("case", ["automate/00004", "automate/00081", "automate/01129"])
def test_plug_comes_out_of_its_socket(case, device):
    folder = DATA / case
    truth = json.loads((folder / "truth.json").read_text())
    asm = load_assembly(folder, allow_open=True)
    part = truth["removable_first"][0]
    scene = Scene.build(asm, device=device)
    result = plan_part_removal(asm, part, rng=np.random.default_rng(0), device=device, scene=scene,
                               max_time=120.0)
    assert result.success, result.blocking
    # the plan is in the input's own units (metres): the published lift frees the plug
    lift = result.frames[-1][part][2, 3]
    assert lift >= 0.5 * truth["lift_z_m"]
    plan = removal_plan(asm, [result], planner="bfs", config=PlanConfig(), seed=0, device=device,
                        time_s=result.time_s, scene=scene)
    report = check_plan(plan, asm, CheckConfig())
    assert report.valid, report.format()


def test_prepare_a_furniture_kit(tmp_path):
    report = prepare(DATA / "furniture" / "toy_table", tmp_path / "out")
    kept = load_assembly(tmp_path / "out")
    assert sorted(kept.part_ids) == sorted(report.kept_ids)
    assert np.max(kept.bounds()[1] - kept.bounds()[0]) == pytest.approx(10.0, abs=1e-6)


def test_a_screw_threads_out_of_its_hole(device):
    """rotational/screw/01738: a screw in a tapped block, 0.0116 unit of clearance in its thread.
    With the paper's 0.05 cells the grids put the flanks 0.0015 apart and a torque turns it
    0.01 rad; refined where they read contact points too close (``SdfConfig.max_error``), it
    turns, advances along its thread, and once out of the thread (where it spins in place: a
    cycle, enqueued since no node is like it) a push frees it. The independent check accepts
    the path."""
    folder = DATA / "rotational" / "screw" / "01738"
    asm = load_assembly(folder, allow_open=True)
    scene = Scene.build(asm, device=device)
    assert [b.sdf_fit.refine for b in scene.bodies] == [2, 1]  # 0.0125 and 0.025 cells: as fine as the limits allow
    config = PlanConfig()
    result = plan_part_removal(asm, "0", rotation=True, rng=np.random.default_rng(0), device=device, scene=scene,
                               max_time=120.0, config=config)
    assert result.success, result.blocking
    axis_travel = result.frames[-1]["0"][1, 3]  # the screw's axis is y
    assert axis_travel > 1.0  # threaded out of the 1.6-long hole, not slid sideways
    plan = removal_plan(asm, [result], planner="bfs", config=config, seed=0, device=device,
                        time_s=result.time_s, scene=scene)
    report = check_plan(plan, asm, CheckConfig())
    assert report.valid, report.format()
