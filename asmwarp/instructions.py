"""Assembly instruction sheets (issue 8): a plan's assembly steps as pictures and words.

``write_instructions(plan, assembly, out_dir)`` writes a folder that works offline, with no script
and no network (images by relative path, the style sheet inside the page):

* ``index.html`` and ``instructions.md``: the bill of materials first, then one section per
  assembly step, in assembly order: its picture, the part's name, the approach in words and the
  placed parts it touches;
* ``bom.csv``: the bill of materials;
* ``step_NN.png``: one picture per step, by the project's renderer (``asmwarp.render``): the parts
  already placed in grey, the new part in its colour where its final approach begins, and an
  arrow along that approach (the path of the part's bounding-box centre, projected).

The words come from the step's actions. An assembly step replays a removal backwards
(``asmwarp.reverse``): a removal push along +z is an insertion along -z, and a removal torque is a
turn the other way. Turns are measured from the frames (the rotation accumulated about the
action's axis) and named as seen from the positive end of the axis looking back at the part
(about Z: seen from above). Consecutive actions of one kind along one axis read as one motion.

The bill of materials counts identical parts: parts whose volume, surface area and sorted
principal moments of inertia agree within ``bom_rtol`` (identical up to a rigid motion; a
mirrored copy counts as the same part). A group is named by its members' product name, their ids
less only the instance suffix a STEP or USD import adds to a repeated name (``item_name``).
"""

from __future__ import annotations

import argparse
import csv
import html
import io
import math
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly, InputError
from asmwarp.instructions_text import (
    BomRow,
    InstructionsConfig,
    Motion,
    axis_name,
    bill_of_materials,
    sentence,
    standing_note,
    step_motions,
)
from asmwarp.io import atomic_write_bytes
from asmwarp.kernels.render import Camera
from asmwarp.plan import Plan, Step
from asmwarp.render import (
    box_centres,
    box_corners,
    frame_camera,
    load_plan_and_assembly,
    part_colors,
    part_meshes,
    plan_steps,
    render_views,
    rgb255,
    step_colors,
)
from asmwarp.status import OK_STATUSES, Status

GENERATOR = "asmwarp instructions"
"""The page's ``<meta name="generator">``: marks a folder this module may replace."""
HTML_FILE = "index.html"
MARKDOWN_FILE = "instructions.md"
BOM_FILE = "bom.csv"
IMAGE_DIGITS = 2
"""Least digits of the step number in a picture's name (step_01.png), so that names sort."""
FOLDER_MODE = 0o755
"""Mode of the folder written (mkdtemp's own 0700 would hide it from other users)."""

PAGE_CSS = """
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; padding: 0 1em; color: #222;
       overflow-wrap: anywhere; }
table { border-collapse: collapse; margin: 1em 0; display: block; max-width: 100%; overflow-x: auto; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: left; }
.step { border-top: 1px solid #ccc; padding: 1em 0; overflow: hidden; }
.step img { float: left; margin-right: 1.5em; border: 1px solid #ddd; max-width: 100%; height: auto; }
.note { color: #555; font-size: 0.9em; }
.warning { color: #a00; }
.hold { color: #a50; font-weight: bold; }
@media (max-width: 40em) { body { margin: 1em auto; } .step img { float: none; margin: 0 0 0.5em 0; } }
"""
"""Style of ``index.html``, inside the page so that it needs no other file. On a phone's width
(under 40em) pictures stack above their text and shrink to the page, long names wrap, and a
wide table scrolls within itself: nothing runs past the right edge."""


# --------------------------------------------------------------------------------------------
# contacts


class PartDistances:
    """Exact closest distances between the parts of an assembly in their assembled poses
    (python-fcl through trimesh), one collision manager per part, built when first asked for."""

    def __init__(self, assembly: Assembly):
        self.assembly = assembly
        self.managers: dict[str, trimesh.collision.CollisionManager] = {}

    def between(self, a: str, b: str) -> float:
        """Closest distance between parts ``a`` and ``b`` [input units]; 0 where they overlap."""
        if b not in self.managers:
            manager = trimesh.collision.CollisionManager()
            manager.add_object(b, self.assembly.parts[self.assembly.index(b)].mesh)
            self.managers[b] = manager
        return float(self.managers[b].min_distance_single(self.assembly.parts[self.assembly.index(a)].mesh))


def touching(assembly: Assembly, parts: list[str], placed: list[str], tolerance: float,
             distances: PartDistances | None = None) -> list[str]:
    """The ``placed`` parts that any of ``parts`` comes closer to than ``tolerance`` [input
    units], all in their assembled poses, in the order of ``placed``. ``distances`` may carry
    the collision managers of earlier calls on the same assembly."""
    distances = distances or PartDistances(assembly)
    return [q for q in placed if any(distances.between(p, q) <= tolerance for p in parts)]


# --------------------------------------------------------------------------------------------
# the sheet


@dataclass
class InstructionStep:
    """One assembly step as the sheet shows it."""

    number: int
    """Position in assembly order, from 1."""
    parts: list[str]
    """The part ids placed (one part, or a group placed as one body)."""
    items: list[int]
    """The bill-of-materials item of each part."""
    status: Status
    """The plan step's status."""
    motions: list[Motion]
    touches: list[str]
    """Parts already placed that the new part touches in the assembled state."""
    image: str
    """File name of the picture, in the sheet's folder."""
    approach_frame: int
    """The frame pictured: where the final approach begins (the first force or torque action)."""
    view: int = 0
    """Index of the ``InstructionsConfig.view_directions`` the picture is drawn from."""
    visible_share: float = 1.0
    """The new part's pixels in its picture over its pixels drawn alone from the same view [-]."""
    see_through: bool = False
    """The parts in front of it are drawn see-through (no view showed half of it)."""
    inset: bool = False
    """The picture has a close-up inset of where it goes (it covers little of the picture)."""
    held: list[str] = field(default_factory=list)
    """Placed parts to hold while this one goes in (a gravity-aware plan's ``stability``)."""

    @property
    def hold_note(self) -> str:
        """What to hold during the step, in words (empty when nothing)."""
        if not self.held:
            return ""
        return f"Hold {', '.join(self.held)} in place (marked in the picture) until this step is done: it does not stand alone."

    @property
    def directions(self) -> str:
        return sentence(self.motions)

    @property
    def view_note(self) -> str:
        """How the picture shows the new part, in words."""
        extras = ([f"seen from view {self.view + 1}"] if self.view else []) + \
            (["the parts in front of it see-through"] if self.see_through else []) + \
            (["a close-up of where it goes at the top right"] if self.inset else [])
        return f"Picture: {round(100 * self.visible_share)}% of the new part in view" + \
            "".join(f"; {e}" for e in extras) + "."


@dataclass
class InstructionSheet:
    """Everything an instruction sheet says (``instruction_sheet``), before it is written."""

    title: str
    source: str
    """Where the assembly came from (the plan's ``assembly.source``)."""
    units: str
    """Name of the input's length unit ("input units" when the input names none)."""
    base: list[str]
    """The parts no step moves: in place from the start."""
    bom: list[BomRow]
    steps: list[InstructionStep] = field(default_factory=list)
    one_piece: list[str] = field(default_factory=list)
    """A line per rigid group of the plan (``sequence.rigid_groups``): parts that come as one
    piece, and why."""
    standing: str = ""
    """A gravity-aware plan's ground pose, base part and grippers, in words (empty otherwise)."""


def _is_axis(value) -> bool:
    """Whether ``value`` is three finite numbers, not all zero."""
    try:
        axis = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        return False
    return axis.shape == (3,) and bool(np.all(np.isfinite(axis))) and bool(np.any(axis))


def _approach_frame(step: Step, nframes: int) -> int:
    """The first frame of the step's first force or torque action (its last frame if none)."""
    starts = [int(a["start_frame"]) for a in step.actions if a.get("kind") in ("force", "torque")]
    return min(min(starts, default=nframes - 1), nframes - 1)


def instruction_sheet(plan: Plan | dict, assembly: Assembly, *, source: str = "<plan>",
                      config: InstructionsConfig = InstructionsConfig()) -> InstructionSheet:
    """The content of the instruction sheet of a plan's ``assembly_steps`` (no pictures yet).

    Args:
        plan: a plan (or its JSON) with ``assembly_steps``.
        assembly: its assembly, in the input frame and units.
        source: how errors name the plan (its file).
        config: tolerances and wording.
    Raises:
        InputError: the plan has no assembly steps, or they are malformed, naming ``source``.
    """
    plan = Plan.of(plan, source)
    raw = plan.assembly_steps
    if not raw:
        raise InputError(source, "has no assembly_steps (plan it with 'asmwarp plan', without --no-assembly)")
    # parts and poses are checked as the pictures read them; axes here
    plan_steps(plan, assembly, "assembly", source)
    for number, step in enumerate(raw, start=1):
        for k, action in enumerate(step.actions):
            if action.get("kind") in ("force", "torque") and not _is_axis(action.get("axis")):
                raise InputError(source, f"assembly_steps step {number} action {k} has no finite non-zero axis")
    stepped = [p for step in raw for p in step.parts]
    universe = [p for p in assembly.part_ids if p in set(plan.parts or assembly.part_ids)]
    base = [p for p in universe if p not in stepped]
    bom = bill_of_materials(assembly, order=base + stepped, config=config)
    item = {pid: row.item for row in bom for pid in row.parts}
    lo, hi = assembly.bounds()
    tolerance = config.touch_tolerance * float(np.linalg.norm(hi - lo))
    distances = PartDistances(assembly)
    digits = max(IMAGE_DIGITS, len(str(len(raw))))
    placed = list(base)
    info = plan.assembly
    groups = (plan.extra.get("sequence") or {}).get("rigid_groups") or []
    sheet = InstructionSheet(title=f"Assembly instructions: {assembly.name}", source=str(info.get("source", assembly.name)),
                             units=str(info.get("units") or assembly.meta.get("units", "input units")), base=base, bom=bom,
                             one_piece=[f"{g['name']} ({', '.join(g['parts'])}) comes as one piece: {g['why']}."
                                        for g in groups])
    sheet.standing = standing_note(plan.extra.get("gravity"), plan.extra.get("max_grippers"), config)
    for number, step in enumerate(raw, start=1):
        parts = list(step.parts)
        box = np.concatenate([assembly.parts[assembly.index(p)].mesh.bounds for p in parts])
        body_lo, body_hi = box.min(axis=0), box.max(axis=0)
        motions = step_motions(step, centre=0.5 * (body_lo + body_hi), size=float(np.linalg.norm(body_hi - body_lo)),
                               config=config)
        sheet.steps.append(InstructionStep(
            number=number, parts=parts, items=[item[p] for p in parts], status=step.status,
            motions=motions, touches=touching(assembly, parts, placed, tolerance, distances),
            image=f"step_{number:0{digits}d}.png", approach_frame=_approach_frame(step, max(len(step.frames), 1)),
            held=list((step.extra.get("stability") or {}).get("held", []))))
        if step.status in OK_STATUSES + (Status.UNPLANNED,):
            placed += parts
    return sheet


def _arrow(draw: ImageDraw.ImageDraw, pixels: np.ndarray, config: InstructionsConfig) -> None:
    """A polyline through ``pixels`` (N, 2) with an arrowhead at its end, unless it is too short."""
    pixels = pixels[np.isfinite(pixels).all(axis=1)]
    if len(pixels) < 2 or np.linalg.norm(np.diff(pixels, axis=0), axis=1).sum() < config.min_arrow_length:
        return
    color = rgb255(config.arrow_color)
    tip = pixels[-1]
    # the head points along the last stretch at least a head's length long (the last frames
    # of an insertion may move by a pixel or less)
    far = np.flatnonzero(np.linalg.norm(pixels - tip, axis=1) >= config.arrow_head_length)
    tail = pixels[far[-1]] if len(far) else pixels[0]
    back = (tail - tip) / np.linalg.norm(tail - tip)
    half = math.radians(config.arrow_head_angle_deg)
    wings = [tip + config.arrow_head_length * (Rotation.from_rotvec([0, 0, s * half]).as_matrix()[:2, :2] @ back)
             for s in (1.0, -1.0)]
    # the shaft stops at the head's base, so that its width does not blunt the point
    shaft_end = tip + back * config.arrow_head_length * math.cos(half)
    keep = np.linalg.norm(pixels - tip, axis=1) > config.arrow_head_length * math.cos(half)
    shaft = [tuple(p) for p in pixels[keep]] + [tuple(shaft_end)]
    if len(shaft) > 1:
        draw.line(shaft, fill=color, width=config.arrow_width, joint="curve")
    draw.polygon([tuple(tip), tuple(wings[0]), tuple(wings[1])], fill=color)


@dataclass
class _View:
    """The best picture of one step found so far (``render_steps``)."""

    share: float
    """The new part's visible share [-]."""
    view: int
    """Index of its ``InstructionsConfig.view_directions``."""
    camera: Camera
    image: np.ndarray
    """(view_height, panel_width, 3) uint8 render."""
    seen: np.ndarray
    """(view_height, panel_width) part index at each pixel (-1: none)."""
    alone: np.ndarray
    """(view_height, panel_width) bool: the new part's pixels drawn alone."""


def render_steps(plan: Plan | dict, assembly: Assembly, sheet: InstructionSheet, *, source: str = "<plan>",
                 config: InstructionsConfig = InstructionsConfig(), device: str = "cpu") -> list[Image.Image]:
    """One picture per step of ``sheet``, each showing its step.

    Each shows the parts placed before the step in ``render.fixed_color``, the new part in its
    palette colour at the step's approach frame, and an arrow along the path of its
    bounding-box centre from there to its assembled pose. Every camera frames every part in its
    assembled pose and every new part at its approach frame. The new part's visible share is
    its pixels in the picture over its pixels drawn alone from the same view (the ray caster's
    part index per pixel); where it is below ``min_visible_share`` from the first of
    ``view_directions``, the others are tried and the best is kept, and where even that one
    hides it, the parts in front of it are drawn see-through. A new part that covers less than
    ``inset_share`` of its picture gets a close-up inset. Each step of ``sheet`` records its
    view, share, see-through and inset.

    Returns:
        ``panel_width`` x ``panel_height`` RGB images (the render fills the panel when
        ``render.label_height`` is 0).
    """
    rc = config.render
    steps = plan_steps(plan, assembly, "assembly", source)
    corners = box_corners(assembly)
    points = [corners[..., :3].reshape(-1, 3)]
    for info, step in zip(sheet.steps, steps):
        pose = step.poses[info.approach_frame]
        points.append(np.einsum("pij,pkj->pki", pose[step.moving], corners[step.moving])[..., :3].reshape(-1, 3))
    points = np.concatenate(points)
    colors = part_colors(assembly, rc)
    meshes = part_meshes(assembly, device)
    poses = np.stack([s.poses[info.approach_frame] for info, s in zip(sheet.steps, steps)])
    shade = np.stack([step_colors(s, colors, rc) for s in steps])
    for k, info in enumerate(sheet.steps):
        shade[k, [assembly.index(p) for p in info.held]] = config.held_color
    shown = np.stack([s.visible for s in steps])
    moving = np.stack([s.moving for s in steps])
    chosen: list[_View | None] = [None] * len(steps)
    for v, direction in enumerate(config.view_directions):
        todo = [k for k, c in enumerate(chosen) if c is None or c.share < config.min_visible_share]
        if not todo:
            break
        camera = frame_camera(points, replace(rc, view_direction=direction), rc.panel_width, rc.view_height)
        seen: list[np.ndarray] = []
        alone: list[np.ndarray] = []
        images = render_views(meshes, poses[todo], shade[todo], shown[todo], camera, rc, device=device, parts_seen=seen)
        render_views(meshes, poses[todo], shade[todo], shown[todo] & moving[todo], camera, rc, device=device,
                     parts_seen=alone)
        for k, image, index, solo in zip(todo, images, seen, alone):
            mask = solo >= 0
            share = float(np.isin(index[mask], np.flatnonzero(moving[k])).mean()) if mask.any() else 0.0
            if chosen[k] is None or share > chosen[k].share:
                chosen[k] = _View(share, v, camera, image, index, mask)
    centres = box_centres(assembly)
    pictures = []
    for k, (info, step) in enumerate(zip(sheet.steps, steps)):
        share, camera, view, index, mask = (chosen[k].share, chosen[k].camera, chosen[k].image, chosen[k].seen,
                                            chosen[k].alone)
        info.view, info.visible_share = chosen[k].view, share
        if share < config.min_visible_share:  # the parts in front of it, see-through
            front = np.setdiff1d(np.unique(index[mask]), np.flatnonzero(step.moving))
            hidden = shown[k].copy()
            hidden[front[front >= 0]] = False
            behind = render_views(meshes, poses[k:k + 1], shade[k:k + 1], hidden[None], camera, rc, device=device)[0]
            view = np.round(config.see_through * view + (1.0 - config.see_through) * behind).astype(np.uint8)
            info.see_through = True
        image = Image.new("RGB", (rc.panel_width, rc.panel_height), rgb255(rc.background))
        image.paste(Image.fromarray(view), (0, rc.label_height))
        parts = np.flatnonzero(step.moving)
        # a group moves as one body: the mean of its members' centres moves with its first member
        centre = centres[parts].mean(axis=0)
        path = step.poses[info.approach_frame:, parts[0]]
        world = path[:, :3, :3] @ centre + path[:, :3, 3]
        pixels, _ = camera.project(world, rc.panel_width, rc.view_height)
        # Pillow's integer coordinate c is the centre of pixel c; project's pixel c spans [c, c + 1)
        _arrow(ImageDraw.Draw(image), pixels - 0.5 + [0.0, rc.label_height], config)
        if 0 < mask.mean() < config.inset_share:
            _inset(image, mask, rc.label_height, config)
            info.inset = True
        pictures.append(image)
    return pictures


def _inset(image: Image.Image, mask: np.ndarray, top: int, config: InstructionsConfig) -> None:
    """Paste a close-up of the region around ``mask`` (the new part's pixels, drawn alone) into
    the picture's top right corner, framed, ``inset_width`` of the picture wide."""
    rows, cols = np.nonzero(mask)
    cy, cx = 0.5 * (rows.min() + rows.max()) + top, 0.5 * (cols.min() + cols.max())
    half = max(rows.max() - rows.min(), cols.max() - cols.min(), 2) * (0.5 + config.inset_margin)
    aspect = image.height / image.width
    box = (int(cx - half), int(cy - half * aspect), int(cx + half), int(cy + half * aspect))
    width = int(config.inset_width * image.width)
    close = image.crop(box).resize((width, max(1, int(width * aspect))), Image.Resampling.LANCZOS)
    x0 = image.width - close.width - 2
    image.paste(close, (x0, 2))
    ImageDraw.Draw(image).rectangle((x0 - 1, 1, image.width - 2, 2 + close.height), outline=rgb255(config.arrow_color))


def _size_text(size: tuple[float, ...]) -> str:
    return " \u00d7 ".join(f"{s:g}" for s in size)


def _part_label(pid: str, item: int, bom: list[BomRow]) -> str:
    """``bolt_2 (bolt, item 3)``, or ``base (item 1)`` for a part named as its row."""
    row = bom[item - 1]
    return f"{pid} (item {item})" if row.name == pid else f"{pid} ({row.name}, item {item})"


def markdown(sheet: InstructionSheet) -> str:
    """The sheet as Markdown, pictures by relative path."""
    lines = [f"# {sheet.title}", "", f"Source: `{sheet.source}`. Lengths in {sheet.units}. "
             "Turns are seen from the positive end of their axis, looking back at the part.", "",
             "## Bill of materials", "", f"| item | part | quantity | part ids | size [{sheet.units}] |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.item} | {r.name} | {r.count} | {', '.join(r.parts)} | {_size_text(r.size)} |" for r in sheet.bom]
    lines += [""] + [line for note in sheet.one_piece for line in (note, "")]
    lines += [f"Start with: {', '.join(sheet.base) or 'nothing'}.", ""] + ([sheet.standing, ""] if sheet.standing else [])
    for step in sheet.steps:
        names = ", ".join(_part_label(p, i, sheet.bom) for p, i in zip(step.parts, step.items))
        lines += [f"## Step {step.number}: {names}", "", f"![Step {step.number}]({step.image})", "", step.view_note, "",
                  step.directions, ""] + ([step.hold_note, ""] if step.held else [])
        if step.status not in OK_STATUSES:
            lines += [f"Warning: the plan did not find this step ({step.status}).", ""]
        lines += [f"Touches: {', '.join(step.touches) or 'nothing placed'}.", ""]
    return "\n".join(lines)


def page(sheet: InstructionSheet, config: InstructionsConfig = InstructionsConfig()) -> str:
    """The sheet as one HTML page: no script, no link out, the style sheet inside."""
    e = html.escape
    rc = config.render
    rows = "\n".join(f"<tr><td>{r.item}</td><td>{e(r.name)}</td><td>{r.count}</td><td>{e(', '.join(r.parts))}</td>"
                     f"<td>{e(_size_text(r.size))}</td></tr>" for r in sheet.bom)
    body = [f"<h1>{e(sheet.title)}</h1>",
            f"<p class=\"note\">Source: <code>{e(sheet.source)}</code>. Lengths in {e(sheet.units)}. Turns are "
            "seen from the positive end of their axis, looking back at the part.</p>",
            "<h2>Bill of materials</h2>",
            f"<table><tr><th>item</th><th>part</th><th>quantity</th><th>part ids</th><th>size [{e(sheet.units)}]</th>"
            f"</tr>\n{rows}\n</table>",
            *(f"<p class=\"note\">{e(note)}</p>" for note in sheet.one_piece),
            f"<p>Start with: {e(', '.join(sheet.base) or 'nothing')}.</p>",
            *([f"<p class=\"note\">{e(sheet.standing)}</p>"] if sheet.standing else [])]
    for step in sheet.steps:
        names = ", ".join(_part_label(p, i, sheet.bom) for p, i in zip(step.parts, step.items))
        warning = (f"<p class=\"warning\">Warning: the plan did not find this step ({e(step.status)}).</p>"
                   if step.status not in OK_STATUSES else "")
        body.append(f"<div class=\"step\" id=\"step-{step.number}\"><img src=\"{e(step.image)}\" width=\"{rc.panel_width}\" "
                    f"height=\"{rc.panel_height}\" alt=\"Step {step.number}: {e(names)}\">"
                    f"<h2>Step {step.number}: {e(names)}</h2><p class=\"note\">{e(step.view_note)}</p>"
                    f"<p class=\"directions\">{e(step.directions)}</p>{warning}"
                    + (f"<p class=\"hold\">{e(step.hold_note)}</p>" if step.held else "") +
                    f"<p>Touches: {e(', '.join(step.touches) or 'nothing placed')}.</p></div>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<meta name=\"generator\" content=\"{GENERATOR}\"><title>{e(sheet.title)}</title>"
            f"<style>{PAGE_CSS}</style></head>\n<body>\n" + "\n".join(body) + "\n</body></html>\n")


def bom_csv(sheet: InstructionSheet) -> str:
    """The bill of materials as CSV: item, part, quantity, part ids (space-separated), size."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["item", "part", "quantity", "part_ids", f"size_{sheet.units}"])
    for r in sheet.bom:
        writer.writerow([r.item, r.name, r.count, " ".join(r.parts), " x ".join(f"{s:g}" for s in r.size)])
    return out.getvalue()


def _check_destination(out_dir: Path) -> None:
    """Refuse to replace anything but an earlier instruction sheet (or an empty folder)."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise InputError(out_dir, "exists and is not a folder")
    index = out_dir / HTML_FILE
    ours = index.is_file() and f'name="generator" content="{GENERATOR}"' in index.read_text(errors="replace")
    if not ours and any(out_dir.iterdir()):
        raise InputError(out_dir, "exists and is not an instruction sheet folder (choose another --out)")


def _publish(staging: Path, out_dir: Path) -> None:
    """Move the finished ``staging`` folder to ``out_dir``, replacing an earlier one."""
    os.chmod(staging, FOLDER_MODE)
    if not out_dir.exists():
        os.rename(staging, out_dir)
        return
    old = out_dir.with_name(f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}")
    os.rename(out_dir, old)
    try:
        os.rename(staging, out_dir)
    except BaseException:
        os.rename(old, out_dir)
        raise
    shutil.rmtree(old, ignore_errors=True)


def write_instructions(plan: Plan | dict | str | os.PathLike, assembly: Assembly | None, out_dir: str | os.PathLike, *,
                       config: InstructionsConfig = InstructionsConfig(), device: str = "cpu") -> list[Path]:
    """Write the instruction sheet of a plan's assembly steps into the folder ``out_dir``.

    The folder is built beside ``out_dir`` under a hidden name and renamed into place when
    complete; an existing ``out_dir`` is replaced then, if it is empty or an earlier sheet.

    Args:
        plan: a plan, its JSON, or the path of a plan file with ``assembly_steps``.
        assembly: the plan's assembly, in its input frame and units; None loads it from the
            plan's ``assembly.source``.
        out_dir: the folder to write.
        config: pictures, tolerances and wording.
        device: Warp device that renders.
    Returns:
        The files written, in ``out_dir``: ``index.html``, ``instructions.md``, ``bom.csv``, then
        the step pictures in order.
    Raises:
        InputError: the plan has no assembly steps or is malformed, or ``out_dir`` is something
            else than an earlier sheet, naming the file and the reason.
    """
    plan, assembly, source = load_plan_and_assembly(plan, assembly)
    out_dir = Path(out_dir)
    _check_destination(out_dir)
    sheet = instruction_sheet(plan, assembly, source=source, config=config)
    images = render_steps(plan, assembly, sheet, source=source, config=config, device=device)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        files = {HTML_FILE: page(sheet, config).encode(), MARKDOWN_FILE: markdown(sheet).encode(),
                 BOM_FILE: bom_csv(sheet).encode()}
        for step, image in zip(sheet.steps, images):
            buf = io.BytesIO()
            image.save(buf, format="PNG")
            files[step.image] = buf.getvalue()
        for name, data in files.items():
            atomic_write_bytes(staging / name, data)
        _publish(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return [out_dir / name for name in files]


# --------------------------------------------------------------------------------------------
# command line


EXAMPLE = """example:
  asmwarp plan bolts.step --out plan.json && asmwarp instructions plan.json --out sheet/
  (open sheet/index.html: it needs no network)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``asmwarp instructions``."""
    parser.add_argument("plan", help="a plan file with assembly_steps (from 'asmwarp plan')")
    parser.add_argument("--out", required=True, help="folder to write: index.html, instructions.md, bom.csv and "
                        "one PNG per step (an earlier sheet there is replaced)")
    parser.add_argument("--assembly", default=None, help="the plan's assembly: a folder, a USD or a STEP file "
                        "(default: the one the plan names)")
    parser.add_argument("--device", default=None, help="Warp device that renders: cpu, cuda or cuda:N (default: "
                        "cuda when present, else cpu)")


def run_cli(args: argparse.Namespace) -> int:
    """``asmwarp instructions``: returns the exit code 0; bad input raises InputError (exit 2)."""
    from asmwarp.simulation import resolve_device

    device = resolve_device(args.device)
    plan = Plan.read(args.plan)
    assembly = plan.load_assembly(args.assembly)
    files = write_instructions(plan, assembly, args.out, config=InstructionsConfig(), device=device)
    pictures = [f for f in files if f.suffix == ".png"]
    print(f"instructions for {assembly.name!r}: {len(pictures)} step(s) -> {files[0]}")
    return 0


__all__ = ["BomRow", "InstructionSheet", "InstructionStep", "InstructionsConfig", "Motion", "PartDistances",
           "add_arguments", "axis_name", "bill_of_materials", "instruction_sheet", "markdown", "page", "render_steps",
           "run_cli", "step_motions", "touching", "write_instructions"]
