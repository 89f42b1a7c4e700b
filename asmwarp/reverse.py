"""Assembly by disassembly (paper §4.4, Algorithm 3).

Each removal path is reversed, and each part (or group) is first carried from its start pose to
the disassembled state where its reversed path begins, along a collision-free path planned by
OMPL's RRT-Connect against the parts already placed. Parts are placed in the reverse of the
removal order, on top of the base.

All poses are 4x4 transforms in the input's units and frame, mapping a part's assembled-state
coordinates to where it is (the plan file's convention).

Determinism: OMPL seeds one random generator per process, once; a fresh process (the CLI)
given the same seed gives the same connection paths, later plans in the same process may not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly, InputError

_ompl_seeded = False
"""OMPL takes a seed once per process, before its first random number."""


@dataclass(frozen=True, kw_only=True)
class ConnectConfig:
    """RRT-Connect between a start pose and a disassembled state (paper Alg. 3)."""

    time: float = 10.0
    """Planning budget per part [s]."""
    layout_gap: float = 0.25
    """Gap between parts laid out on the default start grid, as a fraction of the largest part's
    size [-]."""
    resolution: float = 0.01
    """OMPL's state validity checking resolution, a fraction of the space's extent [-] (OMPL's
    default); finer where ``frame_step`` needs it."""
    frame_step: float = 0.05
    """Most travel of any vertex between two saved frames of a connection path, a fraction of the
    assembly's size [-]; every frame is a state the collision test passed."""
    margin: float = 0.5
    """The sampling box is the assembly's and the start poses' box grown by this fraction of the
    largest part's size on each side [-]."""


def default_start_poses(assembly: Assembly, parts: list[str], config: ConnectConfig = ConnectConfig()) -> dict:
    """Start poses on a grid beside the assembly (+x side), each part resting at the floor level
    of the assembly's bounding box, in its assembled orientation."""
    lo, hi = assembly.bounds()
    sizes = {p: assembly.parts[assembly.index(p)].mesh.extents for p in parts}
    cell = max(float(np.max(s)) for s in sizes.values()) * (1.0 + config.layout_gap)
    cols = int(np.ceil(np.sqrt(len(parts))))
    poses = {}
    for k, pid in enumerate(parts):
        mesh = assembly.parts[assembly.index(pid)].mesh
        row, col = divmod(k, cols)
        target_min = np.array([hi[0] + cell * (0.5 + col) - sizes[pid][0] / 2 + cell * config.layout_gap,
                               lo[1] + cell * row, lo[2]])
        pose = np.eye(4)
        pose[:3, 3] = target_min - mesh.bounds[0]
        poses[pid] = pose
    return poses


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


class Obstacles:
    """The placed parts, for exact triangle collision tests (python-fcl).

    Every body's bounding-volume hierarchy is built once (``geometry``) and then only moved: a
    placed part keeps it for the later steps, and the moving body only changes its transform per
    query. trimesh's ``in_collision_single`` rebuilds the moving one on every call, and rebuilding
    the placed ones for every step cost most of an assembly's planning time."""

    def __init__(self):
        import fcl

        self._fcl = fcl
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self.manager.setup()
        self.lo = [np.inf] * 3
        self.hi = [-np.inf] * 3
        """Box around every placed part [input units], as floats for the per-state test."""

    @staticmethod
    def geometry(mesh: trimesh.Trimesh):
        """The mesh's bounding-volume hierarchy, in its own coordinates."""
        return trimesh.collision.mesh_to_BVH(mesh)

    def body(self, geometry):
        """A collision object of ``geometry`` to move through ``free``."""
        return self._fcl.CollisionObject(geometry, self._fcl.Transform())

    def place(self, mesh: trimesh.Trimesh, pose: np.ndarray, geometry=None) -> None:
        """Add an obstacle: ``mesh`` at the 4x4 ``pose``; ``geometry``, its hierarchy if built."""
        geometry = self.geometry(mesh) if geometry is None else geometry
        self.manager.registerObject(self._fcl.CollisionObject(geometry, self._fcl.Transform(pose[:3, :3], pose[:3, 3])))
        self.manager.update()
        corners = trimesh.transform_points(trimesh.bounds.corners(mesh.bounds), pose)
        self.lo = [float(v) for v in np.minimum(self.lo, corners.min(axis=0))]
        self.hi = [float(v) for v in np.maximum(self.hi, corners.max(axis=0))]

    def free(self, body, pose: np.ndarray) -> bool:
        """Whether the collision object ``body`` at the 4x4 ``pose`` touches no placed part."""
        return self._free(body, self._fcl.Transform(pose[:3, :3], pose[:3, 3]))

    def free_state(self, body, radius: float, state) -> bool:
        """``free`` at an OMPL SE(3) state, for a body with no point farther than ``radius`` from
        its origin. Most states RRT-Connect tries are far from every placed part: a ball around
        the body that misses the placed parts' box settles them, in plain floats, with no
        triangle test (the states and their verdicts are the same)."""
        x, y, z = state.getX(), state.getY(), state.getZ()
        lo, hi = self.lo, self.hi
        dx = max(lo[0] - x, 0.0, x - hi[0])
        dy = max(lo[1] - y, 0.0, y - hi[1])
        dz = max(lo[2] - z, 0.0, z - hi[2])
        if dx * dx + dy * dy + dz * dz > radius * radius:
            return True
        return self._free(body, self._fcl.Transform(_unit_quat(state), (x, y, z)))

    def _free(self, body, transform) -> bool:
        body.setTransform(transform)
        data = self._fcl.CollisionData()
        self.manager.collide(body, data, self._fcl.defaultCollisionCallback)
        return not data.result.is_collision


def _unit_quat(state) -> tuple[float, float, float, float]:
    """The rotation of an OMPL SE(3) state as a unit quaternion (w, x, y, z), in plain floats."""
    r = state.rotation()
    n = math.sqrt(r.w * r.w + r.x * r.x + r.y * r.y + r.z * r.z)
    return r.w / n, r.x / n, r.y / n, r.z / n


def _pose_of(state) -> np.ndarray:
    """4x4 pose of an OMPL SE(3) state (the unit quaternion's rotation matrix, written out)."""
    w, x, y, z = _unit_quat(state)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), state.getX()],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), state.getY()],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), state.getZ()],
        [0.0, 0.0, 0.0, 1.0]])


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
            config: ConnectConfig, seed: int | None, frame_step: float) -> list[np.ndarray] | None:
    """A collision-free path of poses from ``start`` to ``goal`` (4x4 each) for the body of
    ``geometry`` (``Obstacles.geometry``; no point of it farther than ``radius`` from its origin)
    among the parts placed in ``world``, by OMPL's RRT-Connect in SE(3); None when none was found
    in time.

    Every returned pose is one that the collision test passed: the frames are a subset of the
    states that OMPL's motion validator checked along the final path, no point of the body moving
    more than about ``frame_step`` between two of them. Frames interpolated between checked states
    could graze a placed part that the test never saw."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if seed is not None:
        seed_ompl_once(int(seed) + 1)  # OMPL rejects seed 0
    ou.setLogLevel(ou.LOG_ERROR)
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
    if not ss.solve(config.time) or not ss.haveExactSolutionPath():
        return None
    ss.simplifySolution()
    path = ss.getSolutionPath()
    path.interpolate()  # the states the motion validator checked along each segment
    return _thin([_pose_of(path.getState(i)) for i in range(path.getStateCount())], frame_step, radius)


def _thin(poses: list[np.ndarray], step: float, radius: float) -> list[np.ndarray]:
    """A subsequence of ``poses`` (first and last kept) in which no point within ``radius`` of
    the body's origin moves more than ``step`` between neighbours, where the input allows it:
    a pose is kept only when skipping it would make the next gap longer than ``step``."""

    def moved(a: np.ndarray, b: np.ndarray) -> float:
        # translation plus radius x rotation angle: a bound on any body point's displacement
        cos = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.linalg.norm(b[:3, 3] - a[:3, 3]) + radius * np.arccos(cos))

    out = [poses[0]]
    for pose, after in zip(poses[1:-1], poses[2:]):
        if moved(out[-1], after) > step:
            out.append(pose)
    if len(poses) > 1:
        out.append(poses[-1])
    return out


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
        One step per removal, reversed: its ``frames`` run from the start pose through the
        connection path and the reversed removal to the identity (the assembled pose).
    """
    removed = [pid for step in disassembly for pid in step["parts"]]
    start_poses = dict(start_poses or default_start_poses(assembly, removed, config))
    missing = [p for p in removed if p not in start_poses]
    if missing:
        raise InputError("start poses", f"no start pose for part(s) {', '.join(missing)}")
    lo, hi = assembly.bounds()
    size = float(np.max(hi - lo))
    corners = [lo, hi]
    for pid in removed:
        m = assembly.parts[assembly.index(pid)].mesh
        corners += list(trimesh.transform_points(trimesh.bounds.corners(m.bounds), start_poses[pid]))
    for step in disassembly:  # where each removal ends, the start of its reversed path
        for pid in step["parts"]:
            m = assembly.parts[assembly.index(pid)].mesh
            corners += list(trimesh.transform_points(trimesh.bounds.corners(m.bounds), np.asarray(step["frames"][-1][pid])))
    pad = config.margin * max(float(np.max(assembly.parts[assembly.index(p)].mesh.extents)) for p in removed)
    # bounds of the moving body's centre [input units]: OMPL bounds the state's translation, so each
    # body is planned centred on its box centre, whose world position that translation then is
    bounds = np.array([np.min(corners, axis=0) - pad, np.max(corners, axis=0) + pad])
    world = Obstacles()
    for p in assembly.part_ids:
        if p not in removed:
            world.place(assembly.parts[assembly.index(p)].mesh, np.eye(4))
    steps = []
    for k in range(len(disassembly) - 1, -1, -1):
        step = disassembly[k]
        parts = step["parts"]
        final = {p: np.asarray(step["frames"][-1][p], float) for p in parts}
        # each member's pose relative to the first at the end of the removal: the identity for a
        # rigid group, and the pair's last configuration for an interlocking move, which the
        # connection then carries as one body
        rel = {p: np.linalg.inv(final[parts[0]]) @ final[p] if p != parts[0] else np.eye(4) for p in parts}
        meshes = [assembly.parts[assembly.index(p)].mesh.copy().apply_transform(rel[p]) for p in parts]
        body = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        removal = [np.asarray(f[parts[0]]) for f in step["frames"]]
        centre = np.eye(4)
        centre[:3, 3] = body.bounds.mean(axis=0)
        centred = body.copy()
        centred.apply_translation(-centre[:3, 3])
        # a group keeps its members' relative poses: it starts where its first member's start puts it
        geometry = world.geometry(centred)
        radius = float(np.max(np.linalg.norm(centred.vertices, axis=1)))
        path = connect(geometry, radius, start_poses[parts[0]] @ centre, removal[-1] @ centre, world, bounds,
                       config=config, seed=seed, frame_step=config.frame_step * size)
        if path:
            uncentre = np.linalg.inv(centre)
            path = [pose @ uncentre for pose in path]
        # without a connection the step still holds the reversed removal, and is marked failed
        connection = [{p: pose @ rel[p] for p in parts} for pose in (path or [removal[-1]])]
        frames = connection + [{p: np.asarray(f[p]) for p in parts} for f in step["frames"][::-1][1:]]
        actions = [{"kind": "path", "axis": [0.0, 0.0, 0.0], "magnitude": 0.0, "label": "rrt-connect",
                    "start_frame": 0, "end_frame": len(path) - 1}] if path else []
        start = len(connection) - 1
        for a in reversed(step["actions"]):
            length = a["end_frame"] - a["start_frame"]
            actions.append({**a, "label": f"reverse {a.get('label', '')}".strip(), "start_frame": start,
                            "end_frame": start + length, "reversed": True})
            start += length
        steps.append({
            "parts": parts, "status": "success" if path else "failure",
            "frames": [{p: f[p].tolist() for p in parts} for f in frames],
            "actions": actions, "depth": step["depth"], "nodes_expanded": 0, "sim_steps": 0,
            "max_penetration": step["max_penetration"],
            "penetration_threshold": step.get("penetration_threshold", {}),
        })
        # the parts stay assembled for the later steps: a single part is its centred body moved back
        # by the centre, and a group's members (an interlocking pair's relative pose differs from
        # the assembled one) are placed one by one
        if len(parts) == 1:
            world.place(centred, centre, geometry)
        else:
            for p in parts:
                world.place(assembly.parts[assembly.index(p)].mesh, np.eye(4))
    return steps
