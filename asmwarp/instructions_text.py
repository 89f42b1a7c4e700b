"""What an instruction sheet says, apart from its pictures: its configuration
(``InstructionsConfig``), the bill of materials (identical parts counted once) and each step's
motion in words (directions, turns)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly
from asmwarp.parts import repeated_name
from asmwarp.plan import Step
from asmwarp.render import (
    RenderConfig,
)

AXIS_LETTERS = "XYZ"
MINUS = "\u2212"
"""The minus sign of axis names in words (−Z), as typeset."""
WORD_SEPARATORS = "_- .:"
"""Characters that end a word of a part name, where ``item_name`` may cut a common prefix."""
DIGITS = "0123456789"
"""The characters of an instance number at the end of a part name (``item_name``)."""


@dataclass(frozen=True, kw_only=True)
class InstructionsConfig:
    """What an instruction sheet shows and how it is drawn. Lengths in input units unless marked."""

    render: RenderConfig = RenderConfig(panel_width=480, panel_height=360, label_height=0, path_width=0)
    """Picture size, view and colours (``asmwarp.render``); no label strip, the page has the text."""
    touch_tolerance: float = 0.02
    """Two parts touch when their meshes come closer than this fraction of the assembly's
    bounding-box diagonal [-]: above the clearances CAD models and the fixtures leave (0.05 of
    a 10-unit box), far below a part's size."""
    bom_rtol: float = 1e-3
    """Relative tolerance of the identical-part test on volume, area and principal moments [-]:
    above a float32 tessellation's rounding, below any real difference between parts."""
    axis_tolerance_deg: float = 1.0
    """A direction within this angle of a coordinate axis is named by the axis (−Z) [deg]; one
    within it of ``render.up`` is also upward or downward."""
    turn_quantum: float = 0.25
    """Turns of one turn or more are rounded to this [turn]."""
    angle_quantum_deg: float = 5.0
    """Turns below one are given in degrees rounded to this [deg]."""
    vector_decimals: int = 2
    """Decimals of an axis that is no coordinate axis, written as a vector [-]."""
    size_digits: int = 3
    """Significant digits of the sizes in the bill of materials [-]."""
    arrow_color: tuple[float, float, float] = (0.85, 0.1, 0.1)
    """RGB in [0, 1] of the approach arrow."""
    arrow_width: int = 3
    """Width of the arrow's shaft [px]."""
    arrow_head_length: float = 14.0
    """Length of the arrowhead [px]."""
    arrow_head_angle_deg: float = 25.0
    """Half opening angle of the arrowhead [deg]."""
    min_arrow_length: float = 6.0
    """An approach shorter than this on the picture gets no arrow (a pure turn) [px]."""
    min_travel: float = 0.05
    """A turn whose part's centre travels farther than this fraction of the part's bounding-box
    diagonal says where it travels (a nut screwed down a thread) [-]."""
    view_directions: tuple[tuple[float, float, float], ...] = ((1.0, -1.5, 1.0), (1.0, -1.5, -1.0),
                                                              (-1.0, 1.5, 1.0), (-1.0, 1.5, -1.0))
    """World directions from the assembly towards the camera, tried in turn for a step whose new
    part is less than ``min_visible_share`` visible [-]: the render's own, then from below, from
    behind, from behind and below."""
    min_visible_share: float = 0.5
    """A picture shows its new part when at least this share of it is visible [-]."""
    see_through: float = 0.35
    """Weight of the parts in front where none of the views shows the new part [-]: the picture
    is this much the full render and the rest the render without them."""
    inset_share: float = 0.05
    """A new part covering less than this share of its picture gets a close-up inset [-]."""
    inset_width: float = 0.4
    """Width of the inset, as a share of the picture's [-]."""
    inset_margin: float = 0.5
    """Margin around the new part in the inset, as a share of its extent [-]."""
    held_color: tuple[float, float, float] = (0.95, 0.6, 0.1)
    """RGB in [0, 1] of the placed parts a gravity-aware plan's step holds (the others are
    ``render.fixed_color``)."""

    def __post_init__(self):
        if self.touch_tolerance < 0.0 or self.bom_rtol < 0.0:
            raise ValueError("touch_tolerance and bom_rtol must be >= 0")
        if min(self.turn_quantum, self.angle_quantum_deg, self.arrow_head_length) <= 0.0:
            raise ValueError("turn_quantum, angle_quantum_deg and arrow_head_length must be > 0")
        if not 0.0 < self.axis_tolerance_deg < 45.0:
            raise ValueError(f"axis_tolerance_deg must lie in (0, 45), got {self.axis_tolerance_deg}")


# --------------------------------------------------------------------------------------------
# bill of materials


@dataclass
class BomRow:
    """One line of the bill of materials: a group of identical parts."""

    item: int
    """Item number, from 1, in order of first use in the assembly."""
    name: str
    """The members' product name, less the importer's instance suffix (``item_name``)."""
    parts: list[str]
    """Member part ids, in order of use."""
    size: tuple[float, float, float]
    """Edges of the first member's oriented bounding box, longest first [input units]."""

    @property
    def count(self) -> int:
        return len(self.parts)


def _signature(mesh: trimesh.Trimesh) -> np.ndarray:
    """(5,) volume, area and sorted principal moments of inertia (density 1): equal for meshes
    equal up to a rigid motion [unit^3, unit^2, unit^5]."""
    moments = np.sort(np.abs(mesh.principal_inertia_components))
    return np.concatenate([[abs(mesh.volume), mesh.area], moments])


def _same(a: np.ndarray, b: np.ndarray, rtol: float) -> bool:
    # moments are compared on the scale of the largest, so that a near-zero one (a flat part)
    # does not demand agreement to machine precision
    scale = np.concatenate([np.maximum(np.abs(a[:2]), np.abs(b[:2])), np.full(3, max(a[2:].max(), b[2:].max()))])
    return bool(np.all(np.abs(a - b) <= rtol * scale))


def item_name(members: list[str], part_ids) -> str:
    """The name of a bill-of-materials item whose members are the parts ``members``.

    Each member's product name is its id less the instance suffix the STEP and USD importers add
    to a repeated product name (``usd_export.repeated_name``: 'M3x20_8' beside 'M3x20' is
    'M3x20'). When the members share one product name, that is the item's name. Identical parts
    under different names are instances numbered by whoever named them: names that differ only
    in a trailing number ('layer1' .. 'layer4', a CAD tool's 'M3x20_1', 'M3x20_2') give the name
    before it ('layer', 'M3x20'); other names ('spacer_a', 'spacer_b') the words they begin with
    in common ('spacer'), never part of a word. With neither, the first member's name is used.

    Args:
        members: the item's part ids, in order of use.
        part_ids: every part id of the assembly (a suffix is the importer's only where its
            base is a part id too).
    """
    names = [repeated_name(pid, part_ids) for pid in members]
    if len(set(names)) == 1:
        return names[0]
    bases = {n.rstrip(DIGITS).rstrip(WORD_SEPARATORS) for n in names}
    if len(bases) == 1 and (base := bases.pop()):
        return base
    prefix = os.path.commonprefix(names)
    for end in range(len(prefix), 0, -1):
        if all(len(n) == end or n[end] in WORD_SEPARATORS for n in names):
            words = prefix[:end].rstrip(WORD_SEPARATORS)
            if words:
                return words
    return names[0]


def bill_of_materials(assembly: Assembly, *, order: list[str] | None = None,
                      config: InstructionsConfig = InstructionsConfig()) -> list[BomRow]:
    """The parts of ``assembly`` grouped into identical ones.

    Args:
        assembly: the parts.
        order: part ids in order of use (default: the assembly's order); rows and members follow it.
        config: ``bom_rtol`` and ``size_digits``.
    Returns:
        One row per group of identical parts (see the module docstring), every part in one row.
    """
    order = list(dict.fromkeys([p for p in order or [] if p in assembly.part_ids] + assembly.part_ids))
    signatures = {pid: _signature(assembly.parts[assembly.index(pid)].mesh) for pid in order}
    groups: list[list[str]] = []
    for pid in order:
        for group in groups:
            if _same(signatures[group[0]], signatures[pid], config.bom_rtol):
                group.append(pid)
                break
        else:
            groups.append([pid])
    rows = []
    for item, group in enumerate(groups, start=1):
        extents = assembly.parts[assembly.index(group[0])].mesh.bounding_box_oriented.primitive.extents
        size = tuple(float(f"{e:.{config.size_digits}g}") for e in sorted(extents, reverse=True))
        rows.append(BomRow(item=item, name=item_name(group, assembly.part_ids), parts=group, size=size))
    return rows


# --------------------------------------------------------------------------------------------
# directions in words


@dataclass
class Motion:
    """One motion of an assembly step, from its actions (consecutive alike ones merged)."""

    kind: str
    """``"move"`` (a translation) or ``"turn"`` (a rotation)."""
    axis: np.ndarray
    """(3,) unit vector, input frame: the direction of travel of a move; the rotation axis of a
    turn, signed so that its largest component is positive."""
    angle: float
    """Rotation about ``axis`` (right-handed) measured from the frames [rad]; 0 for a move."""
    start_frame: int
    end_frame: int
    words: str
    """The motion in words, e.g. "insert downward along −Z"."""


def axis_index(v: np.ndarray, tolerance_deg: float) -> int | None:
    """The coordinate axis (0, 1, 2) that the unit vector ``v`` lies within the tolerance of, up to sign."""
    k = int(np.argmax(np.abs(v)))
    return k if abs(v[k]) >= math.cos(math.radians(tolerance_deg)) else None


def number_text(x: float, decimals: int) -> str:
    text = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    text = "0" if text in ("-0", "") else text
    return text.replace("-", MINUS)


def axis_name(v, config: InstructionsConfig = InstructionsConfig(), *, signed: bool = True) -> str:
    """The name of a direction: ``+X`` .. ``−Z`` near a coordinate axis (``X`` .. ``Z`` unsigned),
    else the rounded vector, e.g. ``(0.71, 0, −0.71)``."""
    v = np.asarray(v, np.float64) / np.linalg.norm(v)
    k = axis_index(v, config.axis_tolerance_deg)
    if k is None:
        return "(" + ", ".join(number_text(c, config.vector_decimals) for c in v) + ")"
    sign = "+" if v[k] > 0 else MINUS
    return (sign if signed else "") + AXIS_LETTERS[k]


def standing_note(gravity: dict | None, max_grippers: int | None, config: InstructionsConfig = InstructionsConfig()) -> str:
    """How a gravity-aware plan (its ``gravity`` block and ``max_grippers``) stands the product, in
    words: which axis of the drawing is up, what a fixture holds, and how many hands the busiest
    step needs; empty for a plan without gravity."""
    if not gravity or not gravity.get("final"):
        return ""
    up = np.asarray(gravity["final"]["ground_pose"], np.float64)[2, :3]
    base = gravity.get("base_part")
    return (f"Work on a flat table with the drawing's {axis_name(up, config)} axis up"
            + (f" and {base} clamped to it" if base else "")
            + f". Every step stands under gravity as shown; the busiest needs {max_grippers} hand(s), one for the part "
            "that moves.")


def _canonical(axis: np.ndarray) -> np.ndarray:
    """``axis`` signed so that its largest component is positive."""
    return axis if axis[int(np.argmax(np.abs(axis)))] > 0 else -axis


def _rotation_about(frames: list[np.ndarray], axis: np.ndarray) -> float:
    """Rotation accumulated about ``axis`` over consecutive 4x4 frames [rad], right-handed.

    Each increment R_{k+1} R_k^T is small (a planning step turns a part far less than half a
    turn), so its rotation vector's component along the axis adds up without wrapping."""
    rotations = Rotation.from_matrix(np.array([f[:3, :3] for f in frames]))
    steps = (rotations[1:] * rotations[:-1].inv()).as_rotvec()
    return float(np.sum(steps @ axis))


def _point(frame: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Where the 4x4 ``frame`` takes ``point`` (assembled coordinates)."""
    return frame[:3, :3] @ point + frame[:3, 3]


def _turn_words(angle: float, axis: np.ndarray, config: InstructionsConfig) -> str:
    turns = abs(angle) / (2.0 * math.pi)
    if turns >= 1.0 - 0.5 * config.turn_quantum:
        n = round(turns / config.turn_quantum) * config.turn_quantum
        amount = "once" if n == 1 else f"{n:g} times"
    else:
        degrees = round(math.degrees(abs(angle)) / config.angle_quantum_deg) * config.angle_quantum_deg
        amount = f"by {degrees:g}\u00b0" if degrees > 0 else "slightly"
    # seen from the positive end of the axis, a right-handed (positive) rotation is counter-clockwise
    sense = "counter-clockwise" if angle > 0 else "clockwise"
    name = axis_name(axis, config, signed=False)
    seen = f"+{name}" if axis_index(axis, config.axis_tolerance_deg) is not None else f"the tip of {name}"
    return f"turn {amount} {sense} about {name} (seen from {seen})"


def _move_words(direction: np.ndarray, verb: str, config: InstructionsConfig) -> str:
    up = np.asarray(config.render.up, np.float64)
    up /= np.linalg.norm(up)
    along = float(direction @ up)
    cos_tol = math.cos(math.radians(config.axis_tolerance_deg))
    adverb = " downward" if along <= -cos_tol else " upward" if along >= cos_tol else ""
    return f"{verb}{adverb} along {axis_name(direction, config)}"


def step_motions(step: Step, *, centre, size: float, config: InstructionsConfig = InstructionsConfig()) -> list[Motion]:
    """The motions of one plan-file assembly step, in order, from its force and torque actions.

    A force action marked ``reversed`` (a removal push played backwards) moves the part against
    its ``axis``; a torque action's turn is measured from the step's frames of its first part,
    and so is the travel of ``centre`` during it. The connection path (kind ``path``) is left
    out: it only carries the part to where its approach begins.

    Args:
        step: one of a plan's ``assembly_steps``.
        centre: (3,) a point of the moving body, assembled coordinates [input units].
        size: the moving body's size (bounding-box diagonal) [input units]; a turn's travel
            shorter than ``config.min_travel`` times it goes unsaid.
        config: naming tolerances and rounding.
    """
    frames = [np.asarray(f[step.parts[0]], np.float64) for f in step.frames]
    centre = np.asarray(centre, np.float64)
    raw = []
    for action in step.actions:
        if action.get("kind") not in ("force", "torque"):
            continue
        axis = np.asarray(action["axis"], np.float64)
        axis /= np.linalg.norm(axis)
        if action["kind"] == "force" and action.get("reversed"):
            axis = -axis
        kind = "move" if action["kind"] == "force" else "turn"
        span = [int(action["start_frame"]), int(action["end_frame"])]
        cos_tol = math.cos(math.radians(config.axis_tolerance_deg))
        # alike: the same kind along the same signed axis (a torque and its opposite are two turns)
        if raw and raw[-1][0] == kind and float(raw[-1][1] @ axis) >= cos_tol:
            raw[-1][2][1] = span[1]
        else:
            raw.append((kind, axis, span))
    last_move = max((i for i, (kind, _, _) in enumerate(raw) if kind == "move"), default=None)
    motions = []
    for i, (kind, axis, (start, end)) in enumerate(raw):
        if kind == "turn":
            axis = _canonical(axis)
            span = frames[start:end + 1] if end > start and len(frames) > end else []
            angle = _rotation_about(span, axis) if span else 0.0
            words = _turn_words(angle, axis, config)
            travel = _point(span[-1], centre) - _point(span[0], centre) if span else np.zeros(3)
            if np.linalg.norm(travel) > config.min_travel * size:
                words += ", " + _move_words(travel / np.linalg.norm(travel), "travelling", config)
        else:
            angle = 0.0
            words = _move_words(axis, "insert" if i == last_move else "move", config)
        motions.append(Motion(kind=kind, axis=axis, angle=angle, start_frame=start, end_frame=end, words=words))
    return motions


def sentence(motions: list[Motion]) -> str:
    """The motions as one sentence: "Insert downward along −Z, then turn 3 times ..."."""
    if not motions:
        return "Put it in place: nothing is in its way."
    text = ", then ".join(m.words for m in motions)
    return text[0].upper() + text[1:] + "."


