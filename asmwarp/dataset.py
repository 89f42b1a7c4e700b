"""Generated datasets (paper §5 and App. B): random assemblies in the paper's layout, each with a
ground truth known by construction.

``generate_dataset(out, kind=..., count=..., seed=...)`` draws ``count`` assemblies of one kind
from the builders of ``asmwarp.fixtures`` with random parameters, and writes each as the paper's
data is laid out: a folder with one OBJ per part (file stem = part id) in its assembled pose,
normalised into the ``box_size`` cube and subdivided to edges of at most ``max_edge``
(``asmwarp.prepare.normalization`` and ``asmwarp.prepare.subdivide``, App. B.1 steps 7 and 9),
plus ``truth.json``. The kinds and their categories mirror the paper's:

- ``two-part`` (§6.2): ``peg`` (peg in a blind hole), ``keyed-peg``, ``washer`` (on a tilted
  shaft), ``slider`` (in an L-shaped channel), ``shells`` (nested cups), ``dovetail``; each with
  a random clearance and, as in Table 2's bottom row, a random global rotation.
- ``rotational`` (§6.2, App. B.2): ``screw`` (V threads with one or two starts, and lobed shafts,
  both twisted extrusions), ``puzzle`` (a twisted bar in a twisted slot, and a twist lock whose
  key turns before it comes out), ``others`` (a ring on a curved tube).
- ``multi-part`` (§6.3), by size class: ``small`` (3-9 parts: stacks, lidded boxes, pinned
  plates, bolted flanges), ``medium`` (10-49: peg boards, bolted flanges, lattices of
  cross-halved beams that come apart only layer by layer from the top) and ``large`` (50+: the
  same with more pegs, bolts and layers).

Item ``i`` of a kind goes to ``OUT/KIND/NNNNN_LABEL`` with ``NNNNN`` = ``i`` zero-padded to five
digits, and ``LABEL`` the category (two-part) or ``CATEGORY-FAMILY`` (``rotational/00001_puzzle-
twisted``, ``multi-part/00002_large-peg-board``). Categories take turns (item ``i`` is category
``i mod len(categories)``) and so do the families within a category, so any ``count`` is an even
mix and an item's name depends on its index alone.

Clearances are drawn as the gap wanted in the written item. Normalisation scales every gap, and
the facets of a twisted extrusion narrow a screw's, so an item is built again (at most
``CLEARANCE_ROUNDS`` times) with the builder clearance corrected until the gap as written, the
measured smallest distance between the parts of a two-part item, the designed one scaled for
more, is within ``CLEARANCE_TOLERANCE`` of the drawn one.

Item ``i`` draws its parameters from its own generator, ``numpy.random.default_rng`` of the
``SeedSequence(seed, spawn_key=(kind number, i))``, so it does not depend on ``count``, and the
same seed gives byte-identical files (OBJ coordinates are written with ``OBJ_DIGITS`` decimals).
An item is built in a hidden folder ``OUT/KIND/.NNNNN_LABEL.<random>.tmp``, checked, and renamed
into place with its ``truth.json`` written last: a folder that exists is complete. A re-run skips
complete items (it refuses one made with another seed or config) and removes the leftovers of an
interrupted one before building it again, so it resumes.

The checks, before the rename (a failure is a generator bug, ``DatasetError``): every part reads
back with ``asmwarp.assembly.load_assembly`` (watertight, finite, not degenerate) and is an
outward-wound volume, no edge is longer than ``max_edge``, every part lies in the cube, and no
two parts share volume deeper than ``max_overlap``, App. B.1's adaptive collision threshold at
zero initial penetration (``overlap_depth``, exact CSG intersection).

``truth.json`` (schema ``TRUTH_SCHEMA``)::

    {"schema": "asmwarp.dataset/1",
     "kind": "two-part" | "rotational" | "multi-part",
     "category": e.g. "peg", "screw", "small",
     "family": e.g. "peg", "thread", "peg-board",
     "generator": the asmwarp.fixtures builder, "params": its arguments (builder units),
     "seed": the dataset seed, "index": the item's index,
     "parts": part ids (sorted),
     "needs_rotation": true when no pure translation takes the first part of removal_order out,
     "rotation": the same flag under the key ../shared/data's truth.json files use,
     "removal_order": every part in a valid disassembly order, each removed while the later ones
                      are in place, the base (the part that stays) last; null where unknown,
     "base": the part that stays,
     "removable_first": parts that can come out of the whole assembly (both parts of a
                        two-part item: either can be the one that moves),
     "precedence": {part: parts that must be removed before it} for every part but the base,
     "directions": {part: unit vector [3], the (last) translation that removes it},
     "travel": {part: length of that translation [unit]},
     "removal": the known motion of the first part of removal_order: {"part", "direction",
                "needs_rotation", "min_actions", "travel", "path": [{"translate": [3]} |
                {"screw": {"axis", "point", "angle" [rad], "translation" [unit]}}]}
                (asmwarp.fixtures.apply_path_pose applies it),
     "clearance": the gap between mating surfaces as written [unit]: measured (the smallest
                  distance between the parts) for two parts, the designed gap for more,
     "transform": {"rotation": 3x3, "scale": s, "translation": [3]}: file coordinates are
                  scale * rotation @ x + translation of the builder's x,
     "config": the DatasetConfig, as a dict}

Vectors and lengths are in the written files' frame and units. Every category's ground truth
comes from its builder's ``meta`` (see ``asmwarp.fixtures``).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import shutil
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh
from trimesh.collision import CollisionManager

from asmwarp import fixtures as fx
from asmwarp.assembly import Assembly, InputError, load_assembly
from asmwarp.config import PrepareConfig, SimConfig, config_to_dict
from asmwarp.io import atomic_write_json
from asmwarp.prepare import normalization, subdivide

TRUTH_FILE = "truth.json"
"""The ground truth written next to the parts of an item."""
TRUTH_SCHEMA = "asmwarp.dataset/1"
"""Schema tag of ``truth.json``."""
OBJ_DIGITS = 8
"""Decimals of the OBJ coordinates [-]: 1e-8 unit, far below any clearance, and a fixed format
so that files are byte-identical across runs."""
INDEX_DIGITS = 5
"""Digits of an item's index in its folder name [-]."""
KINDS = ("two-part", "rotational", "multi-part")
"""Kinds of dataset, in the order that numbers them for seeding."""
TEMP_SUFFIX = ".tmp"
"""Suffix of the hidden folder an item is built in."""
COMMON_SAMPLES = 2000
"""Surface samples of the common volume of two overlapping parts that measure its depth [-]."""
COMMON_SEED = 0
"""Seed of those samples, so that a check is reproducible."""
CLEARANCE_TOLERANCE = 0.05
"""An item is built again when its written gap misses the drawn one by more than this fraction [-]."""
CLEARANCE_ROUNDS = 2
"""Most rebuilds of an item to correct its gap [-]."""
EDGE_TOLERANCE = 1e-6
"""Slack on the edge-length and cube checks for the OBJ rounding [unit]."""


class DatasetError(RuntimeError):
    """A generated item failed its own checks: a generator bug; the item is not written."""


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


def item_name(kind: str, index: int) -> str:
    """The folder name of item ``index`` of ``kind``, e.g. ``00000_peg``."""
    return f"{index:0{INDEX_DIGITS}d}_{recipe_for(kind, index).label}"


def _part_range(kind: str, category: str, config: DatasetConfig) -> tuple[int, int]:
    if kind != "multi-part":
        return (2, 2)
    return {"small": config.small_parts, "medium": config.medium_parts, "large": config.large_parts}[category]


# ----------------------------------------------------------------------------------------------
# one item
# ----------------------------------------------------------------------------------------------


@dataclass
class Item:
    """A generated assembly before it is written: parts in the file frame and the ground truth."""

    name: str
    meshes: dict[str, trimesh.Trimesh]
    truth: dict


def build_item(kind: str, index: int, seed: int, config: DatasetConfig = DatasetConfig()) -> Item:
    """Build item ``index`` of ``kind`` for ``seed`` in memory (no checks; ``generate_dataset``
    checks and writes).

    Args:
        kind: one of ``KINDS``.
        index: the item's index (>= 0) [-].
        seed: the dataset seed.
        config: parameter ranges and pre-processing.
    """
    recipe = recipe_for(kind, index)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(KINDS.index(kind), index)))
    params = recipe.draw(rng, config, _part_range(kind, recipe.category, config))
    rotate = {"two-part": config.rotate_two_part, "rotational": config.rotate_rotational,
              "multi-part": config.rotate_multi_part}[kind]
    rotation = fx.random_rotation(rng) if rotate else np.eye(3)
    wanted = params["clearance"]
    params["clearance"] = min(wanted, recipe.cap(params))
    asm, meshes, scale, translation = _built(recipe, params, rotation, config)
    gap = _gap(asm, params, scale)
    # normalisation scales the gap, and a twisted thread's facets narrow it: build again with
    # the builder clearance that gives the gap wanted
    for _ in range(CLEARANCE_ROUNDS):
        corrected = min(params["clearance"] * wanted / gap, recipe.cap(params))
        if abs(corrected / params["clearance"] - 1.0) <= CLEARANCE_TOLERANCE:
            break
        params["clearance"] = corrected
        asm, meshes, scale, translation = _built(recipe, params, rotation, config)
        gap = _gap(asm, params, scale)
    truth = _truth(kind, recipe, index, seed, config, asm, params, rotation, scale, translation, gap)
    return Item(name=item_name(kind, index), meshes=meshes, truth=truth)


def min_gap(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """The smallest distance between the surfaces of two parts (python-fcl, exact on the
    triangles) [unit]; 0 when they touch or cross."""
    manager = CollisionManager()
    manager.add_object("a", a)
    return max(float(manager.min_distance_single(b)), 0.0)


def _gap(asm: Assembly, params: dict, scale: float) -> float:
    """The gap between mating surfaces as written [unit]: for two parts measured (on the
    builder's meshes, which normalisation only rotates and scales; a twisted extrusion's facets
    leave it short of the designed gap), else the designed gap (prisms in prismatic holes), both
    times the normalisation's ``scale``."""
    if len(asm.parts) == 2:
        return scale * min_gap(*asm.meshes)
    return scale * params["clearance"]


def _built(recipe: Recipe, params: dict, rotation: np.ndarray, config: DatasetConfig):
    """(assembly, meshes in the file frame, scale, translation) of one build of ``recipe``."""
    asm = recipe.builder(**params)
    turn = np.eye(4)
    turn[:3, :3] = rotation
    meshes = {}
    for part in asm.parts:  # builders centre the assembly on the origin
        mesh = part.mesh.copy()
        mesh.apply_transform(turn)
        meshes[part.id] = mesh
    scale, translation = normalization(meshes.values(), config.box_size)
    place = np.diag([scale, scale, scale, 1.0])
    place[:3, 3] = translation
    for pid, mesh in meshes.items():
        mesh.apply_transform(place)
        meshes[pid] = subdivide(mesh, config.max_edge)
    return asm, meshes, scale, translation


def _last_travel(removal: dict) -> float:
    """Length of the last segment of a removal path, the translation that frees the part [unit]."""
    last = removal["path"][-1]
    if "translate" in last:
        return float(np.linalg.norm(last["translate"]))
    return float(last["screw"]["translation"])


def _truth(kind, recipe, index, seed, config, asm, params, rotation, scale, translation, gap) -> dict:
    """``truth.json`` of an item from its builder's ``meta``, mapped into the file frame."""

    def vec(v) -> list[float]:
        return (rotation @ np.asarray(v, dtype=float)).tolist()

    def point(v) -> list[float]:
        return (scale * (rotation @ np.asarray(v, dtype=float)) + translation).tolist()

    removal = asm.meta["removal"]
    path = []
    for seg in removal["path"]:
        if "translate" in seg:
            path.append({"translate": (scale * np.asarray(vec(seg["translate"]))).tolist()})
        else:
            s = seg["screw"]
            path.append({"screw": {"axis": vec(s["axis"]), "point": point(s["point"]), "angle": float(s["angle"]),
                                   "translation": scale * float(s["translation"])}})
    parts = sorted(asm.part_ids)
    if "sequence" in asm.meta:
        seq = asm.meta["sequence"]
        order, base, precedence = list(seq["order"]), seq["base"], seq["precedence"]
        directions = {p: vec(d) for p, d in seq["directions"].items()}
        travel = {p: scale * t for p, t in seq["travel"].items()}
        removable = [p for p in order[:-1] if not precedence[p]]
    else:
        moving = removal["part"]
        base = next(p for p in parts if p != moving)
        order, precedence = [moving, base], {moving: []}
        directions, travel = {moving: vec(removal["direction"])}, {moving: scale * _last_travel(removal)}
        removable = parts  # either part can be the one that moves
    return {
        "schema": TRUTH_SCHEMA,
        "kind": kind,
        "category": recipe.category,
        "family": recipe.family,
        "generator": asm.meta["generator"],
        "params": params,
        "seed": seed,
        "index": index,
        "parts": parts,
        "needs_rotation": bool(removal["needs_rotation"]),
        "rotation": bool(removal["needs_rotation"]),
        "removal_order": order,
        "base": base,
        "removable_first": removable,
        "precedence": {p: list(v) for p, v in precedence.items()},
        "directions": directions,
        "travel": travel,
        "removal": {"part": removal["part"], "direction": vec(removal["direction"]),
                    "needs_rotation": bool(removal["needs_rotation"]), "min_actions": int(removal["min_actions"]),
                    "travel": scale * _last_travel(removal), "path": path},
        "clearance": gap,
        "transform": {"rotation": rotation.tolist(), "scale": scale, "translation": translation.tolist()},
        "config": _config_json(config),
    }


def _config_json(config: DatasetConfig) -> dict:
    """The config as truth.json holds it (tuples as lists), for comparisons on resume."""
    return json.loads(json.dumps(config_to_dict(config)))


def obj_bytes(mesh: trimesh.Trimesh) -> bytes:
    """A mesh as OBJ text (vertices, then 1-based triangles), coordinates with ``OBJ_DIGITS``
    decimals: the same mesh always gives the same bytes."""
    out = io.StringIO()
    coordinate = f"%.{OBJ_DIGITS}f"
    # + 0.0 turns negative zeros into zeros
    np.savetxt(out, np.asarray(mesh.vertices, dtype=np.float64) + 0.0, fmt=f"v {coordinate} {coordinate} {coordinate}")
    np.savetxt(out, np.asarray(mesh.faces, dtype=np.int64) + 1, fmt="f %d %d %d")
    return out.getvalue().encode()


# ----------------------------------------------------------------------------------------------
# checks
# ----------------------------------------------------------------------------------------------


def _solid(mesh: trimesh.Trimesh) -> mf.Manifold:
    """A closed mesh as a manifold3d solid (its float32 vertices move it by ~1e-7 unit)."""
    solid = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                                tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    if solid.status() != mf.Error.NoError:
        raise DatasetError(f"mesh is not a closed manifold ({solid.status()})")
    return solid


def _common_depth(common: mf.Manifold, a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """How far the surface of one of ``a`` and ``b`` reaches into the other [unit], over the
    vertices and ``COMMON_SAMPLES`` surface samples of their common volume ``common``: each such
    point lies on one part's surface, so its depth is its signed distance into the other (the
    deepest point of a flat overlap is inside a face, not at a corner)."""
    if common.is_empty():
        return 0.0
    mesh = common.to_mesh()
    shape = trimesh.Trimesh(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3],
                            np.asarray(mesh.tri_verts, dtype=np.int64), process=False)
    samples, _ = trimesh.sample.sample_surface(shape, COMMON_SAMPLES, seed=COMMON_SEED)
    points = np.vstack([shape.vertices, samples])
    inside_a = trimesh.proximity.signed_distance(a, points)  # positive inside
    inside_b = trimesh.proximity.signed_distance(b, points)
    return float(max(inside_a.max(), inside_b.max(), 0.0))


def overlap_depth(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """How deep two closed parts interpenetrate [unit]: 0 when their exact (manifold3d CSG)
    intersection is empty, else how far one's surface reaches into the other, sampled on the
    surface of that intersection (``_common_depth``).

    Args:
        a, b: watertight parts in a common frame.
    """
    return _common_depth(_solid(a) ^ _solid(b), a, b)


def _boxes_meet(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]))


def deepest_overlap(meshes: Sequence[trimesh.Trimesh]) -> tuple[float, tuple[int, int] | None]:
    """The deepest interpenetration of any two of ``meshes`` [unit], and that pair (None when
    no two share volume). Only pairs whose bounding boxes meet are intersected, each part once
    with the union of those neighbours, pair by pair only when that is not empty."""
    solids = [_solid(m) for m in meshes]
    bounds = [m.bounds for m in meshes]
    worst, pair = 0.0, None
    for i in range(len(meshes)):
        near = [j for j in range(i + 1, len(meshes)) if _boxes_meet(bounds[i], bounds[j])]
        if not near or (solids[i] ^ mf.Manifold.batch_boolean([solids[j] for j in near], mf.OpType.Add)).is_empty():
            continue
        for j in near:
            depth = _common_depth(solids[i] ^ solids[j], meshes[i], meshes[j])
            if depth > worst:
                worst, pair = depth, (i, j)
    return worst, pair


def verify_item(folder: str | os.PathLike, config: DatasetConfig = DatasetConfig()) -> dict:
    """Check a written item as a reader sees it; raise DatasetError naming the part and the reason.

    Every part must load with ``load_assembly`` (watertight, finite, not degenerate) and be an
    outward-wound volume, with no edge longer than ``config.max_edge`` and inside the
    ``config.box_size`` cube about the origin; no two parts may interpenetrate deeper than
    ``config.max_overlap``.

    Returns:
        ``{"parts": count, "faces": total triangles, "max_overlap": deepest interpenetration [unit]}``.
    """
    folder = Path(folder)
    try:
        asm = load_assembly(folder)
    except InputError as exc:
        raise DatasetError(f"generated part fails validation: {exc}") from exc
    half = config.box_size / 2 + EDGE_TOLERANCE
    for part in asm.parts:
        mesh = part.mesh
        if not mesh.is_volume or mesh.volume <= 0:
            raise DatasetError(f"{part.source}: not an outward-wound closed volume")
        longest = float(mesh.edges_unique_length.max())
        if longest > config.max_edge + EDGE_TOLERANCE:
            raise DatasetError(f"{part.source}: an edge of {longest:.4g} is longer than {config.max_edge}")
        if np.abs(mesh.bounds).max() > half:
            raise DatasetError(f"{part.source}: leaves the {config.box_size}-unit cube")
    depth, pair = deepest_overlap(asm.meshes)
    if depth > config.max_overlap:
        a, b = (asm.parts[k].id for k in pair)
        raise DatasetError(f"{folder}: parts {a!r} and {b!r} interpenetrate by {depth:.4g}, more than {config.max_overlap}")
    return {"parts": len(asm.parts), "faces": int(sum(len(m.faces) for m in asm.meshes)), "max_overlap": depth}


def check_truth(truth: dict) -> None:
    """Raise ValueError when a dataset ``truth.json`` is inconsistent: unknown schema, kind or
    category; ``removal_order`` not every part once with the base last; a precedence that the
    order breaks; a removable-first part with blockers; or a non-unit direction."""
    problems = []
    if truth.get("schema") != TRUTH_SCHEMA:
        problems.append(f"schema is {truth.get('schema')!r}, not {TRUTH_SCHEMA!r}")
    kind = truth.get("kind")
    if kind not in RECIPES or truth.get("category") not in RECIPES.get(kind, {}):
        problems.append(f"unknown kind/category {kind!r}/{truth.get('category')!r}")
    parts, order, base = truth.get("parts", []), truth.get("removal_order"), truth.get("base")
    precedence = truth.get("precedence", {})
    if order is not None:
        if sorted(order) != sorted(parts) or len(set(order)) != len(order) or order[-1] != base:
            problems.append("removal_order is not every part once, the base last")
        position = {p: k for k, p in enumerate(order)}
        for p, before in precedence.items():
            if any(position.get(b, math.inf) >= position.get(p, -math.inf) for b in before):
                problems.append(f"removal_order takes {p!r} out before a part that blocks it")
    if sorted(precedence) != sorted(p for p in parts if p != base):
        problems.append("precedence does not list every part but the base")
    if any(precedence.get(p) for p in truth.get("removable_first", []) if p != base):
        problems.append("a removable_first part has blockers")
    for p, d in truth.get("directions", {}).items():
        if abs(np.linalg.norm(d) - 1.0) > 1e-9:
            problems.append(f"direction of {p!r} is not a unit vector")
    if truth.get("needs_rotation") != truth.get("removal", {}).get("needs_rotation"):
        problems.append("needs_rotation disagrees with the removal")
    if problems:
        raise ValueError("; ".join(problems))


def read_truth(folder: str | os.PathLike) -> dict | None:
    """The ``truth.json`` of an assembly folder, or None when it has none.

    Reads any truth.json (also those of ../shared/data); ``check_truth`` validates a generated one.

    Raises:
        InputError: the file exists but is not a JSON object.
    """
    path = Path(folder) / TRUTH_FILE
    if not path.is_file():
        return None
    try:
        truth = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not readable JSON ({exc})") from exc
    if not isinstance(truth, dict):
        raise InputError(path, "is not a JSON object")
    return truth


# ----------------------------------------------------------------------------------------------
# the dataset
# ----------------------------------------------------------------------------------------------


def _existing(folder: Path, kind: str, index: int, seed: int, config: DatasetConfig) -> None:
    """Accept a complete item made with the same settings; raise InputError otherwise."""
    truth = read_truth(folder)
    if truth is None:
        raise InputError(folder, f"exists but has no {TRUTH_FILE}, so it is not a dataset item (remove it)")
    expected = {"schema": TRUTH_SCHEMA, "kind": kind, "index": index, "seed": seed, "config": _config_json(config)}
    differ = [key for key, value in expected.items() if truth.get(key) != value]
    if differ:
        raise InputError(folder, f"was generated with another {', '.join(differ)}; write to another folder or remove it")
    try:
        check_truth(truth)
    except ValueError as exc:
        raise InputError(folder / TRUTH_FILE, f"is not a consistent dataset truth ({exc}); remove the item") from exc


def write_item(item: Item, kind_dir: Path, config: DatasetConfig = DatasetConfig()) -> dict:
    """Write, check and move ``item`` into ``kind_dir / item.name`` through a hidden temporary
    folder; returns ``verify_item``'s summary. Raises DatasetError (nothing is left behind)."""
    staging = kind_dir / f".{item.name}.{uuid.uuid4().hex}{TEMP_SUFFIX}"
    staging.mkdir(parents=True)
    try:
        for pid, mesh in item.meshes.items():
            (staging / f"{pid}.obj").write_bytes(obj_bytes(mesh))
        summary = verify_item(staging, config)
        atomic_write_json(staging / TRUTH_FILE, item.truth)  # last: its presence marks a complete item
        os.rename(staging, kind_dir / item.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return summary


def generate_dataset(out: str | os.PathLike, *, kind: str, count: int, seed: int,
                     config: DatasetConfig = DatasetConfig(),
                     log: Callable[[str], None] | None = None) -> list[Path]:
    """Generate (or resume) ``count`` items of ``kind`` under ``out / kind``.

    Args:
        out: dataset folder; created if missing.
        kind: one of ``KINDS``.
        count: number of items [-] (>= 1); items ``0 .. count - 1``.
        seed: dataset seed: the same seed and config give byte-identical items.
        config: parameter ranges and pre-processing.
        log: called with one line per item (written or kept), e.g. ``print``.

    Returns:
        The item folders, in index order.

    Raises:
        ValueError: unknown ``kind`` or ``count`` < 1.
        InputError: an item folder exists that this call did not make (another seed or config,
            or no truth.json).
        DatasetError: a generated item failed its checks.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
    if int(count) != count or count < 1:
        raise ValueError("count must be an integer >= 1")
    kind_dir = Path(out) / kind
    kind_dir.mkdir(parents=True, exist_ok=True)
    folders = []
    for index in range(int(count)):
        name = item_name(kind, index)
        folder = kind_dir / name
        if folder.exists():
            _existing(folder, kind, index, seed, config)
            if log:
                log(f"{kind}/{name}: complete, kept")
        else:
            for stale in kind_dir.glob(f".{name}.*{TEMP_SUFFIX}"):  # an interrupted run's leftovers
                shutil.rmtree(stale, ignore_errors=True)
            t0 = time.perf_counter()
            summary = write_item(build_item(kind, index, seed, config), kind_dir, config)
            if log:
                log(f"{kind}/{name}: {summary['parts']} parts, {summary['faces']} triangles, "
                    f"{time.perf_counter() - t0:.2f} s")
        folders.append(folder)
    return folders


# ----------------------------------------------------------------------------------------------
# command line
# ----------------------------------------------------------------------------------------------


DATASET_EPILOG = """layout: OUT/KIND/NNNNN_LABEL/ with one OBJ per part (file stem = part id) and truth.json
(schema asmwarp.dataset/1, see the asmwarp.dataset docstring); lengths in the 10-unit cube.
Re-running the same command resumes: complete items are kept.
examples:
  asmwarp dataset generate data/ --kind two-part --count 120 --seed 0
  asmwarp dataset generate data/ --kind multi-part --count 30 --seed 0
"""


def add_dataset_cli(subparsers) -> None:
    """Add ``dataset generate`` to an argparse ``subparsers`` object (``asmwarp`` wires it)."""
    parser = subparsers.add_parser("dataset", help="generated assemblies with known ground truth (paper §5 layout)")
    sub = parser.add_subparsers(dest="dataset_command", required=True)
    p = sub.add_parser("generate", help="write random assemblies of one kind, each with truth.json",
                       epilog=DATASET_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", help="dataset folder; items go to OUT/KIND/NNNNN_LABEL")
    p.add_argument("--kind", required=True, choices=KINDS, help="two-part, rotational or multi-part")
    p.add_argument("--count", required=True, type=int, help="number of items [-]")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.set_defaults(func=cmd_dataset_generate)


def cmd_dataset_generate(args) -> int:
    """``asmwarp dataset generate``: exit 0 when every item is complete; bad input raises InputError."""
    if args.count < 1:
        raise InputError("--count", f"must be at least 1, got {args.count}")
    t0 = time.perf_counter()
    folders = generate_dataset(args.out, kind=args.kind, count=args.count, seed=args.seed, log=print)
    print(f"{len(folders)} {args.kind} item(s) in {Path(args.out) / args.kind}, {time.perf_counter() - t0:.1f} s")
    return 0
