"""The generated dataset's parameters and recipes: ``DatasetConfig`` (the ranges every family
draws from) and one recipe per family, which draws a ``asmwarp.fixtures`` builder's arguments
(``RECIPES``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from asmwarp import fixtures as fx
from asmwarp.assembly import Assembly
from asmwarp.config import PrepareConfig, SimConfig


@dataclass(frozen=True, kw_only=True)
class DatasetConfig:
    """Ranges of the random parameters, and the pre-processing of every item.

    A range ``(lo, hi)`` is drawn uniformly (integers: inclusive). Builder lengths ("builder
    unit") are in the builder's frame, before normalisation scales the item by ``box_size`` over
    its largest extent (about 1 to 2.5; shapes are drawn to fill the builders' 10-unit cube, which
    keeps subdivision light). Defaults keep every builder inside its documented limits.
    """

    box_size: float = PrepareConfig.box_size
    """Edge of the cube every item is normalised into [unit]; paper App. B.1 step 7."""
    max_edge: float = PrepareConfig.max_edge
    """Longest mesh edge after subdivision [unit]; paper App. B.1 step 9."""
    max_overlap: float = SimConfig.collision_margin
    """Deepest allowed common volume of two parts [unit]: App. B.1's adaptive threshold,
    max(initial penetration, 0) + collision margin, at zero initial penetration."""
    clearance: tuple[float, float] = (0.04, 0.1)
    """Gap between mating surfaces as written [unit] (within ``CLEARANCE_TOLERANCE``; builders
    with a lower cap get at most that); the SDF simulator needs it above its 0.01 collision
    margin."""
    rotate_two_part: bool = True
    """Rotate two-part items by a uniformly random rotation (paper Table 2, bottom row)."""
    rotate_rotational: bool = False
    """Rotate rotational items likewise (the paper's rotational set is not rotated)."""
    rotate_multi_part: bool = False
    """Rotate multi-part items likewise (the paper's multi-part set is not rotated)."""

    peg_radius: tuple[float, float] = (0.6, 1.5)
    """Peg radius of ``peg`` and ``keyed-peg`` [builder unit]."""
    hole_depth: tuple[float, float] = (1.5, 4.0)
    """Depth of their holes [builder unit]."""
    key_width: tuple[float, float] = (0.3, 0.6)
    """Key width of ``keyed-peg`` [fraction of the peg radius]."""
    key_depth: tuple[float, float] = (0.2, 0.5)
    """How far the key stands out [fraction of the peg radius]."""
    shaft_tilt_deg: tuple[float, float] = (0.0, 45.0)
    """Tilt of ``washer``'s shaft from vertical [degree]; paper Fig. 2."""
    shell_radius: tuple[float, float] = (1.5, 3.0)
    """Circumradius of the inner cup of ``shells`` [builder unit]."""
    shell_height: tuple[float, float] = (2.0, 5.0)
    """Height of the inner cup [builder unit]."""
    shell_wall: tuple[float, float] = (0.12, 0.22)
    """Wall thickness of the cups [fraction of the shell radius]."""
    shell_sides: tuple[int, ...] = (3, 4, 6, 8, fx.CIRCLE_SEGMENTS)
    """Sides of the cups' cross-section, one drawn [-]."""
    dovetail_width: tuple[float, float] = (1.5, 3.0)
    """Width of the tail at the base's face [builder unit]."""
    dovetail_depth: tuple[float, float] = (0.6, 1.5)
    """Depth of the tail [builder unit]."""
    dovetail_angle_deg: tuple[float, float] = (10.0, 30.0)
    """Flank angle of the tail [degree]."""
    dovetail_length: tuple[float, float] = (3.0, 7.0)
    """Length of the slider [builder unit]."""

    thread_radius: tuple[float, float] = (1.2, 2.2)
    """Mean radius of a V-threaded bolt [builder unit]."""
    thread_depth: tuple[float, float] = (0.12, 0.25)
    """Half the height of the thread's V (its amplitude) [builder unit]."""
    thread_pitch: tuple[float, float] = (0.4, 0.9)
    """Lead of the thread: rise per turn [builder unit]."""
    thread_starts: tuple[int, int] = (1, 2)
    """Starts of the thread [-]."""
    thread_turns: tuple[float, float] = (2.0, 4.0)
    """Turns the nut makes to come off [-]."""
    thread_points_per_start: int = 24
    """Cross-section vertices per thread start [-] (the V needs more than a lobe)."""
    lobed_radius: tuple[float, float] = (1.2, 2.0)
    """Mean radius of a lobed bolt [builder unit]."""
    lobed_lobes: tuple[int, int] = (2, 5)
    """Lobes of its cross-section [-]."""
    lobed_depth: tuple[float, float] = (0.1, 0.3)
    """Lobe amplitude [fraction of the radius] (the builder needs < 0.5)."""
    lobed_pitch: tuple[float, float] = (1.0, 2.5)
    """Rise per turn [builder unit]."""
    lobed_turns: tuple[float, float] = (1.0, 2.5)
    """Turns the nut makes to come off [-]."""
    lobe_points: int = 12
    """Cross-section vertices per lobe [-]."""
    nut_height: tuple[float, float] = (0.8, 1.5)
    """Nut thickness of the screws [builder unit] (at most the travel)."""
    left_handed_fraction: float = 0.2
    """Share of left-handed screws and twisted puzzles [-]."""
    twisted_radius: tuple[float, float] = (1.2, 1.8)
    """Mean radius of the twisted bar of ``puzzle-twisted`` [builder unit]."""
    twisted_lobes: tuple[int, int] = (3, 4)
    """Lobes of its cross-section [-]."""
    twisted_depth: tuple[float, float] = (0.3, 0.45)
    """Lobe amplitude [fraction of the radius]."""
    twisted_pitch: tuple[float, float] = (6.0, 12.0)
    """Length over which the bar turns once [builder unit]."""
    twisted_travel: tuple[float, float] = (2.5, 4.5)
    """Length of the twisted part of the bar, the block's travel [builder unit]."""
    twisted_block_sides: int = 4
    """Sides of the block on the twisted bar [-]: a square."""
    screw_gap_checks: int = 2
    """Points inside each edge of a nut's hole polygon where the 3D gap is enforced [-]
    (``bolt_and_nut``'s ``gap_checks``): the gap is measured and corrected anyway, this keeps
    it even round the thread (the default 1 leaves dips of 10-20 %)."""
    twist_divisions: int = 30
    """Fewest layers per turn of a twisted extrusion [-] (the fixture's default)."""
    twist_layer: float = 0.1
    """Thickest layer of a twisted extrusion [builder unit]; with a long pitch, layers of a
    thirtieth of a turn would make coarse facets."""
    twist_step: float = 0.3
    """Longest arc a cross-section vertex turns through from one layer to the next [builder
    unit]; coarser facets narrow the gap of a wide screw."""
    lock_angle_deg: tuple[float, float] = (45.0, 90.0)
    """How far the twist lock's bit is turned from its slot [degree], either way."""
    lock_bit_length: tuple[float, float] = (2.5, 4.5)
    """Length of the bit [builder unit]."""
    lock_bit_width: tuple[float, float] = (0.7, 1.4)
    """Width of the bit and diameter of the key's shaft [builder unit]."""
    lock_bit_height: tuple[float, float] = (0.4, 0.8)
    """Thickness of the bit [builder unit]."""
    lock_plate: tuple[float, float] = (0.4, 0.9)
    """Thickness of the slotted plate [builder unit]."""
    ring_bend_radius: tuple[float, float] = (2.5, 3.5)
    """Radius of the curved tube's centre line [builder unit]."""
    ring_tube_radius: tuple[float, float] = (0.3, 0.5)
    """Radius of the tube [builder unit]."""
    ring_arc_deg: tuple[float, float] = (100.0, 180.0)
    """Angle the tube turns through [degree]."""
    ring_width: tuple[float, float] = (0.4, 0.8)
    """Length of the ring along its axis [builder unit]."""
    ring_thickness: tuple[float, float] = (0.3, 0.5)
    """Wall thickness of the ring [builder unit]."""
    ring_at: tuple[float, float] = (0.45, 0.6)
    """Where the ring sits along the tube [fraction of the arc]."""

    small_parts: tuple[int, int] = (3, 9)
    """Part count of the ``small`` class [-]; paper §6.3."""
    medium_parts: tuple[int, int] = (10, 49)
    """Part count of the ``medium`` class [-]; paper §6.3."""
    large_parts: tuple[int, int] = (50, 80)
    """Part count of the ``large`` class [-]; paper §6.3 (50+; the paper's reach 235)."""
    fill: tuple[float, float] = (0.8, 0.95)
    """Peg boards and flanges take this fraction of the largest size that fits the builders' cube [-]."""



# ----------------------------------------------------------------------------------------------
# recipes: one per family, drawing a builder's arguments
# ----------------------------------------------------------------------------------------------


Draw = Callable[[np.random.Generator, DatasetConfig, tuple[int, int]], dict]
"""(rng, config, part-count range of the size class) -> the builder's keyword arguments."""


def _uncapped(params: dict) -> float:
    return math.inf


@dataclass(frozen=True)
class Recipe:
    """One family of a category: the fixture builder it calls and how its arguments are drawn."""

    category: str
    family: str
    builder: Callable[..., Assembly]
    draw: Draw
    cap: Callable[[dict], float] = _uncapped
    """The builder's largest clearance for the drawn arguments [builder unit]."""

    @property
    def label(self) -> str:
        """The folder-name label: the category, and the family when it differs."""
        return self.category if self.family == self.category else f"{self.category}-{self.family}"


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1], endpoint=True))


def _clearance(rng: np.random.Generator, config: DatasetConfig) -> float:
    """The gap wanted in the written item; ``build_item`` turns it into builder units."""
    return _uniform(rng, config.clearance)


def _twist_divisions(pitch: float, reach: float, config: DatasetConfig) -> int:
    """Layers per turn of a twisted extrusion of pitch ``pitch`` whose outermost vertex is at
    ``reach`` from the axis [-]."""
    return max(config.twist_divisions, math.ceil(pitch / config.twist_layer),
               math.ceil(2 * math.pi * reach / config.twist_step))


def _right_handed(rng: np.random.Generator, config: DatasetConfig) -> bool:
    return bool(rng.random() >= config.left_handed_fraction)


def _draw_peg(rng, config, parts):
    return {"clearance": _clearance(rng, config), "peg_radius": _uniform(rng, config.peg_radius),
            "depth": _uniform(rng, config.hole_depth)}


def _draw_keyed_peg(rng, config, parts):
    args = _draw_peg(rng, config, parts)
    r = args["peg_radius"]
    return {**args, "key_width": r * _uniform(rng, config.key_width), "key_depth": r * _uniform(rng, config.key_depth)}


def _draw_washer(rng, config, parts):
    return {"tilt_deg": _uniform(rng, config.shaft_tilt_deg), "clearance": _clearance(rng, config)}


def _draw_slider(rng, config, parts):
    return {"clearance": _clearance(rng, config)}


def _draw_shells(rng, config, parts):
    radius = _uniform(rng, config.shell_radius)
    return {"clearance": _clearance(rng, config), "radius": radius, "height": _uniform(rng, config.shell_height),
            "wall": radius * _uniform(rng, config.shell_wall), "sides": int(rng.choice(config.shell_sides))}


def _draw_dovetail(rng, config, parts):
    return {"clearance": _clearance(rng, config), "width": _uniform(rng, config.dovetail_width),
            "depth": _uniform(rng, config.dovetail_depth), "angle_deg": _uniform(rng, config.dovetail_angle_deg),
            "length": _uniform(rng, config.dovetail_length)}


def _screw(rng, config, *, profile, lobes, radius, depth, pitch, travel, points, nut_sides=6):
    """``bolt_and_nut`` arguments; the nut is at most as thick as the travel."""
    divisions = _twist_divisions(pitch, radius + depth, config)
    # a whole number of layers: the builder rounds the shaft to layers, and the nut's travel
    # must still take it past the shaft's end
    layer = pitch / divisions
    travel = max(1, round(travel / layer)) * layer
    return {"clearance": _clearance(rng, config), "profile": profile, "lobes": lobes, "radius": radius,
            "lobe_depth": depth, "pitch": pitch, "turns": travel / pitch,
            "nut_height": min(_uniform(rng, config.nut_height), travel), "contour_points": points,
            "divisions_per_turn": divisions, "right_handed": _right_handed(rng, config),
            "nut_sides": nut_sides, "gap_checks": config.screw_gap_checks}


def _draw_thread(rng, config, parts):
    starts, pitch = _integer(rng, config.thread_starts), _uniform(rng, config.thread_pitch)
    return _screw(rng, config, profile="triangle", lobes=starts, radius=_uniform(rng, config.thread_radius),
                  depth=_uniform(rng, config.thread_depth), pitch=pitch,
                  travel=pitch * _uniform(rng, config.thread_turns), points=starts * config.thread_points_per_start)


def _draw_lobed(rng, config, parts):
    lobes, radius, pitch = _integer(rng, config.lobed_lobes), _uniform(rng, config.lobed_radius), _uniform(rng, config.lobed_pitch)
    return _screw(rng, config, profile="cosine", lobes=lobes, radius=radius, depth=radius * _uniform(rng, config.lobed_depth),
                  pitch=pitch, travel=pitch * _uniform(rng, config.lobed_turns), points=lobes * config.lobe_points)


def _draw_twisted(rng, config, parts):
    lobes, radius = _integer(rng, config.twisted_lobes), _uniform(rng, config.twisted_radius)
    return _screw(rng, config, profile="cosine", lobes=lobes, radius=radius,
                  depth=radius * _uniform(rng, config.twisted_depth), pitch=_uniform(rng, config.twisted_pitch),
                  travel=_uniform(rng, config.twisted_travel), points=lobes * config.lobe_points,
                  nut_sides=config.twisted_block_sides)


def _draw_twist_lock(rng, config, parts):
    sign = 1.0 if rng.random() < 0.5 else -1.0  # either way round
    return {"clearance": _clearance(rng, config), "angle_deg": sign * _uniform(rng, config.lock_angle_deg),
            "bit_length": _uniform(rng, config.lock_bit_length), "bit_width": _uniform(rng, config.lock_bit_width),
            "bit_height": _uniform(rng, config.lock_bit_height), "plate": _uniform(rng, config.lock_plate)}


def _draw_ring(rng, config, parts):
    return {"clearance": _clearance(rng, config), "bend_radius": _uniform(rng, config.ring_bend_radius),
            "tube_radius": _uniform(rng, config.ring_tube_radius), "arc_deg": _uniform(rng, config.ring_arc_deg),
            "ring_width": _uniform(rng, config.ring_width), "ring_thickness": _uniform(rng, config.ring_thickness),
            "ring_at": _uniform(rng, config.ring_at)}


def _count(rng, parts: tuple[int, int], lo: int, hi: int, per: int = 1, fixed: int = 0) -> int:
    """A number of repeated units n, ``per`` parts each plus ``fixed``, whose part count lies in
    ``parts`` and n in [lo, hi]; ValueError when the ranges do not meet."""
    low = max(lo, -(-(parts[0] - fixed) // per))
    high = min(hi, (parts[1] - fixed) // per)
    if low > high:
        raise ValueError(f"no count of {per}-part units gives {parts[0]}..{parts[1]} parts")
    return _integer(rng, (low, high))


BOX_LIMIT = 0.15
"""Largest clearance of ``stack``, ``box_with_lid`` and ``pinned_plate`` [builder unit]."""
STACK_LAYERS = (2, 10)
"""Part counts ``stack`` builds (its base included) [-]."""
LID_PEGS = (1, 6)
"""Pegs ``box_with_lid`` holds [-]."""
PINNED_POSTS = (1, 3)
"""Posts of ``pinned_plate`` [-]."""
PEG_BOARD_CLEARANCE = 0.1
"""``peg_board``'s clearance cap [pitch]."""
LATTICE_BEAMS = (4, 6)
"""Beams a layer of ``beam_lattice`` [-]: with layers = parts / beams, 80 parts stack within the box."""
FLANGE_CLEARANCE = 0.3
"""``bolted_flange``'s clearance cap [bolt radius]."""


def _box_cap(params: dict) -> float:
    return BOX_LIMIT


def _board_cap(params: dict) -> float:
    return PEG_BOARD_CLEARANCE * params["pitch"]


def _lattice_cap(params: dict) -> float:
    return fx.beam_lattice_clearance_limit(params["beams"])


def _flange_cap(params: dict) -> float:
    return FLANGE_CLEARANCE * params["bolt_radius"]


def _draw_stack(rng, config, parts):
    return {"layers": _count(rng, parts, *STACK_LAYERS), "clearance": _clearance(rng, config)}


def _draw_lidded_box(rng, config, parts):
    return {"pegs": _count(rng, parts, *LID_PEGS, fixed=2), "clearance": _clearance(rng, config)}


def _draw_pinned_plate(rng, config, parts):
    posts = _integer(rng, PINNED_POSTS)
    return {"posts": posts, "pins": _count(rng, parts, 0, posts, fixed=3), "clearance": _clearance(rng, config)}


def _draw_peg_board(rng, config, parts):
    pegs = _count(rng, parts, 1, parts[1], fixed=2)
    cols = math.ceil(math.sqrt(pegs))
    pitch = _uniform(rng, config.fill) * fx.peg_board_pitch_limit(pegs, cols)
    return {"pegs": pegs, "cols": cols, "pitch": pitch, "clearance": _clearance(rng, config)}


def _draw_lattice(rng, config, parts):
    beams = _integer(rng, LATTICE_BEAMS)
    layers = _count(rng, parts, 1, parts[1], per=beams, fixed=1)
    return {"layers": layers, "beams": beams, "clearance": _clearance(rng, config)}


def _draw_flange(rng, config, parts):
    bolts = _count(rng, parts, 1, parts[1], per=3, fixed=2)
    radius = _uniform(rng, config.fill) * fx.flange_bolt_radius_limit(bolts)
    return {"bolts": bolts, "bolt_radius": radius, "clearance": _clearance(rng, config)}


RECIPES: dict[str, dict[str, tuple[Recipe, ...]]] = {
    "two-part": {
        "peg": (Recipe("peg", "peg", fx.peg_in_hole, _draw_peg),),
        "keyed-peg": (Recipe("keyed-peg", "keyed-peg", fx.keyed_peg, _draw_keyed_peg),),
        "washer": (Recipe("washer", "washer", fx.washer_on_shaft, _draw_washer),),
        "slider": (Recipe("slider", "slider", fx.l_channel, _draw_slider),),
        "shells": (Recipe("shells", "shells", fx.nested_shells, _draw_shells),),
        "dovetail": (Recipe("dovetail", "dovetail", fx.dovetail, _draw_dovetail),),
    },
    "rotational": {
        "screw": (Recipe("screw", "thread", fx.bolt_and_nut, _draw_thread),
                  Recipe("screw", "lobed", fx.bolt_and_nut, _draw_lobed)),
        "puzzle": (Recipe("puzzle", "twisted", fx.bolt_and_nut, _draw_twisted),
                   Recipe("puzzle", "twist-lock", fx.twist_lock, _draw_twist_lock)),
        "others": (Recipe("others", "ring", fx.ring_on_curved_tube, _draw_ring),),
    },
    "multi-part": {
        "small": (Recipe("small", "stack", fx.stack, _draw_stack, _box_cap),
                  Recipe("small", "lidded-box", fx.box_with_lid, _draw_lidded_box, _box_cap),
                  Recipe("small", "pinned-plate", fx.pinned_plate, _draw_pinned_plate, _box_cap),
                  Recipe("small", "flange", fx.bolted_flange, _draw_flange, _flange_cap)),
        "medium": (Recipe("medium", "peg-board", fx.peg_board, _draw_peg_board, _board_cap),
                   Recipe("medium", "flange", fx.bolted_flange, _draw_flange, _flange_cap),
                   Recipe("medium", "lattice", fx.beam_lattice, _draw_lattice, _lattice_cap)),
        "large": (Recipe("large", "peg-board", fx.peg_board, _draw_peg_board, _board_cap),
                  Recipe("large", "flange", fx.bolted_flange, _draw_flange, _flange_cap),
                  Recipe("large", "lattice", fx.beam_lattice, _draw_lattice, _lattice_cap)),
    },
}
"""Kind -> category -> its families, in the order they take turns."""


def recipe_for(kind: str, index: int) -> Recipe:
    """The recipe of item ``index`` of ``kind``: categories take turns, then their families."""
    categories = RECIPES[kind]
    names = list(categories)
    families = categories[names[index % len(names)]]
    return families[(index // len(names)) % len(families)]


