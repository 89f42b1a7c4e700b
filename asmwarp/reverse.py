"""Assembly by disassembly (paper §4.4, Algorithm 3).

Each removal path is reversed, and each part (or group) is first carried from its start pose to
the disassembled state where its reversed path begins, along a collision-free path planned by
OMPL's RRT-Connect against the parts already placed. Parts are placed in the reverse of the
removal order, on top of the base.

Start poses: by default (``default_start_poses``) every removed part rests on the base's floor
level in its assembled orientation, on rings around the assembled bounding box, each a gap
(``ConnectConfig.layout_gap`` of a part's size) clear of the assembly and of every other start
pose.

Where a removal ends touching a placed part (a cover lying on its block, free at once once the
screws are out: CAD faces are coincident), the exact collision test rejects that pose as the
connection's goal, and where it ends close to one a connection glides in at a small clearance;
the connection then ends a short straight move away (``asmwarp.obstacles.approach_pose``), and an ``approach``
frame joins it to the removal's end. Every motion between two frames that this module plans is
certified against the placed parts (``asmwarp.obstacles.certify_motion``), as the checker moves a part between
frames: its centre of mass on a straight line, its rotation by slerp.

A step whose connection is not found (a start pose inside a placed part, no free pose near the
removal's end, or no path within ``ConnectConfig.time``) has status ``Status.UNPLANNED`` and a
``reason``: its frames are the reversed removal alone, from the disassembled pose to the
assembled one, still a checkable motion, and the later steps are planned with its parts in
place. The disassembly stays solved (plan status ``disassembled``, ``asmwarp.sequence``).

All poses are 4x4 transforms in the input's units and frame, mapping a part's assembled-state
coordinates to where it is (the plan file's convention).

Determinism: OMPL seeds one random generator per process, once; a fresh process (the CLI)
given the same seed gives the same connection paths, later plans in the same process may not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly, InputError
from asmwarp.obstacles import Obstacles, approach_grazes, approach_pose, certify_motion, pose_of
from asmwarp.plan import Step
from asmwarp.status import Status

_ompl_seeded = False
"""OMPL takes a seed once per process, before its first random number."""



@dataclass(frozen=True, kw_only=True)
class ConnectConfig:
    """RRT-Connect between a start pose and a disassembled state (paper Alg. 3)."""

    time: float = 10.0
    """Planning budget per part [s]."""
    layout_gap: float = 0.25
    """Gap between two default start poses, as a fraction of the larger part's size, and between
    a start pose and the assembly's bounding box, as a fraction of the largest part's size [-]."""
    resolution: float = 0.01
    """OMPL's state validity checking resolution, a fraction of the space's extent [-] (OMPL's
    default); finer where ``frame_step`` needs it."""
    frame_step: float = 0.05
    """Most travel of any vertex between two saved frames of a connection path, a fraction of the
    assembly's size [-]; every frame is a state the collision test passed."""
    margin: float = 0.5
    """The sampling box is the assembly's and the start poses' box grown by this fraction of the
    largest part's size on each side [-]."""
    graze: float = 0.0004
    """Deepest contact a connection path may make between two of the poses that certify it, a
    fraction of the assembly's size [-]: the smallest advance of the certification walk. Below
    the checker's allowance, (collision_margin + tolerance) x units, about 0.00125 of the
    assembly's size with the default configs."""


def default_start_poses(assembly: Assembly, parts: list[str], config: ConnectConfig = ConnectConfig()) -> dict:
    """Start poses of ``parts``, each resting on the base's floor level in its assembled
    orientation, on rings around the assembly's bounding box.

    The floor is the lowest point of the parts not in ``parts`` (the base; the assembly's lowest
    point if every part moves). Parts are laid out in ``parts`` order, each at the free spot
    nearest the assembly: spots are tried ring by ring outwards, each ring a rectangle around the
    assembly's footprint, walked from its +x side. A spot is free when the part's bounding box
    keeps a gap, in x or y, from the assembly's bounding box (``layout_gap`` of the largest
    part's size) and from the box of every start pose laid out before it (``layout_gap`` of the
    larger part's size); as every mesh lies in its box, no start pose then touches a part of the
    assembly or another start pose.
    """
    parts = list(dict.fromkeys(parts))
    if not parts:
        return {}
    lo, hi = assembly.bounds()
    meshes = {p: assembly.parts[assembly.index(p)].mesh for p in parts}
    fixed = [p.mesh for p in assembly.parts if p.id not in meshes]
    floor = min(float(m.bounds[0][2]) for m in fixed) if fixed else float(lo[2])
    extents = {p: np.asarray(m.extents, float) for p, m in meshes.items()}
    tiny = 1e-3 * max(float(np.max(hi - lo)), 1e-12)
    gaps = {p: max(config.layout_gap * float(np.max(e)), tiny) for p, e in extents.items()}
    taken_lo, taken_hi = [np.asarray(lo[:2], float)], [np.asarray(hi[:2], float)]
    """xy boxes of the assembly and of the start poses laid out so far."""
    taken_gap = [max(gaps.values())]
    """The gap each of them keeps: the largest part's for the assembly, a part's own for its start."""

    poses = {}
    for pid in parts:
        half = extents[pid][:2] / 2.0
        gap = np.maximum(np.array(taken_gap), gaps[pid])[:, None]  # of the pair: the larger part's
        t_lo, t_hi = np.array(taken_lo) - gap, np.array(taken_hi) + gap
        step = max(gaps[pid], float(np.min(half)))  # spacing of the spots along a ring and between rings
        centre = None
        ring = 0
        while centre is None:
            # centres whose box keeps the gap + ring x step from the assembly's box
            reach = float(gap[0, 0]) * (1.0 + 1e-9) + ring * step
            spots = np.array(_ring_spots(taken_lo[0] - half - reach, taken_hi[0] + half + reach, step))
            b_lo, b_hi = (spots - half)[:, None, :], (spots + half)[:, None, :]
            # a spot's box is clear of a taken one when it is beyond it, by the gap, in x or y
            clear = np.all(np.any((b_lo >= t_hi[None]) | (b_hi <= t_lo[None]), axis=2), axis=1)
            if clear.any():
                centre = spots[int(np.argmax(clear))]
            ring += 1
        taken_lo.append(centre - half)
        taken_hi.append(centre + half)
        taken_gap.append(gaps[pid])
        target_min = np.array([centre[0] - half[0], centre[1] - half[1], floor])
        pose = np.eye(4)
        pose[:3, 3] = target_min - meshes[pid].bounds[0]
        poses[pid] = pose
    return poses


def _ring_spots(lo: np.ndarray, hi: np.ndarray, step: float) -> list[np.ndarray]:
    """Points on the rectangle [lo, hi] (x, y), at most ``step`` apart, counter-clockwise from
    the middle of its +x side."""
    mid = np.array([hi[0], (lo[1] + hi[1]) / 2.0])
    path = [mid, np.array([hi[0], hi[1]]), np.array([lo[0], hi[1]]), np.array([lo[0], lo[1]]),
            np.array([hi[0], lo[1]]), mid]
    spots = []
    for a, b in zip(path[:-1], path[1:]):
        n = max(int(np.ceil(float(np.linalg.norm(b - a)) / step)), 1)
        spots += [a + (b - a) * (k / n) for k in range(n)]
    return spots


def read_start_poses(path) -> dict:
    """A JSON file of part id -> 4x4 (row-major) start pose. Raises InputError."""
    import json
    from pathlib import Path

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not a readable JSON file of start poses ({exc})") from exc
    poses = {}
    for pid, m in data.items():
        arr = np.asarray(m, dtype=float)
        if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
            raise InputError(path, f"start pose of {pid!r} must be a finite 4x4 matrix")
        poses[str(pid)] = arr
    return poses


def _set_state(state, pose: np.ndarray) -> None:
    q = Rotation.from_matrix(pose[:3, :3]).as_quat()
    state.setXYZ(*[float(v) for v in pose[:3, 3]])
    r = state.rotation()
    r.x, r.y, r.z, r.w = (float(v) for v in q)


def seed_ompl_once(seed: int) -> None:
    """Seed OMPL's generator, the first time only: OMPL fixes its seed at its first random number,
    and a second ``setSeed`` in one process only logs an error. Shared by every OMPL user here."""
    from ompl import util as ou

    global _ompl_seeded
    ou.setLogLevel(ou.LOG_ERROR)
    if not _ompl_seeded:
        ou.RNG.setSeed(int(seed))
        _ompl_seeded = True


def connect(geometry, radius: float, start: np.ndarray, goal: np.ndarray, world: Obstacles, bounds: np.ndarray, *,
            config: ConnectConfig, seed: int | None, frame_step: float, graze: float | None = None,
            report: dict | None = None) -> list[np.ndarray] | None:
    """A collision-free path of poses from ``start`` to ``goal`` (4x4 each) for the body of
    ``geometry`` (``Obstacles.geometry``; its origin is the point that moves on a straight line
    between two poses, as the checker's pivot, the centre of mass; no point of it is farther than
    ``radius`` from there) among the parts placed in ``world``, by OMPL's RRT-Connect in SE(3);
    None when none was found in ``config.time``.

    OMPL checks a path at discrete states only, and between two of them the body can graze a
    placed part. So each segment of the simplified path is certified (``certify_motion``: no
    point of the body goes deeper than ``graze`` [input units; default ``config.graze`` of the
    bounds' largest edge] into a placed part anywhere along it), and a path that fails is planned
    again while time is left. Every returned pose is one the exact collision test passed, every
    waypoint of the path among them, and no point of the body moves more than ``frame_step``
    between two of them. ``report``, if given, receives ``attempts`` (paths planned) and
    ``grazed`` (how many of them failed the certification)."""
    import time as _time

    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if seed is not None:
        seed_ompl_once(int(seed) + 1)  # OMPL rejects seed 0
    ou.setLogLevel(ou.LOG_ERROR)
    report = {} if report is None else report
    report.update(attempts=0, grazed=0)
    graze = config.graze * float(np.max(bounds[1] - bounds[0])) if graze is None else graze
    body = world.body(geometry)
    if not (world.free(body, start) and world.free(body, goal)):
        return None
    space = ob.SE3StateSpace()
    b = ob.RealVectorBounds(3)
    for i in range(3):
        b.setLow(i, float(bounds[0][i]))
        b.setHigh(i, float(bounds[1][i]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: world.free_state(body, radius, s))
    # a checked motion step moves the body by at most fraction x (translation extent + pi x radius)
    # (OMPL's SO(3) distance is half the rotation angle, its extent pi / 2), so a fraction this
    # small puts a checked state at least every frame_step
    reach = float(np.linalg.norm(bounds[1] - bounds[0])) + np.pi * radius
    ss.getSpaceInformation().setStateValidityCheckingResolution(min(config.resolution, frame_step / reach))
    s0, s1 = space.allocState(), space.allocState()
    _set_state(s0, start)
    _set_state(s1, goal)
    ss.setStartAndGoalStates(s0, s1)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    deadline = _time.perf_counter() + config.time
    while True:
        left = deadline - _time.perf_counter()
        if left <= 0.0:
            return None
        if report["attempts"]:
            ss.clear()
        report["attempts"] += 1
        if not ss.solve(left) or not ss.haveExactSolutionPath():
            return None
        ss.simplifySolution()
        path = ss.getSolutionPath()
        waypoints = [pose_of(path.getState(i)) for i in range(path.getStateCount())]
        waypoints[0], waypoints[-1] = start, goal
        poses, keep = [waypoints[0]], [0]
        for a, c in zip(waypoints[:-1], waypoints[1:]):
            seg = certify_motion(world, body, radius, a, c, step=frame_step, graze=graze)
            if seg is None:
                break
            poses += seg[1:]
            keep.append(len(poses) - 1)
        else:
            return _thin(poses, frame_step, radius, keep=keep)
        report["grazed"] += 1


def _thin(poses: list[np.ndarray], step: float, radius: float, keep=()) -> list[np.ndarray]:
    """A subsequence of ``poses`` (first and last kept, and those at the indices ``keep``) in
    which no point within ``radius`` of the body's origin moves more than ``step`` between
    neighbours, where the input allows it: another pose is kept only when skipping it would make
    the next gap longer than ``step``."""
    keep = set(keep)

    def moved(a: np.ndarray, b: np.ndarray) -> float:
        # translation plus radius x rotation angle: a bound on any body point's displacement
        cos = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.linalg.norm(b[:3, 3] - a[:3, 3]) + radius * np.arccos(cos))

    out = [poses[0]]
    for k, (pose, after) in enumerate(zip(poses[1:-1], poses[2:]), start=1):
        if k in keep or moved(out[-1], after) > step:
            out.append(pose)
    if len(poses) > 1:
        out.append(poses[-1])
    return out


def _approach_directions(actions: list[dict]) -> list[np.ndarray]:
    """Directions to try for ``free_approach``: on along the removal's last push (away from what
    it left), then up, then the other axes."""
    out = []
    for a in reversed(actions):
        axis = np.asarray(a.get("axis", [0.0, 0.0, 0.0]), float)
        if a.get("kind") == "force" and np.linalg.norm(axis) > 0:
            out.append(axis / np.linalg.norm(axis))
            break
    out += [np.array(v, float) for v in ((0, 0, 1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, -1))]
    unique = []
    for d in out:
        if not any(np.allclose(d, u) for u in unique):
            unique.append(d)
    return unique


def _axis_label(d: np.ndarray) -> str:
    k = int(np.argmax(np.abs(d)))
    if np.isclose(abs(d[k]), 1.0):
        return ("+" if d[k] > 0 else "-") + "xyz"[k]
    return "(" + ", ".join(f"{v:.3g}" for v in d) + ")"


def _connection_bounds(assembly: Assembly, disassembly: list[dict], removed: list[str], start_poses: dict,
                       config: ConnectConfig) -> np.ndarray:
    """(2, 3) bounds of the moving body's centre [input units]: the assembly, every start pose and
    every removal's end, grown by ``ConnectConfig.margin`` of the largest removed part. OMPL
    bounds the state's translation, so each body is planned centred on its centre of mass, whose
    world position that translation then is."""
    corners = list(assembly.bounds())
    for pid in removed:
        m = assembly.parts[assembly.index(pid)].mesh
        corners += list(trimesh.transform_points(trimesh.bounds.corners(m.bounds), start_poses[pid]))
    for step in disassembly:  # where each removal ends, the start of its reversed path
        for pid in step["parts"]:
            m = assembly.parts[assembly.index(pid)].mesh
            corners += list(trimesh.transform_points(trimesh.bounds.corners(m.bounds), np.asarray(step["frames"][-1][pid])))
    pad = config.margin * max(float(np.max(assembly.parts[assembly.index(p)].mesh.extents)) for p in removed)
    return np.array([np.min(corners, axis=0) - pad, np.max(corners, axis=0) + pad])


def _moving_body(assembly: Assembly, step: dict) -> tuple[dict[str, np.ndarray], trimesh.Trimesh, np.ndarray]:
    """The body a removal step's parts move as: (each member's pose relative to the first at the
    end of the removal, the identity for a rigid group and the pair's last configuration for an
    interlocking move, which the connection then carries as one body; the body's mesh centred on
    its centre of mass; the 4x4 translation to that centre). It is planned about its centre of
    mass, the point the checker moves on a straight line between two frames, so that the motion
    OMPL plans and certifies is the one the checker checks."""
    parts = step["parts"]
    final = {p: np.asarray(step["frames"][-1][p], float) for p in parts}
    rel = {p: np.linalg.inv(final[parts[0]]) @ final[p] if p != parts[0] else np.eye(4) for p in parts}
    meshes = [assembly.parts[assembly.index(p)].mesh.copy().apply_transform(rel[p]) for p in parts]
    body = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    centre = np.eye(4)
    centre[:3, 3] = (body if body.is_volume else body.convex_hull).center_mass
    centred = body.copy()
    centred.apply_translation(-centre[:3, 3])
    return rel, centred, centre


def _connect_step(world: Obstacles, geometry, probe, radius: float, start_pose: np.ndarray, goal: np.ndarray,
                  removal_actions: list[dict], bounds: np.ndarray, *, config: ConnectConfig, seed: int | None,
                  frame_step: float, graze: float) -> tuple[list[np.ndarray] | None, str, np.ndarray | None]:
    """The connection of one body from its (centred) start pose to where its removal ends
    (``goal``): (the path's poses, or None; why there is none; the direction of the final
    approach move, or None where the path ends at ``goal`` itself)."""
    hit = world.colliding(probe, start_pose)
    if hit:
        return None, f"its start pose collides with {', '.join(hit)}", None
    freed = approach_pose(world, probe, radius, goal, frame_step, _approach_directions(removal_actions))
    if freed is None:
        return None, (f"where its removal ends it touches {', '.join(world.colliding(probe, goal)) or 'a placed part'}, "
                      f"and no straight move of up to {frame_step:.3g} frees it"), None
    if approach_grazes(world, probe, radius, freed, goal, frame_step, graze):
        return None, (f"the straight move from a free pose to where its removal ends grazes "
                      f"{', '.join(world.colliding(probe, goal)) or 'a placed part'}"), None
    lifted, approach = freed
    tries: dict = {}
    path = connect(geometry, radius, start_pose, lifted, world, bounds, config=config, seed=seed,
                   frame_step=frame_step, graze=graze, report=tries)
    if path:
        return path, "", approach
    if tries["attempts"] and tries["grazed"] == tries["attempts"]:
        return None, (f"every path RRT-Connect found from its start pose in {config.time:g} s grazes a placed "
                      f"part (deeper than {graze:.3g} between the states it checked)"), approach
    return None, f"no collision-free path from its start pose within {config.time:g} s (RRT-Connect)", approach


def _assembly_actions(path: list[np.ndarray] | None, approach: np.ndarray | None, connection_frames: int,
                      removal_actions: list[dict]) -> list[dict]:
    """An assembly step's actions: the connection (``rrt-connect``, then the ``approach`` move
    where there is one) over its ``connection_frames`` frames, then the removal's actions
    reversed."""
    actions = []
    if path:
        rrt_end = len(path) - 1 - (approach is not None)
        actions.append({"kind": "path", "axis": [0.0, 0.0, 0.0], "magnitude": 0.0, "label": "rrt-connect",
                        "start_frame": 0, "end_frame": rrt_end})
        if approach is not None:
            actions.append({"kind": "path", "axis": [float(v) for v in -approach], "magnitude": 0.0,
                            "label": f"approach {_axis_label(-approach)}", "start_frame": rrt_end,
                            "end_frame": rrt_end + 1})
    start = connection_frames - 1
    for a in reversed(removal_actions):
        length = a["end_frame"] - a["start_frame"]
        actions.append({**a, "label": f"reverse {a.get('label', '')}".strip(), "start_frame": start,
                        "end_frame": start + length, "reversed": True})
        start += length
    return actions


def assembly_steps(assembly: Assembly, disassembly: list[dict], *, start_poses: dict | None = None,
                   config: ConnectConfig = ConnectConfig(), seed: int | None = None) -> list[dict]:
    """Plan-file assembly steps (parts in assembly order) from plan-file disassembly steps.

    Args:
        assembly: the assembly.
        disassembly: the plan's ``disassembly`` list (successful removals, in removal order).
        start_poses: part id -> 4x4 start pose; default ``default_start_poses``.
        config: RRT-Connect parameters.
        seed: seeds OMPL once per process.

    Returns:
        One step per removal, reversed. A planned step (status ``Status.SUCCESS``) has ``frames`` from
        the start pose along the connection path (action ``rrt-connect``; then, where the removal
        ends touching a placed part, one ``approach`` frame) and the reversed removal to the
        identity (the assembled pose). A ``Status.UNPLANNED`` step has the reversed removal alone, and
        a ``reason``. Either way its parts are in place for the later steps.
    """
    removed = [pid for step in disassembly for pid in step["parts"]]
    start_poses = dict(start_poses or default_start_poses(assembly, removed, config))
    missing = [p for p in removed if p not in start_poses]
    if missing:
        raise InputError("start poses", f"no start pose for part(s) {', '.join(missing)}")
    lo, hi = assembly.bounds()
    size = float(np.max(hi - lo))
    frame_step = config.frame_step * size
    graze = config.graze * size
    bounds = _connection_bounds(assembly, disassembly, removed, start_poses, config)
    world = Obstacles()
    for p in assembly.part_ids:
        if p not in removed:
            world.place(assembly.parts[assembly.index(p)].mesh, np.eye(4), name=p)
    steps = []
    for k in range(len(disassembly) - 1, -1, -1):
        step = disassembly[k]
        parts = step["parts"]
        rel, centred, centre = _moving_body(assembly, step)
        removal = [np.asarray(f[parts[0]]) for f in step["frames"]]
        # a group keeps its members' relative poses: it starts where its first member's start puts it
        geometry = world.geometry(centred)
        radius = float(np.max(np.linalg.norm(centred.vertices, axis=1)))
        probe = world.body(geometry)
        start_pose, goal = start_poses[parts[0]] @ centre, removal[-1] @ centre
        path, reason, approach = _connect_step(world, geometry, probe, radius, start_pose, goal, step["actions"],
                                               bounds, config=config, seed=seed, frame_step=frame_step, graze=graze)
        if path:
            uncentre = np.linalg.inv(centre)
            path = [pose @ uncentre for pose in path]
            if approach is not None:
                path.append(removal[-1])
        # without a connection the step still holds the reversed removal, from the disassembled pose
        connection = [{p: pose @ rel[p] for p in parts} for pose in (path or [removal[-1]])]
        frames = connection + [{p: np.asarray(f[p]) for p in parts} for f in step["frames"][::-1][1:]]
        actions = _assembly_actions(path, approach, len(connection), step["actions"])
        steps.append(Step(parts=parts, status=Status.SUCCESS if path else Status.UNPLANNED,
                          frames=[{p: f[p] for p in parts} for f in frames], actions=actions, depth=step["depth"],
                          nodes_expanded=0, sim_steps=0, max_penetration=step["max_penetration"],
                          penetration_threshold=step.get("penetration_threshold", {}),
                          reason=None if path else reason).to_dict())
        # the parts stay assembled for the later steps: a single part is its centred body moved back
        # by the centre, and a group's members (an interlocking pair's relative pose differs from
        # the assembled one) are placed one by one
        if len(parts) == 1:
            world.place(centred, centre, geometry, name=parts[0])
        else:
            for p in parts:
                world.place(assembly.parts[assembly.index(p)].mesh, np.eye(4), name=p)
    return steps
