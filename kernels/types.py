"""The device data contract: static ``Model`` and per-world ``Data``.

All lengths are simulation units (the assembly normalised into a 10-unit cube), times seconds.
A *world* is one candidate rollout: the same assembly, its own moving set, state and action.
Every per-world array has a leading ``nworld`` dimension.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import warp as wp

PART_ABSENT = wp.constant(0)
"""``Data.part_state`` value: the part is not in this world (already removed)."""
PART_FIXED = wp.constant(1)
"""``Data.part_state`` value: the part is fixed at its assembled pose."""
PART_MOVING = wp.constant(2)
"""``Data.part_state`` value: the part belongs to the world's moving rigid body."""

ACC_LEN = 28
"""Length of the per-lane contact accumulator: force (3), torque (3), the symmetric blocks
S_ff (6) and S_tt (6) and the full block S_ft (9) of sum(a a^T) with a = [n; r x n], and the
active contact count (1)."""
vec_acc = wp.types.vector(length=ACC_LEN, dtype=wp.float32)

MAX_BODIES = 2
"""Moving bodies per world of the coupled kernel (interlocking moves, paper §6.4): each has its own
action, and contacts between them couple their implicit solves. Body b's parts carry
``Data.part_state`` value ``PART_MOVING + b``."""
BODIES_DOF = 6 * MAX_BODIES
"""Unknowns of the coupled solve: linear and angular velocity of every body."""
BODIES_ACC_LEN = BODIES_DOF + BODIES_DOF * (BODIES_DOF + 1) // 2 + 1
"""Length of the coupled accumulator: the generalised contact force (BODIES_DOF), the upper
triangle of sum(J^T J) row by row, and the active contact count (1)."""
vec_bodies = wp.types.vector(length=BODIES_DOF, dtype=wp.float32)
mat_bodies = wp.types.matrix(shape=(BODIES_DOF, BODIES_DOF), dtype=wp.float32)
vec_bodies_acc = wp.types.vector(length=BODIES_ACC_LEN, dtype=wp.float32)

GRID_DTYPES = {"float32": wp.float32, "float16": wp.float16}
"""Storage types of ``Model.sdf_data`` by name (the driver's ``SimConfig.grid_precision``)."""


def _device_struct(name: str, fields: dict) -> wp.codegen.Struct:
    """A Warp struct named ``name`` with ``fields`` (name -> Warp type), built from a dict
    because a string annotation (this package's ``from __future__ import annotations``) cannot
    name a factory's local."""
    cls = type(name, (), {"__annotations__": dict(fields), "__module__": __name__, "__qualname__": name})
    return wp.struct(cls)


def _model_fields(grid) -> dict:
    """The device fields of ``Model`` (every field but the host's caches), ``sdf_data`` holding
    ``grid`` nodes."""
    vec3 = wp.array(dtype=wp.vec3)
    ints = wp.array(dtype=int)
    floats = wp.array(dtype=float)
    return {
        "nparts": int, "sdf_data": wp.array(dtype=grid), "sdf_offset": ints, "sdf_dims": wp.array(dtype=wp.vec3i),
        "sdf_origin": vec3, "sdf_inv_h": vec3, "sdf_cull": floats, "sdf_cull_offset": ints, "box_lo": vec3,
        "box_hi": vec3, "point_pos": vec3, "point_start": ints, "cluster_center": vec3, "cluster_radius": floats,
        "cluster_start": ints, "cluster_point": ints, "cluster_width": int, "point_rest_part": ints,
        "point_rest_depth": floats, "pair_rest": wp.array2d(dtype=float), "pair_slack": wp.array2d(dtype=float),
        "contact_skin": float,
        "contact_allowance": float,
    }


MODEL_STRUCTS = {grid: _device_struct(f"ModelArrays_{grid.__name__}", _model_fields(grid))
                 for grid in GRID_DTYPES.values()}
"""``Model`` as the kernels take it (``Model.device``), one struct per grid storage type."""

DATA_STRUCT = _device_struct("DataArrays", {
    "part_state": wp.array2d(dtype=int), "part_first": wp.array(dtype=int), "part_count": wp.array(dtype=int),
    "com": wp.array(dtype=wp.vec3), "mass": wp.array(dtype=float),
    "inertia": wp.array(dtype=wp.mat33), "pos": wp.array(dtype=wp.vec3), "rot": wp.array(dtype=wp.quat),
    "lin_vel": wp.array(dtype=wp.vec3), "ang_vel": wp.array(dtype=wp.vec3), "force": wp.array(dtype=wp.vec3),
    "torque": wp.array(dtype=wp.vec3), "part_pen": wp.array2d(dtype=float),
    "part_excess": wp.array2d(dtype=float), "contact_count": wp.array(dtype=int),
    "traj_pos": wp.array2d(dtype=wp.vec3), "traj_rot": wp.array2d(dtype=wp.quat),
    "traj_excess": wp.array2d(dtype=float),
})
"""``Data``'s arrays as the kernels take them (``Data.device``)."""


def _filled(struct: wp.codegen.Struct, values: dict):
    """An instance of ``struct`` with each field set from ``values``."""
    instance = struct()
    for name in struct.vars:
        setattr(instance, name, values[name])
    return instance


def grid_kernel(func, name: str, grid, launch_bounds: tuple[int, int] | None = None) -> wp.Kernel:
    """``func`` as a kernel of its own module whose ``model`` argument is the ``MODEL_STRUCTS``
    struct of ``grid`` nodes (a ``GRID_DTYPES`` value), and whose ``data`` argument, if any, is
    ``DATA_STRUCT``, named ``{name}_{grid}``: one variant per storage type, compiled only where it
    is launched. The arguments are typed here because a string annotation cannot name a
    factory's local. ``launch_bounds``: CUDA's (most threads per block, least resident blocks per
    SM), which caps the registers per thread; None leaves them to the compiler."""
    func.__annotations__["model"] = MODEL_STRUCTS[grid]
    if "data" in func.__annotations__:
        func.__annotations__["data"] = DATA_STRUCT
    options = {} if launch_bounds is None else {"launch_bounds": launch_bounds}
    return wp.kernel(func, name=f"{name}_{grid.__name__}", module="unique", enable_backward=False, **options)


@dataclass
class Model:
    """Static data shared by every world: part geometry and SDF grids.

    Parts are indexed 0..nparts-1. Grids are dense and x-major, concatenated in ``sdf_data``.
    """

    nparts: int
    sdf_data: wp.array
    """(sum of grid nodes,) float32 or float16 (``GRID_DTYPES``): signed distance [unit],
    negative inside. The kernels' variant is picked by this array's dtype."""
    sdf_offset: wp.array
    """(nparts,) int: first node of each part's grid in ``sdf_data``."""
    sdf_dims: wp.array
    """(nparts,) vec3i: grid nodes along x, y, z."""
    sdf_origin: wp.array
    """(nparts,) vec3: position of node (0, 0, 0) [unit], assembled frame."""
    sdf_inv_h: wp.array
    """(nparts,) vec3: inverse cell size per axis [1/unit]."""
    sdf_cull: wp.array
    """(sum of cull blocks,) float: each part's ``cull_grid`` (the least SDF value per block of
    CULL_BLOCK^3 cells [unit]), concatenated; a point in a block whose value is >= 0 cannot
    penetrate and skips the 8-value sample."""
    sdf_cull_offset: wp.array
    """(nparts,) int: first block of each part's cull grid in ``sdf_cull``."""
    box_lo: wp.array
    """(nparts,) vec3: lower corner of the part's grid box [unit]; contacts are culled outside."""
    box_hi: wp.array
    """(nparts,) vec3: upper corner of the part's grid box [unit]."""
    point_pos: wp.array
    """(npoints,) vec3: contact points (subdivided vertices) in the assembled pose [unit]."""
    point_start: wp.array
    """(nparts + 1,) int: part p owns points point_start[p] .. point_start[p + 1] - 1."""
    cluster_center: wp.array
    """(nclusters,) vec3: centre of each point cluster's bounding ball [unit], assembled pose.
    Each part's points are ordered into spatially compact clusters of ``cluster_width`` points
    (the last of a part may have fewer); a cluster whose ball misses the other part's box skips
    all its points with one test."""
    cluster_radius: wp.array
    """(nclusters,) float: radius of each cluster's bounding ball [unit]."""
    cluster_start: wp.array
    """(nparts + 1,) int: part p owns clusters cluster_start[p] .. cluster_start[p + 1] - 1."""
    cluster_point: wp.array
    """(nclusters + 1,) int: cluster k owns points cluster_point[k] .. cluster_point[k + 1] - 1."""
    cluster_width: int
    """Most points per cluster [-] (``SimConfig.cluster_points``)."""
    point_rest_part: wp.array
    """(npoints,) int: the part whose SDF each point sits deepest in at rest (the assembled
    pose), or -1 (``kernels.contact.NO_PART``) where it penetrates none."""
    point_rest_depth: wp.array
    """(npoints,) float: that depth below the skin (``contact_skin`` - SDF) [unit], 0 where none. A point in ``point_rest_part``'s SDF
    feels contact force only beyond this plus ``contact_allowance``, so CAD overlap at rest
    launches nothing and is not deepened by a push (the official code's col_th, per point)."""
    pair_rest: wp.array
    """(nparts, nparts) float: the deepest of part a's points in part b's SDF at rest among the
    points whose ``point_rest_part`` is not b [unit], usually 0 (a point that overlaps two parts
    at rest): the rest depth of every other point of a in b."""
    pair_slack: wp.array
    """(nparts, nparts) float, symmetric: added to ``contact_allowance`` for a's points in b's
    SDF [unit]; more than 0 only where the pair overlaps at rest by more than the allowance
    (``SimConfig.overlap_dead_zone_fraction``)."""
    contact_skin: float
    """Depth below a part's SDF surface at which its contact surface lies [unit]
    (``SimConfig.contact_skin``): every depth the kernels compare with a limit is skin - SDF,
    rest depths included, so contact acts that far before the SDF's surface."""
    contact_allowance: float
    """Penetration beyond a point's rest depth before contact acts [unit]
    (``SimConfig.dead_zone_fraction`` of the margin, plus the round-off of re-posing a point)."""
    cache: dict = field(default_factory=dict, repr=False, compare=False)
    """The last ``device`` struct, keyed by the ids of the arrays it holds and its scalars."""

    def device(self):
        """This model as the kernels take it: the ``MODEL_STRUCTS`` instance of its grids'
        storage type, rebuilt only when an array was reassigned."""
        return _cached_struct(self, MODEL_STRUCTS[self.sdf_data.dtype])


@dataclass
class Data:
    """Per-world state. Poses are relative to the assembled state, about the body's centre of mass:
    a point x0 of the moving body is at  com + pos + rot * (x0 - com).

    With ``bodies`` > 1 (the coupled kernel) every per-body array (com to torque, and the rows of
    traj_pos and traj_rot) holds ``nworld * bodies`` entries, body b of world w at
    ``w * bodies + b``."""

    nworld: int
    part_state: wp.array
    """(nworld, ncol) int: PART_ABSENT, PART_FIXED or PART_MOVING (+ body index) of the world's
    part j, the model's part ``part_first + j``, for j < ``part_count`` (ncol: the most parts of
    an assembly in the model; a model of one assembly has first 0 and count nparts)."""
    part_first: wp.array
    """(nworld,) int: the model's first part of the world's assembly (a model may hold several:
    ``asmwarp.simulation.BatchSim`` of several scenes)."""
    part_count: wp.array
    """(nworld,) int: the parts of the world's assembly."""
    com: wp.array
    """(nworld,) vec3: moving body's centre of mass in the assembled pose [unit]."""
    mass: wp.array
    """(nworld,) float: moving body's mass [mass]."""
    inertia: wp.array
    """(nworld,) mat33: moving body's inertia about its centre of mass, assembled frame [mass unit^2]."""
    pos: wp.array
    """(nworld,) vec3: displacement of the centre of mass from the assembled pose [unit]."""
    rot: wp.array
    """(nworld,) quat: rotation from the assembled pose, xyzw (Warp's convention)."""
    lin_vel: wp.array
    """(nworld,) vec3: centre-of-mass velocity [unit/s]."""
    ang_vel: wp.array
    """(nworld,) vec3: angular velocity, world frame [rad/s]."""
    force: wp.array
    """(nworld,) vec3: the action's linear acceleration of the centre of mass, world frame
    [unit/s^2]; the kernel applies the force mass x this (the official code's mass-matrix wrench)."""
    torque: wp.array
    """(nworld,) vec3: the action's angular acceleration, world frame [rad/s^2]; the kernel applies
    the torque I_world x this about the centre of mass, I_world = R I R^T at each substep."""
    part_pen: wp.array
    """(nworld, ncol) float out: deepest penetration involving each non-moving part (column j:
    the world's part j, as ``part_state``) during the last planning step [unit], >= 0."""
    part_excess: wp.array
    """(nworld, ncol) float out: deepest penetration beyond the pair's dead zone [unit], >= 0;
    > 0 means that part pushed the moving body (it is blocking)."""
    contact_count: wp.array
    """(nworld,) int out: contacts exerting force at the last substep."""
    traj_pos: wp.array
    """(nworld, K) vec3 out: ``pos`` after substeps k * nsubstep / K, k = 1..K, of the last
    planning step [unit]; the last is the step's end state. K (``SimConfig.saved_states``) must
    divide the substeps."""
    traj_rot: wp.array
    """(nworld, K) quat out: ``rot`` at the same substeps as ``traj_pos``, xyzw."""
    traj_excess: wp.array
    """(nworld, K) float out: the deepest excess of a point over its limit [unit], >= 0, over
    the substeps up to each saved state since the one before (saved state k covers substeps
    k * nsubstep / K .. (k + 1) * nsubstep / K - 1, which end there): one per world, also with
    several bodies. A planner keeps a state only while the excess before it stayed small (an
    impact overshoots by up to the speed times dt before its contact force acts)."""
    bodies: int = 1
    """Moving bodies per world: 1 (``rollout``) or ``MAX_BODIES`` (``rollout_bodies``)."""
    views: dict = field(default_factory=dict, repr=False, compare=False)
    """Cache of ``rollout``'s per-thread runs of worlds: (first, end, the arrays' ids) -> Data of
    views into these arrays (slicing a wp.array costs Python time at every step, per array and
    run); the ids make a reassigned array miss the cache rather than hit a stale view."""
    cache: dict = field(default_factory=dict, repr=False, compare=False)
    """The last ``device`` struct, keyed by the ids of the arrays it holds and its scalars."""

    def device(self):
        """These arrays as the kernels take them: a ``DATA_STRUCT`` instance, rebuilt only when
        an array was reassigned."""
        return _cached_struct(self, DATA_STRUCT)


def _cached_struct(owner: Model | Data, struct: wp.codegen.Struct):
    """``owner``'s fields as a ``struct`` instance, kept in ``owner.cache`` while every array
    field is the same object and every scalar the same value (setting a struct's fields costs
    Python time at every launch)."""
    values = {name: getattr(owner, name) for name in struct.vars}
    key = tuple(id(v) if isinstance(v, wp.array) else v for v in values.values())
    if owner.cache.get("key") != key:
        owner.cache.clear()
        owner.cache.update(key=key, struct=_filled(struct, values))
    return owner.cache["struct"]
