"""The checker's per-point walk (asmwarp.check_walk) against closed-form geometry: a bar turning
about its end into a block, both boxes, whose signed distance is analytic, and whose motion between
frames is the checker's straight line and slerp, written out here."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import assembly_from_meshes
from asmwarp.check import check_plan, plan_units
from asmwarp.check_geometry import PartGeometry
from asmwarp.config import CheckConfig, SimConfig


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _box_depth(points: np.ndarray, lo, hi) -> np.ndarray:
    """(N,) exact signed depth of points in the box [lo, hi], positive inside."""
    q = np.maximum(np.asarray(lo) - points, points - np.asarray(hi))
    return -(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


def _rz(theta: float) -> np.ndarray:
    return Rotation.from_euler("z", theta).as_matrix()


WIDTH = 0.4
"""The bar's width; it lies along +x from the turning axis (z through the origin)."""
TURN = np.pi / 2
"""The bar turns a quarter turn about z; its leading face ends on x = -WIDTH / 2."""
FRAMES = 10


def _turning_bar(depth: float):
    """A bar (x in [0, 8]) and a block beside the axis that the bar's leading face, a quarter
    turn on, enters by ``depth`` between y = 1 and 1.5, near the axis, where the bar's points
    move a sixth as fast as its tip. Returns the assembly, the plan and the boxes."""
    bar = ([0.0, -WIDTH / 2, -0.5], [8.0, WIDTH / 2, 0.5])
    block = ([-WIDTH / 2 - 1.0, 1.0, -1.0], [-WIDTH / 2 + depth, 1.5, 1.0])
    asm = assembly_from_meshes("turning-bar", {"block": _box(*block), "bar": _box(*bar)})
    frames = []
    for j in range(FRAMES):
        T = np.eye(4)
        T[:3, :3] = _rz(TURN * j / (FRAMES - 1))
        frames.append({"bar": T.tolist()})
    step = {"parts": ["bar"], "status": "failure", "frames": frames}
    plan = {"schema": "asmwarp.plan/1", "status": "failure", "parts": ["block", "bar"], "disassembly": [step]}
    return asm, plan, bar, block


def _reference_excess(asm, bar, block, samples: int) -> np.ndarray:
    """(FRAMES - 1, samples) the deepest excess of any checker sample point over its limit (clear
    at rest: the allowance), at ``samples`` parameters of each interval, the motion written out:
    the bar's centre of mass on the chord, its rotation by slerp."""
    units = plan_units(asm)
    allowance = (SimConfig().collision_margin + CheckConfig().tolerance) * units
    edge = CheckConfig().sample_edge * units
    bar_pts = PartGeometry(asm.parts[asm.index("bar")].mesh, edge).points
    block_pts = PartGeometry(asm.parts[asm.index("block")].mesh, edge).points
    pivot = np.array([4.0, 0.0, 0.0])
    out = np.empty((FRAMES - 1, samples))
    for j in range(FRAMES - 1):
        a0, a1 = TURN * j / (FRAMES - 1), TURN * (j + 1) / (FRAMES - 1)
        c0, c1 = _rz(a0) @ pivot, _rz(a1) @ pivot
        for i, s in enumerate(np.linspace(0.0, 1.0, samples, endpoint=False)):
            R, c = _rz(a0 + s * (a1 - a0)), c0 + s * (c1 - c0)
            into_block = _box_depth((bar_pts - pivot) @ R.T + c, *block)
            into_bar = _box_depth((block_pts - c) @ R + pivot, *bar)
            out[j, i] = max(into_block.max(), into_bar.max()) - allowance
    return out


@pytest.mark.parametrize("case", ["past", "short"])
def test_walk_catches_a_slow_point_near_the_axis(case):
    """A turning bar whose points near the axis enter a block: past the limit by two motion
    steps, the check finds a violation where the reference has one, no later than where the
    reference's excess first passes the tolerance; short of it by one, the path is valid."""
    units = 9.2 / SimConfig().box_size  # the assembly's longest edge: x from -1.2 to 8
    allowance = (SimConfig().collision_margin + CheckConfig().tolerance) * units
    step = CheckConfig().motion_step * units
    depth = allowance + (2.0 * step if case == "past" else -step)
    asm, plan, bar, block = _turning_bar(depth)
    assert plan_units(asm) == pytest.approx(units)
    ref = _reference_excess(asm, bar, block, samples=400)
    report = check_plan(plan, asm)
    (sc,) = report.steps
    if case == "short":
        assert ref.max() < 0.0
        assert report.valid, report.format()
        return
    assert not report.valid
    fv = sc.first_violation
    where = (fv["frame"], fv["s"])
    j, i = np.argwhere(ref > 0.5 * step)[0]
    assert where <= (j, i / 400 + 1.0 / 400)
    # a real violation: the reference has an excess over the limit within a sample of it
    near = ref[fv["frame"], max(int(fv["s"] * 400) - 1, 0): int(fv["s"] * 400) + 2]
    assert near.max() > -1e-3 * step
    assert fv["excess"] > 0.0 and fv["other"] == "block" and fv["moving"] == "bar"
