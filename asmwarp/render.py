"""Pictures of plans and assemblies with no display: contact sheets, animated GIFs, exploded views.

Images come from the ray-casting kernel (``asmwarp.kernels.render``) on the CPU or a GPU, with no
OpenGL, X server or ffmpeg. Pillow draws the paths and labels and writes PNG and GIF files.

What a plan's picture shows follows the checker's reading of the plan (``asmwarp.check``): in the
disassembly, the parts removed by earlier successful steps are gone; in the assembly, the parts no
assembly step moves (the base) are in place from the start and each successful step adds its
parts. The moving parts are drawn in their own colour (a fixed palette, by position in the
assembly), the others grey. One camera frames every pose of every frame, so nothing leaves the
picture and all panels and GIF frames share one view.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp
from PIL import Image, ImageDraw, ImageFont

from asmwarp.assembly import Assembly, InputError
from asmwarp.io import atomic_write_bytes
from asmwarp.kernels.render import Camera, render
from asmwarp.plan import PHASE_KEYS, Plan
from asmwarp.status import OK_STATUSES, Status

TABLEAU_10 = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
"""Tableau 10 without its grey (which would read as a fixed part) [RGB in 0..1]."""


@dataclass(frozen=True, kw_only=True)
class RenderConfig:
    """How pictures are drawn. Colours are RGB in [0, 1]; directions need not be unit."""

    panel_width: int = 320
    """Width of a contact-sheet panel, a GIF frame and the exploded view [px]."""
    panel_height: int = 240
    """Height of a panel, its label strip included [px]."""
    label_height: int = 16
    """Height of the label strip at the top of a panel [px]; the render fills the rest."""
    sheet_columns: int = 3
    """Panels per row of a contact sheet [-]; a plan with fewer steps gets one shorter row."""
    projection: str = "perspective"
    """``"perspective"`` (pinhole) or ``"orthographic"``."""
    fov_deg: float = 30.0
    """Vertical field of view of the perspective camera [deg]."""
    view_direction: tuple[float, float, float] = (1.0, -1.5, 1.0)
    """From the scene's centre towards the eye, world frame [-]: front right and above, for an
    assembly whose up is +z (the built-in fixtures, and the paper's data)."""
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """World direction shown upwards in the image [-]; not parallel to ``view_direction``."""
    margin: float = 0.06
    """Fraction of the image's half-width and half-height left free at each edge [-]."""
    light: tuple[float, float, float] = (-0.4, 0.6, 1.0)
    """Direction towards the key light in the camera frame (right, up, towards the viewer) [-]:
    from the upper left behind the viewer, so the faces of a box seen in 3/4 view differ."""
    ambient: float = 0.35
    """Light on every face whatever its orientation [-]."""
    diffuse: float = 0.65
    """Weight of the key light's Lambert term [-]; ambient + diffuse = 1 keeps colours unclipped."""
    supersample: int = 2
    """Rays per pixel along each axis, box-filtered to the pixel (anti-aliasing) [-]."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Colour where no part is seen."""
    fixed_color: tuple[float, float, float] = (0.72, 0.72, 0.72)
    """Colour of the parts that do not move in a plan picture."""
    palette: tuple[tuple[float, float, float], ...] = TABLEAU_10
    """Part colours, by the part's position in the assembly, cycled when there are more parts."""
    outline_color: tuple[float, float, float] = (0.2, 0.2, 0.2)
    """Colour of silhouettes and of the edges between parts (one supersampled ray wide)."""
    path_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Colour of a moving part's centre path on a contact sheet."""
    path_width: int = 2
    """Width of the centre path [px]; 0 draws none."""
    text_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Colour of labels."""
    text_padding: int = 3
    """Space between a label and the panel's left and top edges [px]."""
    gif_frame_ms: int = 100
    """Duration of one GIF frame [ms]."""
    gif_end_ms: int = 1000
    """Duration of the last GIF frame, so the end state can be seen [ms]."""
    gif_max_frames: int = 60
    """A plan with more frames is subsampled evenly to this many, first and last kept [-]."""
    explode_factor: float = 1.0
    """Exploded view: each part moves by this times its centre's offset from the assembly's
    centre (bounding-box centres) [-]; 0 draws the assembled state."""
    max_batch_pixels: int = 1 << 22
    """Rays per kernel launch at most (supersampled) [-]: 16 bytes each of device buffers, so
    64 MiB; a launch batches as many whole images as fit."""

    def __post_init__(self):
        if min(self.panel_width, self.panel_height, self.supersample, self.sheet_columns,
               self.gif_max_frames, self.max_batch_pixels) < 1:
            raise ValueError("panel sizes, supersample, sheet_columns, gif_max_frames and max_batch_pixels "
                             "must be >= 1")
        if not 0 <= self.label_height < self.panel_height:
            raise ValueError(f"label_height {self.label_height} must lie in [0, panel_height)")
        if self.projection not in ("perspective", "orthographic"):
            raise ValueError(f"projection must be 'perspective' or 'orthographic', got {self.projection!r}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"fov_deg must lie in (0, 180), got {self.fov_deg}")
        if not 0.0 <= self.margin < 1.0:
            raise ValueError(f"margin must lie in [0, 1), got {self.margin}")
        if not self.palette:
            raise ValueError("palette is empty")
        if np.linalg.norm(np.cross(self.view_direction, self.up)) == 0.0:
            raise ValueError(f"view_direction {self.view_direction} is parallel to up {self.up}")

    @property
    def view_height(self) -> int:
        """Height of the rendered part of a panel, below its label strip [px]."""
        return self.panel_height - self.label_height


# --------------------------------------------------------------------------------------------
# scene


def part_colors(assembly: Assembly, config: RenderConfig) -> np.ndarray:
    """(nparts, 3) float RGB of each part: the palette by part position, cycled."""
    palette = np.asarray(config.palette, np.float64)
    return palette[np.arange(len(assembly.parts)) % len(palette)]


def part_meshes(assembly: Assembly, device: str) -> list[wp.Mesh]:
    """One ``wp.Mesh`` per part, in its assembled-state coordinates."""
    return [
        wp.Mesh(
            points=wp.array(np.asarray(p.mesh.vertices, np.float32), dtype=wp.vec3, device=device),
            indices=wp.array(np.asarray(p.mesh.faces, np.int32).ravel(), dtype=wp.int32, device=device),
        )
        for p in assembly.parts
    ]


def box_corners(assembly: Assembly) -> np.ndarray:
    """(nparts, 8, 4) homogeneous corners of each part's bounding box [unit]."""
    bounds = np.array([p.mesh.bounds for p in assembly.parts])
    pick = np.array([[(c >> axis) & 1 for axis in range(3)] for c in range(8)])
    corners = np.where(pick[None], bounds[:, 1, None, :], bounds[:, 0, None, :])
    return np.concatenate([corners, np.ones(corners.shape[:2] + (1,))], axis=2)


def box_centres(assembly: Assembly) -> np.ndarray:
    """(nparts, 3) centre of each part's bounding box [unit]."""
    return np.array([p.mesh.bounds.mean(axis=0) for p in assembly.parts])


def frame_camera(points: np.ndarray, config: RenderConfig, width: int, height: int) -> Camera:
    """The camera of ``config`` that sees every point, centred on their bounding box.

    Args:
        points: (N, 3) world positions that must be in the picture [unit].
        config: view direction, up, projection, field of view and margin.
        width, height: size of the rendered image [px].
    Returns:
        A perspective camera at the least distance, along the view direction from the box's
        centre, that keeps every point within the margin; or an orthographic one just large
        enough, with its eye in front of every point.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    back = np.asarray(config.view_direction, np.float64)
    back /= np.linalg.norm(back)
    probe = Camera(eye=tuple(centre + back), target=tuple(centre), up=config.up, fov_deg=config.fov_deg)
    right, up, _ = probe.basis()
    rel = points - centre
    x, y, z = rel @ right, rel @ up, rel @ back
    fill = 1.0 - config.margin
    if config.projection == "orthographic":
        half_h = max(float(np.abs(y).max()), float(np.abs(x).max()) * height / width) / fill
        # rays start on the eye's plane: put it a box diagonal in front of the nearest point
        front = float(z.max()) + float(np.linalg.norm(hi - lo))
        return Camera(eye=tuple(centre + front * back), target=tuple(centre), up=config.up, fov_deg=config.fov_deg,
                      ortho_height=2.0 * half_h)
    half_w, half_h = probe.half_extent(width, height)
    # a point at (x, y, z) projects inside the filled part of the image when the eye's distance d
    # from the centre satisfies |x| <= fill * half_w * (d - z), and likewise for y
    dist = float(np.max(z + np.maximum(np.abs(x) / (fill * half_w), np.abs(y) / (fill * half_h))))
    return Camera(eye=tuple(centre + dist * back), target=tuple(centre), up=config.up, fov_deg=config.fov_deg)


def render_views(meshes: list[wp.Mesh], poses: np.ndarray, colors: np.ndarray, visible: np.ndarray,
                  camera: Camera, config: RenderConfig, *, device: str, parts_seen: list | None = None) -> np.ndarray:
    """(nimage, view_height, panel_width, 3) uint8 renders: supersampled, outlined, box-filtered.

    poses: (nimage, nparts, 4, 4) part -> world; colors: (nimage, nparts, 3); visible:
    (nimage, nparts) bool. Launches batch as many whole images as ``max_batch_pixels`` allows.
    ``parts_seen``, when given, gets each image's (view_height, panel_width) int32 map of the
    part seen at each pixel (the ray caster's part index at the first supersample; -1: none).
    """
    ss = config.supersample
    width, height = config.panel_width, config.view_height
    per_image = width * height * ss * ss
    batch = max(1, config.max_batch_pixels // per_image)
    outline = np.asarray(config.outline_color, np.float32)
    out = np.empty((len(poses), height, width, 3), np.uint8)
    for start in range(0, len(poses), batch):
        sl = slice(start, start + batch)
        rgb, index = render(meshes, poses[sl], colors[sl], camera, width * ss, height * ss, visible=visible[sl],
                            light=config.light, ambient=config.ambient, diffuse=config.diffuse,
                            background=config.background, device=device)
        if parts_seen is not None:
            parts_seen.extend(index[:, ::ss, ::ss])
        edge = np.zeros(index.shape, bool)
        edge[:, :, :-1] |= index[:, :, :-1] != index[:, :, 1:]
        edge[:, :-1, :] |= index[:, :-1, :] != index[:, 1:, :]
        rgb[edge] = outline
        rgb = rgb.reshape(len(rgb), height, ss, width, ss, 3).mean(axis=(2, 4))
        out[sl] = np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
    return out


# --------------------------------------------------------------------------------------------
# plans


@dataclass
class PlanStep:
    """One step of a plan, ready to draw. nparts is the assembly's part count."""

    number: int
    """Position in its list, from 1."""
    parts: list[str]
    """The moving part ids."""
    status: Status
    """The step's status as the plan states it."""
    actions: list[tuple[int, int, str]]
    """(start_frame, end_frame, label) of each action, in order."""
    poses: np.ndarray
    """(nframe, nparts, 4, 4) part -> world of every part at every frame [unit]."""
    visible: np.ndarray
    """(nparts,) bool: the parts in the picture during this step (moving ones included)."""
    moving: np.ndarray
    """(nparts,) bool: the moving parts."""


def load_plan_and_assembly(plan: Plan | dict | str | os.PathLike,
                           assembly: Assembly | None) -> tuple[Plan, Assembly, str]:
    """(the plan, its assembly, the name errors give the plan) of a Plan, a plan's JSON or a plan
    file; None for ``assembly`` loads the one the plan names. Raises InputError."""
    plan, source = Plan.load(plan)
    return plan, plan.load_assembly() if assembly is None else assembly, source


def plan_steps(plan: Plan | dict, assembly: Assembly, phase: str, source: str) -> list[PlanStep]:
    """The steps of ``phase``, each with every part's pose at every frame. Raises InputError
    where the plan's parts or poses are not the assembly's."""
    plan = Plan.of(plan, source)
    raw = plan.steps(phase, source)
    key = PHASE_KEYS[phase]
    if not raw:
        raise InputError(source, f"has no {key} steps to render")
    ids = assembly.part_ids
    index = {pid: i for i, pid in enumerate(ids)}
    if plan.parts:
        unknown = [p for p in plan.parts if p not in index]
        if unknown:
            raise InputError(source, f"names parts {', '.join(unknown)} that assembly {assembly.name!r} lacks "
                                     f"(parts: {', '.join(ids)})")
        universe = [p for p in ids if p in set(plan.parts)]
    else:
        universe = list(ids)
    shown = set(universe) if phase == "disassembly" else set(universe) - {p for step in raw for p in step.parts}
    steps = []
    for number, step in enumerate(raw, start=1):
        where = f"{key} step {number}"
        unknown = [p for p in step.parts if p not in index]
        if unknown:
            raise InputError(source, f"{where} moves {', '.join(unknown)}, not in assembly {assembly.name!r}")
        # a step that saved no frame (an error) shows its parts in place
        poses = np.tile(np.eye(4), (max(len(step.frames), 1), len(ids), 1, 1))
        for f, frame in enumerate(step.frames):
            for pid, matrix in frame.items():
                if pid not in index:
                    raise InputError(source, f"{where} frame {f} poses {pid!r}, not in assembly {assembly.name!r}")
                poses[f, index[pid]] = matrix
        actions = [(a["start_frame"], a["end_frame"], str(a.get("label", a.get("kind", "?")))) for a in step.actions]
        moving = np.isin(ids, step.parts)
        steps.append(PlanStep(number=number, parts=list(step.parts), status=step.status, actions=actions,
                              poses=poses, visible=np.isin(ids, sorted(shown)) | moving, moving=moving))
        if step.status in OK_STATUSES + (Status.UNPLANNED,):
            shown = shown - set(step.parts) if phase == "disassembly" else shown | set(step.parts)
    return steps


def plan_camera(plan: dict | str | os.PathLike, assembly: Assembly | None = None, *, phase: str = "disassembly",
                config: RenderConfig = RenderConfig()) -> Camera:
    """The camera of a plan's pictures: it frames every shown part at every frame of ``phase``.

    Args:
        plan: a plan dict, or the path of a plan file.
        assembly: the plan's assembly; None loads it from ``plan["assembly"]["source"]``.
        phase: ``"disassembly"`` or ``"assembly"`` (the plan's ``assembly_steps``).
        config: view and image size (the view is ``panel_width`` x ``view_height``).
    Raises:
        InputError: the plan or its assembly is malformed, naming the plan file and the reason.
    """
    plan, assembly, source = load_plan_and_assembly(plan, assembly)
    return _steps_camera(plan_steps(plan, assembly, phase, source), assembly, config)


def _prepare(plan, assembly: Assembly | None, phase: str,
             config: RenderConfig) -> tuple[Assembly, list[PlanStep], Camera, np.ndarray]:
    """(assembly, the phase's steps, one camera framing them all, part colours) of a plan."""
    plan, assembly, source = load_plan_and_assembly(plan, assembly)
    steps = plan_steps(plan, assembly, phase, source)
    return assembly, steps, _steps_camera(steps, assembly, config), part_colors(assembly, config)


def _steps_camera(steps: list[PlanStep], assembly: Assembly, config: RenderConfig) -> Camera:
    corners = box_corners(assembly)
    points = [np.einsum("fpij,pkj->fpki", s.poses[:, s.visible], corners[s.visible])[..., :3].reshape(-1, 3)
              for s in steps]
    return frame_camera(np.concatenate(points), config, config.panel_width, config.view_height)


def step_colors(step: PlanStep, colors: np.ndarray, config: RenderConfig) -> np.ndarray:
    """(nparts, 3): the moving parts in their colour, the others grey."""
    return np.where(step.moving[:, None], colors, np.asarray(config.fixed_color, np.float64))


def _font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    """Pillow's built-in font: no font file to find on the machine."""
    return ImageFont.load_default()


def _fit(draw: ImageDraw.ImageDraw, text: str, font, width: float) -> str:
    """``text``, cut short with '...' so that it fits in ``width`` [px]."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "...", font=font) > width:
        text = text[:-1]
    return text + "..."


def rgb255(color: Sequence[float]) -> tuple[int, int, int]:
    return tuple(round(255.0 * float(c)) for c in color)


def _panel(view: np.ndarray, label: str, config: RenderConfig) -> Image.Image:
    """A panel: the label strip above the ``view`` (view_height, panel_width, 3) uint8."""
    panel = Image.new("RGB", (config.panel_width, config.panel_height), rgb255(config.background))
    if config.label_height:
        draw = ImageDraw.Draw(panel)
        font = _font()
        text = _fit(draw, label, font, config.panel_width - 2 * config.text_padding)
        draw.text((config.text_padding, config.text_padding), text, fill=rgb255(config.text_color), font=font)
    # pasted after the text, so that a label taller than its strip is cut there
    panel.paste(Image.fromarray(view), (0, config.label_height))
    return panel


def _step_label(step: PlanStep, phase: str, count: int, labels: Sequence[str]) -> str:
    status = "" if step.status in OK_STATUSES else f" [{step.status}]"
    moves = f": {', '.join(labels)}" if labels else ""
    prefix = "" if phase == "disassembly" else "assembly "
    return f"{prefix}{step.number}/{count} {', '.join(step.parts)}{status}{moves}"


def _draw_paths(panel: Image.Image, step: PlanStep, centres: np.ndarray, camera: Camera, config: RenderConfig) -> None:
    """Draw each moving part's centre path over the panel's view."""
    if config.path_width <= 0:
        return
    draw = ImageDraw.Draw(panel)
    for part in np.flatnonzero(step.moving):
        world = step.poses[:, part, :3, :3] @ centres[part] + step.poses[:, part, :3, 3]
        pixel, _ = camera.project(world, config.panel_width, config.view_height)
        # Pillow's integer coordinate c is the centre of pixel c; project's pixel c spans [c, c + 1)
        pixel = pixel[np.isfinite(pixel).all(axis=1)] - 0.5 + [0.0, config.label_height]
        if len(pixel) > 1:
            draw.line([tuple(p) for p in pixel], fill=rgb255(config.path_color), width=config.path_width,
                      joint="curve")


def _write_png(image: Image.Image, path: str | os.PathLike) -> Path:
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return atomic_write_bytes(path, buf.getvalue())


def render_plan_sheet(plan: dict | str | os.PathLike, assembly: Assembly | None, path: str | os.PathLike, *,
                      phase: str = "disassembly", config: RenderConfig = RenderConfig(),
                      device: str = "cpu") -> Path:
    """A contact sheet PNG of a plan: one panel per step, all rendered in one batch.

    Each panel shows the step's moving parts in their colour and the other parts present in grey,
    the moving parts where they are farthest from the assembled state (a disassembly step's last
    frame, an assembly step's first), the path of each moving part's bounding-box centre over all
    the step's frames, and a label: step number, moving parts, status unless it succeeded, and
    action labels. Panels run left to right, ``config.sheet_columns`` to a row.

    Args:
        plan: a plan dict, or the path of a plan file (``asmwarp.plan/1``).
        assembly: the plan's assembly, in its input frame and units; None loads it from the
            plan's ``assembly.source``.
        path: the PNG to write (atomically: a temporary file in its folder, then a rename).
        phase: ``"disassembly"`` (the removal steps) or ``"assembly"`` (``assembly_steps``).
        config: sizes, view, colours.
        device: Warp device that renders.
    Returns:
        ``path``. The sheet is ``columns * panel_width`` x ``rows * panel_height`` px, with
        ``columns = min(steps, sheet_columns)`` and ``rows = ceil(steps / columns)``.
    Raises:
        InputError: the plan or its assembly is malformed, naming the plan file and the reason.
    """
    assembly, steps, camera, colors = _prepare(plan, assembly, phase, config)
    key = -1 if phase == "disassembly" else 0
    views = render_views(
        part_meshes(assembly, device),
        np.stack([s.poses[key] for s in steps]),
        np.stack([step_colors(s, colors, config) for s in steps]),
        np.stack([s.visible for s in steps]),
        camera, config, device=device,
    )
    columns = min(len(steps), config.sheet_columns)
    rows = -(-len(steps) // columns)
    sheet = Image.new("RGB", (columns * config.panel_width, rows * config.panel_height), rgb255(config.background))
    centres = box_centres(assembly)
    for i, (step, view) in enumerate(zip(steps, views)):
        panel = _panel(view, _step_label(step, phase, len(steps), [a[2] for a in step.actions]), config)
        _draw_paths(panel, step, centres, camera, config)
        sheet.paste(panel, ((i % columns) * config.panel_width, (i // columns) * config.panel_height))
    return _write_png(sheet, path)


def _active_label(step: PlanStep, frame: int) -> list[str]:
    """[label] of the action that moved the parts into ``frame`` (start_frame < frame <=
    end_frame), or [] for a frame no action reached (the step's first)."""
    for start, end, label in step.actions:
        if start < frame <= end:
            return [label]
    return []


def render_plan_gif(plan: dict | str | os.PathLike, assembly: Assembly | None, path: str | os.PathLike, *,
                    phase: str = "disassembly", config: RenderConfig = RenderConfig(),
                    device: str = "cpu") -> Path:
    """An animated GIF through every frame of every step of a plan, one camera for all.

    Frames beyond ``config.gif_max_frames`` are dropped evenly (the first and last are kept). Each
    frame is a panel as on the contact sheet, without the path, labelled with the action that
    drives it. All frames share one palette, so a pixel that does not change between frames
    keeps its colour exactly.

    Args:
        plan, assembly, phase, config, device: as for ``render_plan_sheet``.
        path: the GIF to write (atomically). It loops forever; each frame lasts
            ``gif_frame_ms``, the last ``gif_end_ms`` (Pillow merges equal consecutive frames,
            adding their durations).
    Returns:
        ``path``.
    Raises:
        InputError: the plan or its assembly is malformed, naming the plan file and the reason.
    """
    assembly, steps, camera, colors = _prepare(plan, assembly, phase, config)
    frames = [(s, f) for s in steps for f in range(len(s.poses))]
    if len(frames) > config.gif_max_frames:
        keep = np.unique(np.round(np.linspace(0, len(frames) - 1, config.gif_max_frames)).astype(int))
        frames = [frames[k] for k in keep]
    views = render_views(
        part_meshes(assembly, device),
        np.stack([s.poses[f] for s, f in frames]),
        np.stack([step_colors(s, colors, config) for s, _ in frames]),
        np.stack([s.visible for s, _ in frames]),
        camera, config, device=device,
    )
    panels = [np.asarray(_panel(view, _step_label(s, phase, len(steps), _active_label(s, f)), config))
              for (s, f), view in zip(frames, views)]
    # one palette from all frames at once, no dithering: equal RGB gives equal palette entries
    strip = Image.fromarray(np.concatenate(panels, axis=0)).quantize(method=Image.Quantize.MEDIANCUT)
    h = config.panel_height
    images = [strip.crop((0, k * h, config.panel_width, (k + 1) * h)) for k in range(len(panels))]
    durations = [config.gif_frame_ms] * (len(images) - 1) + [config.gif_end_ms]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0)
    return atomic_write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------------------------
# assemblies


def exploded_poses(assembly: Assembly, factor: float) -> np.ndarray:
    """(nparts, 4, 4) translations that push each part's bounding-box centre away from the
    assembly's bounding-box centre by ``factor`` [-] times their offset."""
    poses = np.tile(np.eye(4), (len(assembly.parts), 1, 1))
    poses[:, :3, 3] = factor * (box_centres(assembly) - assembly.bounds().mean(axis=0))
    return poses


def render_exploded(assembly: Assembly, path: str | os.PathLike, *, config: RenderConfig = RenderConfig(),
                    device: str = "cpu") -> Path:
    """A PNG of the assembly exploded (see ``exploded_poses``), each part in its own colour and
    labelled with its id at its centre, the assembly's name in the label strip.

    Args:
        assembly: the parts in their assembled poses.
        path: the PNG to write (atomically), ``panel_width`` x ``panel_height`` px.
        config: size, view, colours and ``explode_factor``.
        device: Warp device that renders.
    Returns:
        ``path``.
    """
    poses = exploded_poses(assembly, config.explode_factor)
    corners = np.einsum("pij,pkj->pki", poses, box_corners(assembly))[..., :3].reshape(-1, 3)
    camera = frame_camera(corners, config, config.panel_width, config.view_height)
    nparts = len(assembly.parts)
    view = render_views(part_meshes(assembly, device), poses[None], part_colors(assembly, config)[None],
                         np.ones((1, nparts), bool), camera, config, device=device)[0]
    panel = _panel(view, assembly.name, config)
    draw = ImageDraw.Draw(panel)
    font = _font()
    centres = box_centres(assembly) + poses[:, :3, 3]
    pixels, _ = camera.project(centres, config.panel_width, config.view_height)
    for part, (x, y) in zip(assembly.parts, pixels - 0.5 + [0.0, config.label_height]):
        box = draw.textbbox((x, y), part.id, font=font, anchor="mm")
        draw.rectangle(box, fill=rgb255(config.background))
        draw.text((x, y), part.id, fill=rgb255(config.text_color), font=font, anchor="mm")
    return _write_png(panel, path)


__all__ = [
    "RenderConfig",
    "exploded_poses",
    "frame_camera",
    "part_colors",
    "plan_camera",
    "render_exploded",
    "render_plan_gif",
    "render_plan_sheet",
]
