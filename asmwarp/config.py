"""Frozen parameter sets. Every physical or search constant lives here, with its unit.

Lengths are in *simulation units*: every assembly is normalised internally so that its
bounding box's longest edge is ``SimConfig.box_size`` (the paper's 10-unit cube), and
every plan is converted back to the input's own units on output. Time is in seconds,
mass follows from ``SimConfig.density`` (mass per cubic simulation unit).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from asmwarp.status import StrEnum

PAPER_PATH_TIME = 120.0
"""Budget of one path search inside a sequence [s]; paper §6.3. The one definition that
``SearchConfig.max_time``, ``SequenceConfig.path_time`` and ``BenchConfig.path_time`` default to."""
PAPER_SEQUENCE_TIME = 7200.0
"""Budget of a whole disassembly sequence [s]; paper §6.3."""


@dataclass(frozen=True, kw_only=True)
class SdfConfig:
    """How a part's signed-distance grid is built (paper, Appendix A)."""

    max_cell: float = 0.05
    """Largest grid cell edge [unit]; paper App. A: min(0.05, L_i / 20)."""
    cells_per_extent: int = 20
    """Minimum number of cells along each axis of the part [-]; paper App. A (L_i / 20)."""
    margin: float = 0.1
    """Padding of the grid beyond the part's bounding box [unit]; contacts are culled outside it."""
    coarse_factor: int = 4
    """The coarse pre-pass uses cells this many times larger [-] (warp-notes: 1/4 resolution)."""
    band_cells: float = 0.8
    """Fine nodes whose coarse value is within this many coarse cell diagonals of the surface
    get an exact query [-]; the others keep the interpolated coarse value. The coarse value errs
    by at most half a diagonal, so every node within (band_cells - 0.5) diagonals of the surface
    is exact: about 0.1 unit with the default cells, far beyond the deepest contact."""
    max_error: float = 0.005
    """How much closer than they are [unit] a part's grid may read other parts' contact points
    (within ``error_band`` at rest, against exact distances, ``asmwarp.sdf.grid_error``); a grid
    that errs more is rebuilt with its cells halved (``asmwarp.sdf.refined_part_sdf``). Half
    the paper's collision margin, the allowance a point gets beyond its depth at rest in the
    geometric checks. A deviation from the paper (README, "Grids refined where they read
    contacts too close"); inf turns it off."""
    error_band: float = 0.05
    """The error is measured at contact points within this of the part's surface [unit], by
    the grid: one of the paper's cells, where contact forces start."""
    error_quantile: float = 0.99
    """Quantile of the errors that ``max_error`` bounds [-]: a few points in a sharp notch do
    not refine a grid alone."""
    error_samples: int = 4096
    """Contact points per part the error is measured at, at most [-] (an even stride)."""
    min_cell: float = 0.0125
    """Refinement halves no cell edge below this [unit] (a quarter of ``max_cell``; an axis the
    paper's rule already makes finer keeps its cell), and stops when no edge is left to halve."""
    max_nodes: int = 32_000_000
    """... or before a grid of more nodes than this [-] (128 MB of float32)."""


@dataclass(frozen=True, kw_only=True)
class CacheConfig:
    """The SDF cache folder (``asmwarp.sdf.cache_dir``). Not part of an entry's key."""

    max_bytes: int = 4 * 1024**3
    """Largest total size of the cached grids [bytes]; after each new entry the least recently
    used ones are removed until the rest fit (the newest always stays). 0: no limit. The
    environment variable ASMWARP_CACHE_MAX_BYTES overrides it."""
    abandoned_write_s: float = 3600.0
    """A write's temporary file untouched for this long [s] is abandoned (its process was killed
    midway; a grid is written in well under a minute) and goes with the next prune or clear."""


class GridPrecision(StrEnum):
    """Storage types of the resident SDF grids (``SimConfig.grid_precision``)."""

    FLOAT32 = "float32"
    """4 bytes per node, as built."""
    FLOAT16 = "float16"
    """2 bytes per node (IEEE half): half the memory and read traffic of each sample."""


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Penalty-contact rigid-body simulation (paper §4.1 and Table 5)."""

    contact_stiffness: float = 1.0e6
    """Normal penalty stiffness k_n [force / unit]; paper Table 5."""
    contact_damping: float = 0.0
    """Normal damping k_d [force s / unit^2]; paper Table 5."""
    dt: float = 1.0e-3
    """Integration time step [s]; paper Table 5."""
    substeps: int = 100
    """Time steps per planning step [-]; 100 x 1e-3 s = the paper's planning step of 0.1 s (Table 6)."""
    density: float = 1.0
    """Mass density [mass / unit^3]; the official code's density="1". Used for the mass
    distribution (centre of mass, inertia), and for the mass itself when ``body_mass`` is None."""
    body_mass: float | None = 1.0
    """Mass every moving body is scaled to [mass], inertia scaled alike; None keeps density x
    volume. Actions are accelerations (``SearchConfig.force``/``torque``, as the official code),
    so free motion does not depend on mass: this only sets how stiff contact is relative to the
    body's inertia. It is kept at 1, a deviation from the official code (density x volume),
    because k_n = 1e6 with h = 1e-3 gives h^2 k_n / m = 1 per contact for unit mass, so the
    implicit step stops an impact within about one substep; a 100-unit^3 part of density 1
    (m = 100, h^2 k_n / m = 0.01) would sink about v * h on impact: 0.01 unit at the 10 unit/s
    that one planning step of force 100 reaches, the whole collision margin."""
    collision_margin: float = 0.01
    """Penetration allowed beyond each pair's initial penetration [unit]; paper Table 6 and
    App. B.1: the adaptive threshold is max(initial penetration, 0) + this."""
    dead_zone_fraction: float = 0.25
    """Contact force acts on a point's penetration beyond its depth at rest plus this fraction of
    ``collision_margin`` [-]. A deviation from the paper's penalty, which acts from first contact
    (0): a grid's interpolation error (up to ``SdfConfig.max_error`` at contact points) varies
    along a face, so a part that slides along a zero-clearance face reads points sinking by that
    much and, with no dead zone, stalls in its first planning step (the beam kit's slots, a toy
    table's legs drawn into its top). Half the margin solves as much on the datasets but leaves
    the impact cut (``SearchConfig.overshoot_fraction``) no room for the grid's error at a stop
    (the twist lock); the strict check (``asmwarp.check``, exact distances) still holds every
    point to its depth at rest plus the whole margin. Measured in the README ("A dead zone")."""
    overlap_dead_zone_fraction: float = 0.75
    """A pair that overlaps at rest by more than the dead zone has its overlap (plus the skin) as
    its dead zone, up to this fraction of ``collision_margin`` [-] (``device_model.overlap_slack``;
    at or below ``dead_zone_fraction``: off): 1 + ``contact_skin`` / margin less
    ``SearchConfig.overshoot_fraction``, so that a state the impact cut keeps stays within the
    strict check's bound. A deviation from the paper: threads drawn into each other jam a screw
    at once otherwise (README, "Overlap at rest")."""
    contact_skin: float = 0.0025
    """Contact acts this far before each part's SDF surface [unit] (``Model.contact_skin``; rest
    depths are measured to the same skin, so parts in contact at rest launch nothing). A
    deviation from the paper, which has none: the trilinear grid rounds off a part's corners by
    up to a fraction of a cell, and there a contact the SDF holds at its surface is in truth up
    to about 0.0007 unit deeper than the strict check's 0.0125 allows (the twist lock's key at its
    stop, the interlock's lifter against its turner). The skin is the check's own tolerance,
    ``CheckConfig.tolerance``."""
    box_size: float = 10.0
    """Edge of the cube an assembly is normalised into [unit]; paper App. B.1."""
    max_edge: float = 0.5
    """Contact points are the vertices of each part after subdividing to this edge length [unit];
    paper App. B.1 step 9."""
    contact_edge: float = 0.2
    """... and where a part comes within ``contact_band`` of another at rest, the vertices after
    subdividing to this edge [unit] (``asmwarp.simulation.contact_points``), the strict check's
    own sample spacing (``CheckConfig.sample_edge``); ``max_edge`` or more turns it off. A
    deviation from the paper, which samples every surface alike: at 0.5, the twist lock's key
    turned into its stop with edges crossing between its points, 0.001 unit past the strict
    check's limit, and every candidate path was refused."""
    contact_band: float = 0.25
    """Distance from another part at rest within which a part's surface gets the denser contact
    points [unit]: the faces where contact happens while a part slides out along its neighbours."""
    cluster_points: int = 32
    """Contact points per cluster [-]: each part's points are ordered into spatially compact runs
    of this many, and a run whose bounding ball misses the other part's box is skipped with one
    test. 32 is a GPU warp, so one warp takes one cluster and a skipped cluster idles no lane of
    a working one. Changes only which points are tested, never a contact."""
    cpu_threads: int = 0
    """Host threads a CPU planning step shares its worlds out over, and a CPU SDF build its grid
    nodes [-]; 0: every core this process may use. Each world and node is one thread's work, so
    no result depends on it; a batch runner with several worker processes gives each its share
    of the cores. Ignored on a GPU."""
    grid_precision: str = GridPrecision.FLOAT32
    """Storage of the SDF grids the planning steps read (``GridPrecision``): ``float16`` halves
    their memory (``Model.sdf_data``; the host keeps each part's float32 grid, which on the CPU
    is the float32 model's own memory) and the bytes each sample reads, rounding every node's
    value to 11 significant bits (relative error <= 2^-11; <= 3.1e-5 unit where |d| < 0.125
    unit, the nodes around a contact). Builds and caches stay float32, and all arithmetic is
    float32."""
    cuda_blocks_per_sm: int = 0
    """Resident blocks (worlds) per SM the GPU's one-body rollout kernel is built for [-]: one of
    ``asmwarp.kernels.rollout.BLOCKS_PER_SM``, or 0 (default) to pick it per launch from the
    batch's worlds, their lanes and the GPU's SMs (``asmwarp.kernels.rollout.resident_blocks``:
    the fewest that hold the threads the batch puts on each SM). More caps its registers per
    thread so that more worlds share an SM, and spills the rest to local memory: faster from a
    few hundred worlds up, slower below one world per SM, where the per-launch choice keeps 1
    (measured in ``benchmarks/RESULTS.md``, "register cap"). The same
    source but for its launch bounds, and bit-identical trajectories (a CUDA test). A build a
    GPU has not run before compiles on first use, as every kernel does. Ignored on the CPU and by
    the coupled-bodies kernel."""

    saved_states: int = 10
    """States saved per planning step [-] (``StepResult.traj_pos/traj_rot``): every
    substeps // saved_states substeps; must divide ``substeps``; the last is the step's end state."""

    def __post_init__(self):
        if self.saved_states < 1 or self.substeps % self.saved_states != 0:
            raise ValueError(f"SimConfig.saved_states must be at least 1 and divide substeps ({self.substeps}), "
                             f"got {self.saved_states}")
        if self.grid_precision not in GridPrecision.values():
            raise ValueError(f"unknown grid precision {self.grid_precision!r}; use one of {', '.join(GridPrecision.values())}")

    @property
    def planning_dt(self) -> float:
        """Duration of one planning step [s]."""
        return self.dt * self.substeps


class StallMeasure(StrEnum):
    """Names of ``SearchConfig.stall_measure``."""

    AXIS = "axis"
    MOTION = "motion"


class DisassembledTest(StrEnum):
    """Names of the tests for "this part is out" (see ``SearchConfig.disassembled``)."""

    HULL = "hull"
    """Paper §3: the moving part's convex hull misses the rest's hull, and neither bounding box
    contains the other (as the official code)."""
    STRICT = "strict"
    """HULL, plus no SDF contact within ``SearchConfig.strict_clearance`` and the moving part's
    bounding box outside the rest's."""


@dataclass(frozen=True, kw_only=True)
class SearchConfig:
    """Physics-guided search (paper §4.2, Algorithm 1, and Table 6)."""

    force: float = 100.0
    """Magnitude of each force action, a linear acceleration [unit/s^2] of any body (the official
    code multiplies the action by the mass matrix); paper Table 6."""
    torque: float = 300.0
    """Magnitude of each torque action, an angular acceleration [rad/s^2] of any body; the
    official code applies 3x the force."""
    translation_threshold: float = 0.05
    """States closer than this in translation are similar [unit]; paper Table 6 (delta_t)."""
    rotation_threshold: float = 0.5
    """... and closer than this in rotation (quaternion geodesic) [rad]; paper Table 6 (delta_r)."""
    stall_ratio: float = 0.1
    """A push stops when one planning step moves the part along its action by less than this
    fraction of the free-flight motion [-]. The paper's "similar to a past state" test cannot
    tell a blocked part from a heavy or slowly turning one; this one can."""
    overshoot_fraction: float = 0.5
    """A planning step's saved states are kept only up to the first whose substeps let a point
    sink more than this fraction of ``SimConfig.collision_margin`` beyond its limit [-]; the
    push goes on from there, from rest. An impact overshoots by up to the point's speed x dt
    before its contact force acts (a torque of 300 rad/s^2 swings a tip 2 units out at 60
    unit/s by the end of a step, 0.06 unit a substep); the rest of the margin is left for the
    SDF's interpolation error, as in ``geometric_margin_fraction``."""
    stall_measure: str = StallMeasure.AXIS
    """How a push's progress is measured against ``stall_ratio`` (``StallMeasure``): 'axis',
    along the action (this project's rule); 'motion', any translation or turn (a push deflected
    by a curved channel keeps going)."""
    stall_patience: int = 2
    """Consecutive slow steps that end a push which has already moved [-] (a rattling screw jams
    for a step now and then); a push that does not move in its first step ends at once."""
    max_time: float = PAPER_PATH_TIME
    """Wall-clock budget of one path search [s]; paper §6.3 (120 s per path)."""
    max_depth: int | None = None
    """Maximum number of pushes along a path [-]; None means unlimited (paper Alg. 1 d_max)."""
    max_push_steps: int = 400
    """Planning steps one push may take before it is cut [-] (40 s of simulated time)."""
    max_expansions: int | None = None
    """Budget on expanded search nodes [-]; None means unlimited."""
    max_worlds: int | None = None
    """Cap on worlds integrated in one batch (frontier nodes x actions) [-]. None: one node's
    actions on the CPU, where a launch runs on one thread and a wider batch only reorders the
    same work (and starves a long push), and ``simulation.GPU_WORLDS`` on a GPU; BK-RRT's
    batches default to one per action on every device (``bk_rrt.PlannerBkRrt``)."""
    disassembled: str = DisassembledTest.HULL
    """Which test decides that a part is out; see ``DisassembledTest``."""
    strict_clearance: float = 0.05
    """SDF clearance the STRICT test requires [unit]."""
    bounds_margin: float = 0.5
    """BK-RRT and the geometric baselines sample translations within the rest's box grown by the
    moving part's box and this fraction of its size on each side [-] (official code: 0.5)."""
    geometric_margin_fraction: float = 0.5
    """Share of ``SimConfig.collision_margin`` the geometric baselines' SDF validity test lets a
    state penetrate beyond the pair's initial penetration [-]. The rest is left for the SDF's
    interpolation error (up to about 0.005 unit near edges askew to the grid): with the whole
    margin, RRT's and BiRRT's peg paths sank past the strict check's limit."""
    goal_bias: float = 0.2
    """Probability that an RRT or T-RRT iteration extends towards its goal instead of a random
    sample [-]; paper Table 7 (goal probability of T-RRT; the official RRT uses the same)."""
    extend_range: float = 0.25
    """Longest tree edge towards a random sample [unit] (OMPL's range) of RRT, RRT-Connect and
    T-RRT. A short edge fits a narrow passage (a peg's 0.08-unit gap) at more angles; T-RRT's
    goal extensions and the mating-vector lines run their whole length."""
    collision_resolution: float = 0.01
    """Largest motion of any point of the moving body between two states checked along an edge
    [unit]; paper Table 7 (step size of tree extension). An SDF is 1-Lipschitz, so between two
    valid states nothing penetrates more than half of this beyond the threshold, within the
    checker's allowance (``CheckConfig.tolerance``)."""
    frame_tolerance: float = 0.001
    """A state saved within a planning step (``SimConfig.saved_states``) becomes a frame of the
    plan where the motion the checker and a viewer read between the frames around it (the centre
    of mass on a straight line, the rotation by slerp) would pass more than this from where the
    simulator had the body [unit]: a tenth of ``SimConfig.collision_margin``, so that the plan
    is the motion that was simulated, well within what the checker allows."""
    path_frame_step: float = 0.25
    """Largest motion of any point of the moving body between two frames of a geometric path
    in the plan file [unit]: half of a push's planning step in free flight (0.5 unit), so the
    checker, which re-checks every frame, sees a geometric path at least as densely."""
    mating_merge_dot: float = 0.95
    """Face normals whose dot product exceeds this are one mating vector [-]; the official
    MV+T-RRT (paper App. C, after Ebinger et al. 2018)."""
    shortcut_steps: int = 20
    """Shortcuts BiRRT tries on its RRT-Connect path [-]; the official code's BiRRT smoothing
    (motion-planners' RRT_SMOOTHING)."""

    def __post_init__(self):
        if self.stall_measure not in StallMeasure.values():
            raise ValueError(f"SearchConfig.stall_measure must be one of {', '.join(StallMeasure.values())}, "
                             f"got {self.stall_measure!r}")
        if not (self.force > 0.0 and self.torque > 0.0):
            raise ValueError(f"SearchConfig.force and torque must be positive accelerations, got {self.force} and "
                             f"{self.torque}")

    def replace(self, **changes: Any) -> "SearchConfig":
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def config_to_dict(config: Any) -> dict[str, Any]:
    """A plain-JSON dict of a config dataclass (for plan files)."""
    return dataclasses.asdict(config)


@dataclass(frozen=True, kw_only=True)
class PrepareConfig:
    """Dataset pre-processing (paper, Appendix B.1). Each step can be switched off."""

    check_watertight: bool = True
    """Step 2: drop parts that are not watertight."""
    remove_duplicates: bool = True
    """Step 3: drop parts with the same geometry and position as another."""
    duplicate_tolerance: float = 1e-6
    """Two parts are duplicates when their sorted vertices agree within this, relative to the
    assembly's scale [-]."""
    check_overlap: bool = True
    """Step 4: drop parts overlapping others by more than ``overlap_fraction`` of their volume."""
    overlap_fraction: float = 0.10
    """Largest tolerated overlap [-]; paper App. B.1: 10%."""
    overlap_samples: int = 2000
    """Volume samples per part for the overlap estimate [-]."""
    check_thin: bool = True
    """Step 5: drop parts whose OBB's thinnest edge is below ``thin_fraction`` of the scale."""
    thin_fraction: float = 0.01
    """Thin-part threshold, relative to the assembly's largest bounding-box edge [-]; App. B.1: 1%."""
    keep_connected: bool = True
    """Step 6: keep only the largest set of parts connected through touching convex hulls."""
    normalize: bool = True
    """Step 7: scale and centre into a cube of edge ``box_size``."""
    box_size: float = 10.0
    """Edge of the normalisation cube [unit]; App. B.1: 10."""
    subdivide: bool = True
    """Step 9: subdivide so that no edge is longer than ``max_edge``."""
    max_edge: float = 0.5
    """Longest edge after subdivision [unit, after normalisation]; App. B.1: 0.5."""


@dataclass(frozen=True, kw_only=True)
class CheckConfig:
    """The independent plan checker (exact mesh distances, no SDF)."""

    sample_edge: float = 0.2
    """Surface points of each part: its mesh's vertices after subdividing every triangle until
    no edge is longer than this [simulation unit]. Deterministic, and every point of the surface
    lies within sample_edge / sqrt(3) = 0.115 of a sample: four SDF cells (``SdfConfig.max_cell``),
    and on a part of 100 square units about 6,000 points where the simulator has about 800 contact
    points (``SimConfig.max_edge``). Half of it quadruples every check's exact queries."""
    motion_step: float = 0.005
    """Between two saved frames a moving part follows the straight line of its centre of mass
    and the slerp of its rotation; poses along it are checked so that no point moves more than
    this between two checked poses where a sample could reach its limit [simulation unit]. An
    SDF is 1-Lipschitz, so nothing between two checked poses exceeds them by more than half of
    it: the check's only allowance beyond the paper's threshold (``tolerance``)."""
    max_poses: int = 200_000
    """Rounds of measurement along one step at most [-] (each measures every point due, at its
    own pose); a step that needs more is reported as not checked (invalid), never passed
    unchecked."""

    @property
    def tolerance(self) -> float:
        """The sampling allowance added to the paper's threshold [simulation unit]: half of
        ``motion_step``."""
        return 0.5 * self.motion_step


@dataclass(frozen=True, kw_only=True)
class PlanConfig:
    """Everything a planner uses: simulation, SDF and search parameters."""

    sim: SimConfig = SimConfig()
    sdf: SdfConfig = SdfConfig()
    search: SearchConfig = SearchConfig()

    def to_dict(self) -> dict[str, Any]:
        return {"sim": config_to_dict(self.sim), "sdf": config_to_dict(self.sdf),
                "search": config_to_dict(self.search)}


class SequencePlanner(StrEnum):
    """Names of the sequence planners (paper §4.3 and §6.3)."""

    RANDOM = "random"
    """Baseline: try a random remaining part with an unlimited-depth search."""
    QUEUE = "queue"
    """Baseline: try parts in turn with an unlimited-depth search; a failure goes to the back."""
    PROG_QUEUE = "prog-queue"
    """The paper's: every part starts at BFS depth 1 and a failure returns at depth + 1."""


class QueueOrder(StrEnum):
    """Names of ``SequenceConfig.queue_order``: the order parts first enter the sequence queue."""

    VOLUME = "volume"
    """Smallest first (this project's default)."""
    SHUFFLED = "shuffled"
    """A random order drawn from the plan's generator, as the official code shuffles its queue."""


@dataclass(frozen=True, kw_only=True)
class SequenceConfig:
    """Disassembly sequence planning (paper §4.3, Algorithm 2)."""

    path_time: float = PAPER_PATH_TIME
    """Budget of one path search [s]; paper §6.3."""
    sequence_time: float = PAPER_SEQUENCE_TIME
    """Budget of the whole sequence [s]; paper §6.3."""
    keep_base: bool = True
    """The largest part (by volume) stays in place as the base, the frame the others come off;
    False lets every part move, so that any one part may be the one left."""
    queue_order: str = QueueOrder.VOLUME
    """The order parts first enter the queue (``QueueOrder``): 'volume', smallest first, or
    'shuffled', drawn from the plan's generator. The base, where one is kept, is the largest part
    either way."""
    batched_probe: bool = True
    """Probe every remaining part's depth-1 pushes in one batch of worlds (prog-queue), instead
    of one part after another; both find the same removable set."""
    max_group: int = 3
    """Largest connected group enumerated as one rigid body when no single part comes out
    (paper §6.4) [-], after the sets the blocking graph lets out, which have no size limit (at
    most one per part and force direction); 1 disables every group move."""
    max_groups: int = 24
    """Enumerated groups of one size tried at most, connected ones in the contact graph only [-]:
    the combinations grow as O(M^m)."""
    interlock: bool = False
    """When no pair comes out as one rigid body, try each connected pair as an interlocking move:
    a different action on each part, integrated together (paper §6.4, ``asmwarp.interlock``).
    Pairs only: the joint actions grow as 12^m (132 per node with rotation), so it is off by
    default: one pair's search costs about as much as 100 single-part searches."""
    interlock_time: float = PAPER_PATH_TIME
    """Budget of one pair's interlocking search [s]; its own, as it launches ~11x the worlds of a
    single-part search per node; the default is ``path_time``'s (the paper gives none)."""

    def __post_init__(self):
        if self.queue_order not in QueueOrder.values():
            raise ValueError(f"queue_order {self.queue_order!r}: use one of {', '.join(QueueOrder.values())}")


UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
"""The directions of the assembled frame that ``GravityConfig.up`` may name."""


@dataclass(frozen=True, kw_only=True)
class GravityConfig:
    """Gravity-aware sequences: the stability check of every step (ASAP, Tian et al., ICRA 2024).

    Path planning never uses any of this; it stays frictionless and gravity-free. Gravity is
    given in simulation units, as ASAP gives 9.8 in its beam kit's own units: every assembly is
    normalised to a ``SimConfig.box_size`` cube, so a 10-unit product falls as a 10-metre one
    would. Only whether a part falls matters, not how fast: a part that tips or slides keeps
    moving under any gravity, and one second of it moves a free part 4.9 units, far past
    ``fall_fraction`` of the box."""

    gravity: float = 9.8
    """Gravitational acceleration [unit/s^2]; ASAP's (0, 0, -9.8), along -``up``."""
    up: str = "+z"
    """The assembled frame's axis that points up when the product stands as assembled
    (``UP_AXES``); the identity ground pose stands it so."""
    duration: float = 1.0
    """Simulated time of one stability check [s]; ASAP's."""
    dt: float = 1.0e-3
    """Time step of the planner's stability checks [s]; ASAP's (BDF1)."""
    check_dt: float = 5.0e-4
    """Time step of the independent check's re-simulation [s]: finer than ``dt``, so that a plan
    that stands only by the planner's step size is caught."""
    friction: float = 0.5
    """Coulomb coefficient mu between parts and with the ground [-]; ASAP's."""
    friction_damping: float = 1.0e3
    """Tangential damping k_t of one contact [mass/s] (the law: -k_t v_t, capped at mu |f_n|):
    k_n * dt, so that a sticking contact resists sliding over one step as its normal stiffness
    resists sinking."""
    settle_time: float = 0.2
    """The first this many seconds only let the parts settle [s]: displacements count from where
    they are then, and contacts "at the start" are those just after. CAD draws parts a clearance
    above their seats (the generated dataset's parts sit about 1% of the box above theirs, ASAP's
    whole fall limit); in 0.2 s a part drops 0.2 unit, so one dropping that far and still moving
    has fallen, and one resting on its seat stands. ASAP judges from the pose as drawn: 0."""
    fall_fraction: float = 0.01
    """A part has fallen when any of its points moved more than this fraction of the box
    (``SimConfig.box_size``: 0.1 unit) [-]; ASAP's 0.2 units is about 1% of its beam kit."""
    contact_window: float = 0.05
    """The first and the last this many seconds of a check are where contacts are taken [s]: a
    part that touched a part (or the ground) in the first and not in the last has lost that
    contact, and one that touches nothing in the last is disconnected; both fell."""
    plan_fraction: float = 0.5
    """The planner's own fall limit as a fraction of the check's [-]: a stand the planner accepts
    moved at most half as far as the check allows, so that a part that drops right about the
    limit (a pin hanging a clearance above its seat) is not passed by one time step and failed by
    the other."""
    settle_to_plan: bool = True
    """The planner accepts a stand only if it also settled within the duration (every free part
    came to rest, ``rest_speed``), not merely stayed within the fall limit: a table top on two
    diagonal legs tips so slowly off its balance that one second of it may not reach the limit at
    one time step and pass it at another. The independent check keeps ASAP's rule alone."""
    rest_speed: float = 0.01
    """A check ends early once, after two contact windows, every free part's points have moved
    slower than this for a window [unit/s] and no faster at its end than at its start: they have
    settled (a part tipping off a balance is slow but speeding up)."""
    point_spacing: float = 0.5
    """Spacing of the stability check's contact points [unit]: each part's mesh subdivided to
    edges this long (the paper's ``SimConfig.max_edge``), so that two faces that meet where no
    vertex lies (beams crossing) still find their support."""
    max_grippers: int = 3
    """Grippers available [-]: one holds the moving part, the others hold placed parts; ASAP's."""
    exhaustive_stands: int = 4096
    """Most stands (held sets x ground poses) of one sub-assembly checked at once for the true
    least held set [-]; beyond it the held set grows greedily, ASAP's rule (the heaviest fallen
    part of each group of fallen parts that touch)."""
    stable_poses: int = 3
    """Ground poses tried per sub-assembly without a base part [-]: the assembled one (``up``)
    and the most probable resting poses of its convex hull (``trimesh.poses``); ASAP's 3."""

    def __post_init__(self):
        if self.up not in UP_AXES:
            raise ValueError(f"up {self.up!r}: use one of {', '.join(UP_AXES)}")
        if self.max_grippers < 1:
            raise ValueError(f"max_grippers must be at least 1 (the moving part's), got {self.max_grippers}")
        if not 0 < self.dt <= self.duration or not 0 < self.check_dt <= self.duration:
            raise ValueError(f"dt {self.dt} and check_dt {self.check_dt} must be positive and at most the duration "
                             f"{self.duration}")
        if not 0 < self.contact_window or self.settle_time < 0 or self.settle_time + 2 * self.contact_window > self.duration:
            raise ValueError(f"contact_window {self.contact_window} must be positive and settle_time {self.settle_time} "
                             f"at least 0, with two windows after it within the duration {self.duration}")


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Batched benchmark runs over a dataset (``asmwarp bench``, ``asmwarp report``)."""

    two_part_time: float = 300.0
    """Budget of a two-part assembly's path search [s]; paper §6.2."""
    rotational_time: float = 600.0
    """Budget of a rotational assembly's path search [s]; paper §6.2."""
    sequence_time: float = PAPER_SEQUENCE_TIME
    """Budget of a multi-part assembly's whole sequence [s]; paper §6.3."""
    path_time: float = PAPER_PATH_TIME
    """Budget of one path search inside a sequence [s]; paper §6.3."""
    medium_parts: int = 10
    """Smallest part count of a 'medium' multi-part assembly [-]; paper §6.3 (small is 3-9)."""
    large_parts: int = 50
    """Smallest part count of a 'large' multi-part assembly [-]; paper §6.3."""
    worker_retries: int = 1
    """Ray: times a task whose worker died is retried before it is recorded as an error [-]
    (the task's max_retries). Local runs re-run such a task once, alone in a fresh process, so
    that only the task that kills its worker is blamed."""
    ray_gpus_per_task: float = 1.0
    """GPUs a Ray task asks for when the device is CUDA [-]; a fraction packs several plans
    onto one card."""
    ray_local_cpus: int | None = None
    """CPUs of a local Ray instance [-]; None lets Ray use every core."""
    batched_searches: int = 64
    """The batched executor's live searches at most (``asmwarp.batched``) [-]: the assemblies
    whose worlds share one launch. Each holds as many worlds as it would alone, so the batch's
    capacity is this many times one search's cap."""
    batched_prepared: int = 2
    """Assemblies each of the batched executor's worker processes prepares ahead of the device [-]."""
    batched_shards: int | None = None
    """Device processes of the batched executor [-], each streaming its share of the tasks
    through its own batch with its share of the worker processes, so that the searches' host
    work (one Python thread per process) keeps pace with the GPU. None: ``batched.GPU_SHARDS`` on
    a GPU, 1 on the CPU (whose cores one process's batch already uses)."""
    batched_workers_per_core: float = 1.25
    """The batched executor's worker processes per host core when ``--workers`` is not given [-]:
    more workers than cores, since the device processes beside them mostly wait on the GPU
    (20 did better than 15 on 16 cores, benchmarks/RESULTS.md)."""
    batched_join: int = 8
    """Prepared assemblies the batched executor lets join a stepping batch at once [-]: each join
    merges the batch's models again."""
    budget_points: int = 50
    """Time budgets at which the success-against-budget plot is sampled [-]."""
    histogram_bins: int = 30
    """Bins of the time-per-part histogram [-]."""


def cpu_threads(configured: int) -> int:
    """Host threads for ``SimConfig.cpu_threads``: the value itself, or for 0 the cores this
    process may run on (its CPU affinity, which a batch scheduler or container may narrow)."""
    if configured < 0:
        raise ValueError(f"cpu_threads must be >= 0, got {configured}")
    if configured:
        return int(configured)
    from asmwarp.kernels.threads import host_cores  # plain os calls: importing it loads no Warp

    return host_cores()
