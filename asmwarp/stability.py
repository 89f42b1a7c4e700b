"""Does a sub-assembly stand? Gravity, a ground, friction and held parts (ASAP, Tian et al., ICRA
2024), many candidates at once.

A *stand* is one candidate: the parts present, the ones held (welded to the world, as grippers or
a fixture hold them) and a ground pose, the rotation that turns the assembled frame into a world
whose +z is up. The product rests on a ground plane under its lowest point; gravity pulls along
-z. ``Stander.settle`` simulates many stands in one launch (``asmwarp.kernels.stability``) for
``GravityConfig.duration`` and reports per part how far it moved and which contacts it lost.

The parts are first let settle for ``GravityConfig.settle_time``: CAD draws parts a clearance
above their seats, and a washer drops onto the one below. A free part has then *fallen* when any
of its points moves more than ``GravityConfig.fall_fraction`` of the box from where it settled,
when it loses a contact it had just after settling, or when it touches nothing at the end
(disconnected: it must be held). ASAP judges from the pose as drawn and holds any part that
touches nothing at the start.

``least_held`` finds the fewest parts that must be held for the rest to stand: every held set up
to the limit in one batch where there are few enough (``GravityConfig.exhaustive_stands``), the
true minimum; ASAP's greedy rule beyond.

Masses are density x volume (``SimConfig.density``), not the planner's unit mass: how a stack
bears its load depends on the parts' weights.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh
import warp as wp

from asmwarp.config import GravityConfig, cpu_threads
from asmwarp.device_model import cluster_order, device_model, measure_rest
from asmwarp.kernels.stability import settle_stands
from asmwarp.kernels.types import PART_ABSENT, PART_FIXED, PART_MOVING
from asmwarp.simulation import Scene, combine_bodies

GROUND = -1
"""The ground, where a part's lost contacts name the parts it lost them with."""
SAME_POSE = 1.0e-6
"""Two ground poses whose rotations differ by less than this (Frobenius norm) are one [-]."""


def up_rotation(up: str) -> np.ndarray:
    """(3, 3) the rotation taking the assembled frame's ``up`` axis ('+z', '-y', ...) to +z."""
    axis = np.zeros(3)
    axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    target = np.array([0.0, 0.0, 1.0])
    if np.allclose(axis, target):
        return np.eye(3)
    if np.allclose(axis, -target):
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(axis, target)
    s, c = np.linalg.norm(v), float(np.dot(axis, target))
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    return np.eye(3) + s * k + (1 - c) * k @ k


@dataclass(frozen=True)
class Stand:
    """One candidate: the parts present and held (scene indices) and the ground pose."""

    present: tuple[int, ...]
    held: tuple[int, ...]
    pose: np.ndarray = field(compare=False)
    """(3, 3) rotation of the assembled frame into the world (+z up)."""


@dataclass
class Standing:
    """What ``settle`` saw of one stand."""

    stand: Stand
    moved: dict[int, float]
    """Free part -> the largest displacement any of its points reached [unit]."""
    fallen: tuple[int, ...]
    """Free parts that fell (moved too far, lost a contact, or touch nothing at the end)."""
    lost: dict[int, tuple[int, ...]]
    """Fallen part -> the parts (``GROUND`` for the ground) it touched at the start and no longer."""
    disconnected: tuple[int, ...]
    """Free parts that touch nothing at the end (a part that dropped a little onto another, less
    than the fall limit, is not)."""
    touching: dict[int, tuple[int, ...]]
    """Free part -> what it touched at the start."""
    height: float
    """The ground's height along the pose's up in the assembled frame [unit] (its lowest point)."""

    @property
    def stable(self) -> bool:
        return not self.fallen

    @property
    def max_displacement(self) -> float:
        return max(self.moved.values(), default=0.0)


def ground_height(scene: Scene, present, pose: np.ndarray) -> float:
    """The lowest point of the present parts along the pose's up, in the assembled frame [unit]."""
    up = pose[2]
    return float(min(np.min(scene.bodies[i].hull_vertices @ up) for i in present))


class Stander:
    """A scene's stability check: a contact model of its own, with points spaced
    ``GravityConfig.point_spacing`` apart (the planner's dense contact band, many times the
    points, is not needed to find what holds a part up), built once; ``settle``."""

    def __init__(self, scene: Scene, config: GravityConfig = GravityConfig(), *, judge: bool = False):
        """``judge``: the independent check's rule, ASAP's alone; without it, the planner's, which
        is stricter: ``GravityConfig.plan_fraction`` of the fall limit, and a stand must settle
        (``GravityConfig.settle_to_plan``), not only stay within the limit."""
        self.scene, self.config = scene, config
        self.settle_to_stand = config.settle_to_plan and not judge
        """Whether a stand that did not come to rest within the duration has fallen."""
        sim = scene.sim
        bodies = []
        for b in scene.bodies:
            points = trimesh.remesh.subdivide_to_size(b.vertices, b.faces, max_edge=config.point_spacing)[0]
            points = np.unique(np.round(points, 9), axis=0)
            bodies.append(replace(b, points=points[cluster_order(points, sim.cluster_points)]))
        self.model = device_model(bodies, sim, scene.device)
        measure_rest(self.model, np.repeat(np.arange(len(bodies)), [len(b.points) for b in bodies]), sim, widen=False)
        self.radius = np.array([float(np.max(np.linalg.norm(b.hull_vertices - b.com, axis=1))) for b in bodies])
        """(nparts,) each part's largest distance from its centre of mass [unit]."""
        self.limit = config.fall_fraction * sim.box_size * (1.0 if judge else config.plan_fraction)
        """The displacement past which a part has fallen [unit]."""

    def settle(self, stands: list[Stand], *, dt: float | None = None) -> list[Standing]:
        """Simulate every stand for ``config.duration`` at time step ``dt`` (default
        ``config.dt``) [s], in one launch, and judge which free parts fell. A stand ends early
        once a part has moved past the fall limit (it has fallen whatever comes after) or once it
        has settled. Where a stand must settle (``settle_to_stand``) and did not, its parts still
        moving have fallen."""
        scene, config = self.scene, self.config
        if not stands:
            return []
        dt = config.dt if dt is None else dt
        window = max(1, int(round(config.contact_window / dt)))
        nsubstep = max(1, int(round(config.duration / dt)))
        settle = int(round(config.settle_time / dt))
        arrays, height = self._arrays(stands)
        sim = scene.sim
        settle_stands(self.model, arrays, kn=sim.contact_stiffness, kd=sim.contact_damping,
                      kt=config.friction_damping, mu=config.friction, dt=dt,
                      nsubstep=nsubstep, settle=settle, window=window, allowance=self.model.contact_allowance, fall_limit=self.limit,
                      rest_speed=config.rest_speed,
                      threads=cpu_threads(sim.cpu_threads) if wp.get_device(scene.device).is_cpu else 1)
        moved = arrays["moved"].numpy()
        start = arrays["touch_start"].numpy().astype(bool)
        ran = arrays["steps_run"].numpy()
        end = arrays["touch_last"].numpy() > (ran - window)[:, None, None]
        speed = (np.linalg.norm(arrays["lin_vel"].numpy(), axis=2)
                 + np.linalg.norm(arrays["ang_vel"].numpy(), axis=2) * self.radius)
        out = []
        for k, stand in enumerate(stands):
            standing = _judge(stand, moved[k], start[k], end[k], self.limit, float(height[k]))
            if self.settle_to_stand and standing.stable and ran[k] >= nsubstep:
                free = [i for i in stand.present if i not in stand.held]
                moving = tuple(i for i in free if speed[k, i] >= config.rest_speed)
                standing.fallen = moving or (max(free, key=lambda i: speed[k, i]),)
            out.append(standing)
        return out

    def _arrays(self, stands: list[Stand]) -> tuple[dict, np.ndarray]:
        """The stand kernel's arrays of ``stands`` (``settle_stands``), and their ground heights."""
        scene, config, device = self.scene, self.config, self.scene.device
        n, s = scene.nparts, len(stands)
        state = np.full((s, n), PART_ABSENT, np.int32)
        up = np.zeros((s, 3), np.float32)
        height = np.zeros(s, np.float32)
        for k, stand in enumerate(stands):
            state[k, list(stand.present)] = PART_MOVING
            state[k, list(stand.held)] = PART_FIXED
            up[k] = stand.pose[2]
            height[k] = ground_height(scene, stand.present, stand.pose)
        vec3 = lambda a: wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device=device)  # noqa: E731
        quats = np.zeros((s, n, 4), np.float32)
        quats[..., 3] = 1.0
        arrays = {
            "state": wp.array(state, dtype=int, device=device),
            "part_first": wp.zeros(s, dtype=int, device=device),
            "part_count": wp.array(np.full(s, n, np.int32), dtype=int, device=device),
            "com": vec3([b.com for b in scene.bodies]),
            "mass": wp.array(np.array([b.mass for b in scene.bodies], np.float32), dtype=float, device=device),
            "inertia": wp.array(np.array([b.inertia for b in scene.bodies], np.float32), dtype=wp.mat33,
                                device=device),
            "radius": wp.array(self.radius.astype(np.float32), dtype=float, device=device),
            "gravity": vec3(-config.gravity * up), "up": vec3(up), "height": wp.array(height, dtype=float, device=device),
            "pos": wp.zeros((s, n), dtype=wp.vec3, device=device),
            "rot": wp.array(quats, dtype=wp.quat, device=device),
            "lin_vel": wp.zeros((s, n), dtype=wp.vec3, device=device),
            "ang_vel": wp.zeros((s, n), dtype=wp.vec3, device=device),
            "moved": wp.zeros((s, n), dtype=float, device=device),
            "touch_start": wp.zeros((s, n, n + 1), dtype=int, device=device),
            "touch_last": wp.zeros((s, n, n + 1), dtype=int, device=device),
            "steps_run": wp.zeros(s, dtype=int, device=device),
            "ref_pos": wp.zeros((s, n), dtype=wp.vec3, device=device),
            "ref_rot": wp.array(quats, dtype=wp.quat, device=device),
        }
        return arrays, height


def _judge(stand: Stand, moved: np.ndarray, start: np.ndarray, end: np.ndarray, limit: float,
           height: float) -> Standing:
    """A stand's verdict from its (ncol,) displacements and (ncol, ncol + 1) contacts of its first
    and of its last window."""
    n = len(moved)
    free = [i for i in stand.present if i not in stand.held]
    name = lambda j: GROUND if j == n else j  # noqa: E731
    touching = {i: tuple(name(j) for j in np.nonzero(start[i])[0]) for i in free}
    lost = {i: tuple(name(j) for j in np.nonzero(start[i] & ~end[i])[0]) for i in free}
    disconnected = tuple(i for i in free if not end[i].any())
    if any(moved[i] > limit for i in free):  # the stand stopped there: its last contacts are not its end's
        lost = {i: () for i in free}
        disconnected = ()
    fallen = tuple(i for i in free if moved[i] > limit or lost[i] or i in disconnected)
    return Standing(stand, {i: float(moved[i]) for i in free}, fallen, {i: lost[i] for i in fallen if lost[i]},
                    disconnected, touching, height)


def resting_poses(scene: Scene, present, count: int) -> list[np.ndarray]:
    """Up to ``count`` (3, 3) rotations in which the parts' convex hull rests on a ground, most
    probable first, about their centre of mass (``trimesh.poses.compute_stable_poses``,
    deterministic: no sampling noise)."""
    hull = trimesh.convex.convex_hull(np.vstack([scene.bodies[i].hull_vertices for i in present]))
    _, com, _ = combine_bodies([scene.bodies[i] for i in present])
    transforms, _ = trimesh.poses.compute_stable_poses(hull, center_mass=com, sigma=0.0, n_samples=1)
    return [np.asarray(t[:3, :3], float) for t in transforms[:count]]


def ground_poses(scene: Scene, present, config: GravityConfig, *, base: int | None = None) -> list[np.ndarray]:
    """The ground poses a product is tried in: as assembled (``config.up`` up), then, without a
    base part, its most probable resting poses (``resting_poses``), ``config.stable_poses`` in
    all."""
    poses = [up_rotation(config.up)]
    if base is None:
        for rot in resting_poses(scene, present, config.stable_poses):
            if len(poses) < config.stable_poses and all(np.linalg.norm(rot - p) > SAME_POSE for p in poses):
                poses.append(rot)
    return poses


@dataclass
class Hold:
    """The least held set found for one sub-assembly."""

    present: tuple[int, ...]
    held: tuple[int, ...] | None
    """The held parts (the base, if any, among them), or None where none within the limit stands."""
    standing: Standing
    """The chosen stand's verdict, or where none stands, that of the stand that came closest (the
    fewest parts fallen with the most held)."""
    pose_index: int
    greedy: bool
    """The held set came from the greedy rule, not the exhaustive batch."""

    @property
    def grippers(self) -> int | None:
        """Held parts other than the base [-]."""
        return None if self.held is None else len(self.held) - int(self.base is not None)

    base: int | None = None


def least_held(stander: Stander, requests: list[tuple[tuple[int, ...], list[np.ndarray]]], *, limit: int,
               base: int | None = None, dt: float | None = None) -> list[Hold]:
    """For each request (a sub-assembly's scene indices, the ground poses to try it in, the
    preferred first), the fewest parts beyond ``base`` (always held) that, held, let the rest
    stand, at most ``limit``. Size by size, every held set of that size in every pose of every
    sub-assembly not yet standing is simulated in one launch, so the first size that stands is
    the true least; ties go to the earlier pose, then the lower displacement. A sub-assembly
    whose sets of one size and poses exceed ``config.exhaustive_stands`` grows greedily instead
    (``_greedy``, ASAP's rule)."""
    config = stander.config
    fixed = () if base is None else (base,)
    out: dict[int, Hold] = {}
    tried: dict[int, list] = {k: [] for k in range(len(requests))}
    greedy = []
    for size in range(limit + 1):
        batch = []
        for k, (present, poses) in enumerate(requests):
            if k in out or k in greedy:
                continue
            free = [i for i in present if i not in fixed]
            sets = list(itertools.combinations(free, size)) if size <= len(free) else []
            if len(sets) * len(poses) > config.exhaustive_stands:
                greedy.append(k)
                continue
            batch += [(k, held, p) for held in sets for p in range(len(poses))]
        seen = stander.settle([Stand(requests[k][0], tuple(sorted(fixed + held)), requests[k][1][p])
                               for k, held, p in batch], dt=dt)
        for (k, held, p), standing in zip(batch, seen, strict=True):
            tried[k].append((held, p, standing))
        for k in {k for k, _, _ in batch}:
            if any(t.stable for _, _, t in tried[k]):
                out[k] = _least(requests[k][0], tried[k], base)
    for k, (present, poses) in enumerate(requests):
        if k in greedy:
            out[k] = _greedy(stander, present, poses, limit=limit, base=base, dt=dt)
        elif k not in out:
            out[k] = _least(present, tried[k], base)
    return [out[k] for k in range(len(requests))]


def _least(present: tuple[int, ...], tried: list, base: int | None) -> Hold:
    """The least held set among (held, pose index, Standing) tried, or where none stands, the
    closest miss: the fewest parts fallen, then the most held."""
    good = [(len(h), p, t.max_displacement, t) for h, p, t in tried if t.stable]
    if good:
        _, p, _, t = min(good, key=lambda g: g[:3])
        return Hold(present, t.stand.held, t, p, False, base)
    _, _, p, t = min(((len(t.fallen), -len(h), p, t) for h, p, t in tried), key=lambda g: g[:3])
    return Hold(present, None, t, p, False, base)


def _greedy(stander: Stander, present: tuple[int, ...], poses: list[np.ndarray], *, limit: int, base: int | None,
            dt: float | None) -> Hold:
    """ASAP's rule, in every pose at once: simulate, hold the heaviest fallen part of each group
    of fallen parts that touch, until the rest stands or more than ``limit`` are held."""
    fixed = () if base is None else (base,)
    held = [() for _ in poses]
    best = None
    while True:
        live = [p for p in range(len(poses)) if len(held[p]) <= limit]
        if not live:
            return best
        seen = stander.settle([Stand(present, tuple(sorted(fixed + held[p])), poses[p]) for p in live], dt=dt)
        for p, t in zip(live, seen, strict=True):
            if t.stable:
                return Hold(present, t.stand.held, t, p, True, base)
            if best is None or len(t.fallen) < len(best.standing.fallen):
                best = Hold(present, None, t, p, True, base)
            held[p] = held[p] + tuple(_heaviest_per_group(stander.scene, t))


def _heaviest_per_group(scene: Scene, standing: Standing) -> list[int]:
    """The heaviest part of each group of fallen parts that touched one another at the start."""
    fallen = set(standing.fallen)
    groups, seen = [], set()
    for i in standing.fallen:
        if i in seen:
            continue
        group, todo = [], [i]
        while todo:
            j = todo.pop()
            if j in seen:
                continue
            seen.add(j)
            group.append(j)
            todo += [k for k in standing.touching.get(j, ()) if k in fallen and k not in seen]
        groups.append(max(group, key=lambda k: (scene.bodies[k].mass, -k)))
    return groups


__all__ = ["GROUND", "Hold", "Stand", "Stander", "Standing", "ground_height", "ground_poses", "least_held", "resting_poses",
           "up_rotation"]
