"""Host side of the simulator: an assembly turned into device data, and batched planning steps.

``Scene`` normalises an assembly into the simulation cube, builds contact points, mass
properties and SDF grids, and measures each pair's initial penetration (the adaptive threshold);
``prepare_scene`` is its host half, which a worker process can make (``ScenePrep``).
``BatchSim`` owns per-world state for up to ``capacity`` worlds and advances them one planning
step at a time through ``asmwarp.kernels.rollout``.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Sequence

import numpy as np
import trimesh
import warp as wp

import asmwarp.kernels
from asmwarp.assembly import Assembly, InputError
from asmwarp.config import SdfConfig, SimConfig, cpu_threads
from asmwarp.device_model import cluster_order, device_model, measure_rest, merge_models
from asmwarp.kernels.rollout import ROLLOUT_KERNELS, check_blocks_per_sm, check_lanes, rollout
from asmwarp.kernels.types import MAX_BODIES, PART_ABSENT, PART_FIXED, PART_MOVING, Data
from asmwarp.sdf import GridFit, SdfGrid, refined_part_sdf

TILE_LANES_CUDA = 256
"""Lanes per world on a GPU (warp-notes: one block of 256 threads per world)."""
TILE_LANES_BODIES = 64
"""Lanes per world of the coupled (several-body) kernel on a GPU: its per-lane accumulator is
``BODIES_ACC_LEN`` floats, and 64 lanes of it fit a block's 48 KB of shared memory."""
GPU_WORLDS = 1024
"""Default world cap of a search on a GPU: warp-notes' probe peaked at 1024-8192 worlds."""


def default_device() -> str:
    """'cuda' when a CUDA device is present, else 'cpu'."""
    return "cuda" if wp.is_cuda_available() else "cpu"


def resolve_device(arg: str | None) -> str:
    """A ``--device`` argument as a Warp device name: None gives ``default_device()``; a name
    Warp does not have raises InputError naming the flag."""
    if arg is None:
        return default_device()
    try:
        wp.get_device(arg)
    except Exception as exc:  # warp raises RuntimeError/ValueError for unknown devices
        raise InputError(f"--device {arg}", f"is not an available Warp device ({exc})") from exc
    return arg


def default_worlds(device: str, actions: int) -> int:
    """World cap of a search when none is configured (see ``SearchConfig.max_worlds``)."""
    return actions if wp.get_device(device).is_cpu else max(actions, GPU_WORLDS)


def lanes_for(device: str) -> int:
    """Tile width: 1 lane on the CPU (a launch is one thread there), 256 on a GPU."""
    return 1 if wp.get_device(device).is_cpu else TILE_LANES_CUDA


def cuda_modules() -> dict[str, tuple[wp.context.Module, int]]:
    """Every Warp module of ``asmwarp.kernels``, by name, with the block size a GPU launches it
    at: the tiled rollout kernels at their lane counts, every other kernel at Warp's default. A
    kernel is a module attribute, or a value of a module's dict of variants (one per grid
    storage type)."""

    modules = {}
    for info in pkgutil.iter_modules(asmwarp.kernels.__path__):
        source = importlib.import_module(f"asmwarp.kernels.{info.name}")
        for value in vars(source).values():
            for kernel in value.values() if isinstance(value, dict) else [value]:
                if isinstance(kernel, wp.Kernel):
                    modules[kernel.module.name] = (kernel.module, kernel.module.options["block_dim"])
    for (bodies, tiled, _grid, _blocks), kernel in ROLLOUT_KERNELS.items():
        lanes = (TILE_LANES_CUDA if bodies == 1 else TILE_LANES_BODIES) if tiled else kernel.module.options["block_dim"]
        modules[kernel.module.name] = (kernel.module, lanes)
    return modules


def compile_cuda(arch: int, use_ptx: bool, module_dir: str | Path | None = None) -> list[str]:
    """Compile every module of ``cuda_modules()`` ahead of time for CUDA architecture ``arch``
    (for example 90: sm_90), as PTX or as CUBIN, with Warp's NVRTC: no GPU or driver needed.
    ``module_dir=None`` writes into Warp's kernel cache (``WARP_CACHE_PATH``) under the names a
    launch looks up, so a GPU that later runs the same source loads instead of compiling (which
    form it looks for depends on its driver: ``benchmarks/precompile_cuda.py`` writes both); a
    folder puts each module in its own subfolder. Returns the module names."""
    modules = cuda_modules()
    for name, (module, lanes) in modules.items():
        saved = module.options["block_dim"]
        module.options["block_dim"] = lanes
        try:
            wp.compile_aot_module(module, arch=arch, use_ptx=use_ptx,
                                  module_dir=None if module_dir is None else Path(module_dir) / name)
        finally:
            module.options["block_dim"] = saved
    return list(modules)


@dataclass
class PartBody:
    """One part in simulation units."""

    id: str
    vertices: np.ndarray
    """(V, 3) mesh vertices, assembled pose [unit]."""
    faces: np.ndarray
    """(F, 3) int."""
    points: np.ndarray
    """(N, 3) contact points (vertices after subdividing to max_edge) [unit]."""
    mass: float
    """[mass]."""
    com: np.ndarray
    """(3,) centre of mass [unit]."""
    inertia: np.ndarray
    """(3, 3) inertia about com [mass unit^2]."""
    sdf: SdfGrid
    sdf_fit: GridFit
    """The grid's refinement and its error where other parts' contacts read it."""

    @functools.cached_property
    def hull_vertices(self) -> np.ndarray:
        """(H, 3) vertices of the convex hull of ``vertices`` [unit]: the hull of several parts is
        the hull of theirs, far fewer points to hull again for every moving set of a sequence.
        (The loader refuses flat parts, so every part has a 3-D hull.)"""
        from scipy.spatial import ConvexHull

        return np.asarray(self.vertices[ConvexHull(self.vertices).vertices], float)


def mass_properties(mesh: trimesh.Trimesh, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia about it; an open mesh uses its convex hull."""
    body = mesh if mesh.is_volume else mesh.convex_hull
    props = trimesh.Trimesh(body.vertices, body.faces, process=False)
    props.density = density
    return float(props.mass), np.asarray(props.center_mass, float), np.asarray(props.moment_inertia, float)


def combine_bodies(parts: list[PartBody]) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia (parallel axis) of parts moving as one rigid body."""
    mass = sum(p.mass for p in parts)
    com = sum(p.mass * p.com for p in parts) / mass
    inertia = np.zeros((3, 3))
    for p in parts:
        d = p.com - com
        inertia += p.inertia + p.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


@dataclass
class ScenePrep:
    """The host half of a ``Scene`` (``prepare_scene``): everything but the SDF grids and the
    device data, picklable, so that a worker process can make it while the device is busy."""

    assembly: Assembly
    sim: SimConfig
    center: np.ndarray
    """(3,) input-frame point mapped to the simulation origin [input unit]."""
    scale: float
    """Simulation units per input unit."""
    meshes: list[tuple[np.ndarray, np.ndarray]]
    """Per part, (V, 3) vertices [unit] and (F, 3) faces in simulation units."""
    points: list[np.ndarray]
    """Per part, its (N_i, 3) contact points [unit] (``contact_points``)."""
    mass: list[tuple[float, np.ndarray, np.ndarray]]
    """Per part, its mass, (3,) centre of mass [unit] and (3, 3) inertia (``mass_properties``)."""
    prep_s: float
    """Seconds it took."""


def prepare_scene(assembly: Assembly, sim: SimConfig = SimConfig()) -> ScenePrep:
    """Normalise an assembly into the simulation cube, sample its contact points and compute its
    parts' mass properties: ``Scene.build``'s host work before the grids."""
    t0 = time.perf_counter()
    lo, hi = assembly.bounds()
    center = 0.5 * (lo + hi)
    scale = sim.box_size / float(np.max(hi - lo))
    meshes = [((np.asarray(p.mesh.vertices, float) - center) * scale, np.asarray(p.mesh.faces, np.int64))
              for p in assembly.parts]
    mass = [mass_properties(trimesh.Trimesh(v, f, process=False), sim.density) for v, f in meshes]
    return ScenePrep(assembly, sim, center, scale, meshes, contact_points(meshes, sim), mass,
                     time.perf_counter() - t0)


def _part_bodies(prep: ScenePrep, owner: np.ndarray, sdf: SdfConfig, *, device: str, use_cache: bool,
                 threads: int) -> tuple[list[PartBody], int, float]:
    """Each part's body in simulation units: mass properties, its SDF grid (refined until it
    reads the other parts' contact points closely enough; cached) and its contact points in
    cluster order. Returns (bodies, SDF cache hits, seconds spent on the grids)."""
    every_point = np.concatenate(prep.points)
    bodies = []
    hits, t_sdf = 0, 0.0
    for p, (part, (v, f), points, (mass, com, inertia)) in enumerate(
            zip(prep.assembly.parts, prep.meshes, prep.points, prep.mass, strict=True)):
        ts = time.perf_counter()
        grid, hit, fit = refined_part_sdf(v, f, every_point[owner != p], sdf, device=device, use_cache=use_cache,
                                          threads=threads)
        t_sdf += time.perf_counter() - ts
        hits += int(hit)
        points = points[cluster_order(points, prep.sim.cluster_points)]
        bodies.append(PartBody(part.id, v, f, points, mass, com, inertia, grid, fit))
    return bodies, hits, t_sdf


@dataclass
class Scene:
    """An assembly in simulation units with its device Model. Build with ``Scene.build``."""

    assembly: Assembly
    sim: SimConfig
    sdf_config: SdfConfig
    device: str
    center: np.ndarray
    """(3,) input-frame point mapped to the simulation origin [input unit]."""
    scale: float
    """Simulation units per input unit."""
    bodies: list[PartBody]
    model: object
    """asmwarp.kernels.types.Model."""
    initial_penetration: np.ndarray
    """(nparts, nparts) symmetric SDF penetration in the assembled pose [unit]."""
    timings: dict = field(default_factory=dict)
    """Seconds spent in each build stage, and SDF cache hits."""

    @property
    def nparts(self) -> int:
        return len(self.bodies)

    @property
    def part_ids(self) -> list[str]:
        return [b.id for b in self.bodies]

    def body(self, moving) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass, centre of mass and inertia of a moving set, with ``SimConfig.body_mass`` applied."""
        mass, com, inertia = combine_bodies([self.bodies[i] for i in sorted(moving)])
        if self.sim.body_mass is not None:
            inertia = inertia * (self.sim.body_mass / mass)
            mass = self.sim.body_mass
        return mass, com, inertia

    def threshold(self, moving: int, fixed: int) -> float:
        """Adaptive collision threshold of a pair [unit]: max(initial penetration, 0) + margin."""
        return float(max(self.initial_penetration[moving, fixed], 0.0) + self.sim.collision_margin)

    def to_input(self, matrix_sim: np.ndarray) -> np.ndarray:
        """Convert (..., 4, 4) rigid transforms from simulation to input coordinates."""
        s = np.eye(4)
        s[:3, :3] *= self.scale
        s[:3, 3] = -self.scale * self.center
        return np.linalg.inv(s) @ matrix_sim @ s

    @classmethod
    def build(cls, assembly: Assembly, *, sim: SimConfig = SimConfig(), sdf: SdfConfig = SdfConfig(),
              device: str | None = None, use_cache: bool = True) -> "Scene":
        """Normalise, subdivide, build SDFs (cached) and measure initial penetrations."""
        return cls.finish(prepare_scene(assembly, sim), sdf=sdf, device=device, use_cache=use_cache)

    @classmethod
    def finish(cls, prep: ScenePrep, *, sdf: SdfConfig = SdfConfig(), device: str | None = None,
               use_cache: bool = True) -> "Scene":
        """The scene of a prepared assembly (``prepare_scene``): its SDF grids (from the cache,
        else built on ``device``), its device model and its pairs' penetrations at rest."""
        device = device or default_device()
        sim = prep.sim
        threads = cpu_threads(sim.cpu_threads)  # the SDF builds share the planning step's cores
        t0 = time.perf_counter()
        # the part owning each contact point (clustering below reorders within a part only)
        owner = np.repeat(np.arange(len(prep.points), dtype=np.int32), [len(q) for q in prep.points])
        bodies, hits, t_sdf = _part_bodies(prep, owner, sdf, device=device, use_cache=use_cache, threads=threads)
        model = device_model(bodies, sim, device)
        initial = measure_rest(model, owner, sim)
        timings = {"build_s": prep.prep_s + time.perf_counter() - t0, "sdf_s": t_sdf, "sdf_cache_hits": hits}
        return cls(prep.assembly, sim, sdf, device, prep.center, prep.scale, bodies, model, initial, timings)


def contact_points(meshes: list[tuple[np.ndarray, np.ndarray]], sim: SimConfig) -> list[np.ndarray]:
    """Each part's contact points [unit] from its (vertices (V, 3) [unit], faces (F, 3)): the
    vertices after subdividing to ``sim.max_edge``, and where a face of that mesh comes within
    ``sim.contact_band`` of another part, the vertices of it subdivided to ``sim.contact_edge``.
    Points that far apart let an edge of the other part cross between them unseen; where parts
    meet, the denser points see what the strict check sees. Nearness is measured between the
    coarse vertices, which lie within ``max_edge`` of every point of their faces, so the band is
    widened by that much. Returns one (N_i, 3) array per part, unique rows."""
    from scipy.spatial import cKDTree

    coarse = [trimesh.remesh.subdivide_to_size(v, f, max_edge=sim.max_edge) for v, f in meshes]
    fine = sim.contact_edge < sim.max_edge
    reach = sim.contact_band + sim.max_edge
    trees = [cKDTree(v) for v, _ in coarse] if fine else []
    boxes = [(v.min(axis=0) - reach, v.max(axis=0) + reach) for v, _ in coarse]
    out = []
    for p, (v, f) in enumerate(coarse):
        near = np.zeros(len(v), bool)
        for q, tree in enumerate(trees):
            if q == p:
                continue
            lo, hi = boxes[q]
            inside = np.nonzero(np.all((v >= lo) & (v <= hi), axis=1))[0]
            if len(inside):
                d, _ = tree.query(v[inside], distance_upper_bound=reach)
                near[inside[np.isfinite(d)]] = True
        faces = f[near[f].any(axis=1)]
        points = [v]
        if len(faces):
            points.append(trimesh.remesh.subdivide_to_size(v, faces, max_edge=sim.contact_edge)[0])
        out.append(np.unique(np.round(np.concatenate(points), 9), axis=0))
    return out


@dataclass
class StepResult:
    """Per-world summaries after one planning step (numpy, first ``nworld`` rows)."""

    pos: np.ndarray
    """(W, 3) centre-of-mass displacement [unit]; (W, B, 3) with B > 1 bodies per world."""
    rot: np.ndarray
    """(W, 4) rotation quaternion, xyzw; (W, B, 4) with B > 1 bodies per world."""
    part_pen: np.ndarray
    """(W, ncol) deepest penetration per non-moving part of the world's scene (column p: its
    part p; ncol: the most parts of a scene of the batch) during the step [unit]."""
    part_excess: np.ndarray
    """(W, ncol) deepest penetration of a point beyond its limit [unit]; > 0 means touching."""
    contact_count: np.ndarray
    """(W,) contacts exerting force at the last substep."""
    traj_pos: np.ndarray
    """(W, K, 3) centre-of-mass displacement [unit] after substeps k * substeps / K, k = 1..K
    (K = ``SimConfig.saved_states``); (W, B, K, 3) with B > 1 bodies per world. The last state
    is ``pos``."""
    traj_rot: np.ndarray
    """(W, K, 4) rotation quaternion, xyzw, at the same substeps; (W, B, K, 4) with B > 1."""
    traj_excess: np.ndarray
    """(W, K) deepest excess of a point over its limit [unit] in the substeps that end at each
    saved state (``Data.traj_excess``)."""

    def row(self, world: int) -> "StepResult":
        """World ``world``'s summaries alone, as the one world (index 0) of a StepResult."""
        return StepResult(**{f.name: getattr(self, f.name)[world:world + 1] for f in fields(self)})

    def kept_states(self, world: int, limit: float) -> int:
        """How many of world ``world``'s K saved states a planner may keep: those before the
        first whose substeps let some point sink more than ``limit`` [unit] beyond its limit
        (an impact's overshoot), K if none did."""
        over = np.nonzero(self.traj_excess[world] > limit)[0]
        return int(over[0]) if len(over) else self.traj_excess.shape[1]


@dataclass(frozen=True)
class BodySpec:
    """A moving body of a world: its parts, its state and the action that pushes it."""

    moving: tuple[int, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Centre-of-mass displacement [unit]."""
    rot: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Quaternion xyzw."""
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Linear acceleration the action gives the centre of mass [unit/s^2], world frame (the
    official code's semantics: the kernel applies mass x this, so it moves any body alike)."""
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Angular acceleration the action gives the body [rad/s^2], world frame (the kernel applies
    the torque I_world x this about the centre of mass)."""


@dataclass(frozen=True)
class WorldSpec(BodySpec):
    """One world: its first moving body (the inherited fields), the parts that are gone, and
    any further moving bodies (interlocking, paper §6.4)."""

    absent: tuple[int, ...] = ()
    others: tuple[BodySpec, ...] = ()
    """Further moving bodies, each pushed by its own action and in contact with the first; the
    world needs a ``BatchSim`` with ``bodies`` > ``len(others)``."""
    scene: int = 0
    """Index of the world's scene among the ``BatchSim``'s; part indices are that scene's."""

    def bodies(self) -> tuple[BodySpec, ...]:
        """Every moving body of the world, the first one first."""
        return (BodySpec(self.moving, self.pos, self.rot, self.force, self.torque),) + self.others


class BatchSim:
    """Up to ``capacity`` worlds of one scene, or of several (``WorldSpec.scene`` says whose),
    advanced together one planning step at a time.

    Device arrays are allocated once; ``load`` uploads the worlds' specs and ``step`` runs one
    fused launch and reads back only per-world summaries and the saved states of the step.
    Several scenes share one model (``merge_models``): a world visits only its own scene's
    parts, so it steps as it would alone, bit for bit on the CPU.
    """

    def __init__(self, scene: Scene | Sequence[Scene], capacity: int, *, rotation: bool, bodies: int = 1,
                 lanes: int | None = None):
        """``scene``: a scene, or several that share one ``SimConfig`` and device (their
        models are merged here, once). ``lanes``: threads per world (the tile's block size); None picks the device's default
        (``lanes_for``; at most ``TILE_LANES_BODIES`` for coupled bodies). It changes only the
        order of the per-world sums: rounding, which stiff contact amplifies (its size:
        ``benchmarks/RESULTS.md``); it must be at most the cluster width
        (``SimConfig.cluster_points``) or a multiple of it, and at most ``MAX_LANES`` (``check_lanes``)."""

        if bodies not in (1, MAX_BODIES):
            raise ValueError(f"{bodies} moving bodies per world; the simulator takes 1 or {MAX_BODIES}")
        scenes = [scene] if isinstance(scene, Scene) else list(scene)
        scene = self.scene = scenes[0]
        self.columns = max(s.nparts for s in scenes)
        """Parts of the largest scene the worlds' per-part arrays have room for."""
        self.set_scenes(scenes)
        self.capacity = int(capacity)
        self.rotation = bool(rotation)
        self.bodies = int(bodies)
        # the coupled kernel's accumulator is BODIES_ACC_LEN floats per lane, too many for 256 lanes
        # of shared memory, so its worlds get fewer lanes on a GPU
        if lanes is None:
            lanes = lanes_for(scene.device) if bodies == 1 else min(lanes_for(scene.device), TILE_LANES_BODIES)
        check_lanes(lanes, scene.model.cluster_width)
        check_blocks_per_sm(scene.sim.cuda_blocks_per_sm)
        self.lanes = int(lanes)
        self.threads = cpu_threads(scene.sim.cpu_threads)
        """Host threads of a CPU step (``SimConfig.cpu_threads`` resolved)."""
        self._codes = (int(PART_ABSENT), int(PART_FIXED), int(PART_MOVING))
        d, w, wb, n = scene.device, self.capacity, self.capacity * self.bodies, self.columns
        self.data = Data(
            nworld=0,
            part_state=wp.zeros((w, n), dtype=int, device=d),
            part_first=wp.zeros(w, dtype=int, device=d),
            part_count=wp.zeros(w, dtype=int, device=d),
            com=wp.zeros(wb, dtype=wp.vec3, device=d),
            mass=wp.ones(wb, dtype=float, device=d),
            inertia=wp.zeros(wb, dtype=wp.mat33, device=d),
            pos=wp.zeros(wb, dtype=wp.vec3, device=d),
            rot=wp.zeros(wb, dtype=wp.quat, device=d),
            lin_vel=wp.zeros(wb, dtype=wp.vec3, device=d),
            ang_vel=wp.zeros(wb, dtype=wp.vec3, device=d),
            force=wp.zeros(wb, dtype=wp.vec3, device=d),
            torque=wp.zeros(wb, dtype=wp.vec3, device=d),
            part_pen=wp.zeros((w, n), dtype=float, device=d),
            part_excess=wp.zeros((w, n), dtype=float, device=d),
            contact_count=wp.zeros(w, dtype=int, device=d),
            traj_pos=wp.zeros((wb, scene.sim.saved_states), dtype=wp.vec3, device=d),
            traj_rot=wp.zeros((wb, scene.sim.saved_states), dtype=wp.quat, device=d),
            traj_excess=wp.zeros((w, scene.sim.saved_states), dtype=float, device=d),
            bodies=self.bodies,
        )
        self.steps_run = 0
        """Planning steps simulated, summed over worlds."""

    def set_scenes(self, scenes: Sequence[Scene]) -> None:
        """Step the worlds of ``scenes`` from now on (``WorldSpec.scene`` indexes them), keeping
        the worlds' arrays: the scenes must share the first scene's ``SimConfig`` and device and
        have at most ``columns`` parts. Their models are merged (``merge_models``) once here."""
        scenes = list(scenes)
        if any(s.sim != self.scene.sim or s.device != self.scene.device for s in scenes):
            raise ValueError("scenes stepped together must share their SimConfig and device")
        if max(s.nparts for s in scenes) > self.columns:
            raise ValueError(f"a scene of {max(s.nparts for s in scenes)} parts; these worlds have room for {self.columns}")
        self.scenes, self.scene = scenes, scenes[0]
        self.model = scenes[0].model if len(scenes) == 1 else merge_models([s.model for s in scenes])
        """The device model of every scene: scene i's parts from ``scene_first[i]``."""
        self.scene_first = np.cumsum([0] + [s.nparts for s in scenes])[:-1].astype(np.int32)
        self._body_cache: dict[tuple, tuple[float, np.ndarray, np.ndarray]] = {}

    def body(self, moving: tuple[int, ...], scene: int = 0) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass, centre of mass and inertia of a moving set of scene ``scene`` (cached)."""
        key = (scene, tuple(sorted(moving)))
        if key not in self._body_cache:
            self._body_cache[key] = self.scenes[scene].body(key[1])
        return self._body_cache[key]

    def load(self, worlds: list[WorldSpec]) -> None:
        """Set the first ``len(worlds)`` worlds; velocities start at zero. A body slot that a
        world leaves empty gets unit mass and inertia and no parts, so it stays at rest."""
        if len(worlds) > self.capacity:
            raise ValueError(f"{len(worlds)} worlds exceed the capacity of {self.capacity}")
        absent, fixed, moving_code = self._codes
        w, nb = len(worlds), self.bodies
        slots = w * nb  # only the loaded worlds' rows are written: the kernels read no others
        state = np.full((w, self.data.part_state.shape[1]), absent, np.int32)
        first = np.zeros(w, np.int32)
        count = np.zeros(w, np.int32)
        com = np.zeros((slots, 3), np.float32)
        mass = np.ones(slots, np.float32)
        inertia = np.tile(np.eye(3, dtype=np.float32), (slots, 1, 1))
        pos = np.zeros((slots, 3), np.float32)
        rot = np.tile(np.array([0, 0, 0, 1], np.float32), (slots, 1))
        force = np.zeros((slots, 3), np.float32)
        torque = np.zeros((slots, 3), np.float32)
        for k, spec in enumerate(worlds):
            bodies = spec.bodies()
            if len(bodies) > nb:
                raise ValueError(f"world {k} has {len(bodies)} moving bodies; this simulator takes {nb}")
            first[k], count[k] = self.scene_first[spec.scene], self.scenes[spec.scene].nparts
            state[k, :count[k]] = fixed
            state[k, list(spec.absent)] = absent
            for b, body in enumerate(bodies):
                j = k * nb + b
                state[k, list(body.moving)] = moving_code + b
                mass[j], com[j], inertia[j] = self.body(body.moving, spec.scene)
                pos[j], rot[j], force[j], torque[j] = body.pos, body.rot, body.force, body.torque
        d = self.data
        d.nworld = w
        for name, host in (("part_state", state), ("part_first", first), ("part_count", count), ("com", com),
                           ("mass", mass), ("inertia", inertia), ("pos", pos), ("rot", rot), ("force", force),
                           ("torque", torque)):
            _upload(getattr(d, name), host)

    def advance(self) -> None:
        """One planning step of the loaded worlds from their current velocities, left on the
        device (no host sync on a GPU, nothing read back): ``step`` without its summary."""

        d, cfg = self.data, self.scene.sim
        if d.nworld == 0:
            raise RuntimeError("no worlds loaded")
        rollout(self.model, d, kn=cfg.contact_stiffness, kd=cfg.contact_damping, dt=cfg.dt,
                nsubstep=cfg.substeps, rotation=self.rotation, block_dim=self.lanes, threads=self.threads,
                blocks_per_sm=cfg.cuda_blocks_per_sm)
        self.steps_run += d.nworld

    def step(self, *, zero_velocity: bool = True) -> StepResult:
        """One planning step of the loaded worlds. Velocities are zeroed first (quasi-static
        pushes, as the paper's code) unless ``zero_velocity`` is False."""
        d = self.data
        if zero_velocity:
            d.lin_vel.zero_()
            d.ang_vel.zero_()
        self.advance()
        w, nb = d.nworld, self.bodies
        lead = (w,) if nb == 1 else (w, nb)
        k = d.traj_pos.shape[1]
        return StepResult(
            pos=d.pos.numpy()[: w * nb].astype(np.float64).reshape(lead + (3,)),
            rot=d.rot.numpy()[: w * nb].astype(np.float64).reshape(lead + (4,)),
            part_pen=d.part_pen.numpy()[:w].astype(np.float64),
            part_excess=d.part_excess.numpy()[:w].astype(np.float64),
            contact_count=d.contact_count.numpy()[:w].copy(),
            traj_pos=d.traj_pos.numpy()[: w * nb].astype(np.float64).reshape(lead + (k, 3)),
            traj_rot=d.traj_rot.numpy()[: w * nb].astype(np.float64).reshape(lead + (k, 4)),
            traj_excess=d.traj_excess.numpy()[:w].astype(np.float64),
        )


def _upload(dest: wp.array, host: np.ndarray) -> None:
    """Write ``host`` (rows of ``dest``'s elements: a (n, 3) array for a vec3 array) into the first
    ``len(host)`` rows of the device array ``dest``."""
    if len(host):
        wp.copy(dest, wp.array(host, dtype=dest.dtype, device="cpu"), count=len(host) * int(np.prod(dest.shape[1:])))


def pose_matrix(com: np.ndarray, pos: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a body state: x -> com + pos + R (x - com)."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(quat_xyzw).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = com + pos - r @ com
    return m
