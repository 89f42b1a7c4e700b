"""USD output: a plan as one animated USD stage (issue 5).

The stage holds every part of the assembly, each posed over time by the plan's frames, the
motion path of each moving part's centre, a camera that frames all of it, and each step's time
range in the layer's custom data, so that a reviewer can scrub through the plan or jump to step k
in any USD viewer (``usdview``, Omniverse, Blender).

Conventions:

* **Stage**: Z up; ``metersPerUnit`` is the caller's ``meters_per_unit``, by default the unit the
  plan recorded from its input (a STEP file's, a USD stage's), else 1; lengths are the input
  assembly's own units and frame, like the plan's.
  The default prim is ``/Assembly``: ``/Assembly/Parts/<name>`` (an Xform per part, with the part's
  real id in its custom string attribute ``asmwarp:partId``) holding ``Mesh``,
  ``/Assembly/Paths/<phase>_<index:03d>`` (a ``BasisCurves`` per step) and ``/Assembly/Camera``.
  Prim names are part ids made valid with ``Tf.MakeValidIdentifier`` and unique with a ``_N``
  suffix.
* **Meshes** are the parts' vertices in their assembled-state coordinates, so a plan's 4x4 frame
  is exactly the part's local-to-world transform.
* **Time codes**: one time code per saved frame. A phase's steps follow each other, step k + 1's
  frame 0 ``UsdExportConfig.step_gap`` time codes after step k's last frame; the assembly range
  starts ``UsdExportConfig.phase_gap`` time codes after the disassembly range ends. The first
  time code is 0, and ``timeCodesPerSecond`` is ``UsdExportConfig.time_codes_per_second``.
* **Poses** are time samples of ``xformOp:translate`` (double3) and ``xformOp:orient`` (quatd)
  about a constant pivot at the part's centre of mass, ``xformOpOrder`` = translate,
  translate:pivot, orient, !invert!translate:pivot: world = T * P * R * P^-1 * local (column
  vectors), with T the centre's displacement. ``Gf.Quatd`` is real-first (w, x, y, z); Warp's
  and scipy's quaternions are (x, y, z, w). Consecutive samples of a part are sign-aligned, so
  USD's linear interpolation (lerp of translations, slerp of orientations) takes the short way
  between saved frames, with the centre of mass on a straight line: the motion ``asmwarp check``
  judges between two frames (for a group moved as one body the checker pivots about the group's
  centre, each prim here about its own).
* **Holds**: in each phase a part sits at the first frame of its first step in that phase until
  that step starts (the identity for a removal, its start pose for an assembly step) and keeps
  its last pose after its last step; a part that does not move in a phase stays at the identity.
  In the gap between the two ranges the removed parts glide from where the disassembly left them
  to their start poses.
* **Paths**: each step of two or more frames gets a linear ``BasisCurves`` with one curve per
  moving part, through its mesh's centroid (``trimesh.Trimesh.centroid``) carried by each frame,
  in world coordinates and the part's colour.
* **Camera**: ``/Assembly/Camera`` looks along ``UsdExportConfig.view_direction`` (by default
  from the front right, above) at the centre of the box around every part at every pose the
  plan gives it, from just far enough for that box, grown by ``frame_margin``, to fit the view.
* **Metadata**: ``customLayerData["asmwarp"]`` holds ``format``, ``plan_schema``, ``assembly``,
  ``plan_status``, ``order``, ``phases`` (``{phase: {start, end}}``), ``step_keys`` (the step
  keys in playback order) and ``steps`` (``{key: {phase, index, parts, status, actions, start,
  end, path}}``, keyed ``<phase>_<index:03d>``; ``actions`` are the action labels, ``path`` the
  step's BasisCurves prim or ``""``). Sdf has no list-of-dictionaries type, hence the keys.
* **Gravity** (a plan from ``plan --gravity``): each step's entry in ``steps`` also holds
  ``held``, the parts held while it moves; each part's Xform has a time-sampled bool
  ``asmwarp:held``, true over the steps that hold it, and its Mesh's display colour turns
  ``UsdExportConfig.held_color`` then; ``/Assembly/Ground`` is the ground plane (a square Mesh
  where the plan's ground pose puts z = 0, in the assembled frame); and ``customLayerData``'s
  ``gravity`` holds the ground pose, the base part and ``max_grippers``.
"""

from __future__ import annotations

import colorsys
import math
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.assembly import Assembly, InputError
from asmwarp.config import SimConfig
from asmwarp.parts import unique_names
from asmwarp.plan import PLAN_SCHEMA, Plan
from asmwarp.status import StrEnum
from asmwarp.usd_import import PART_ID_ATTR

USD_FORMAT = "asmwarp.usd/1"
"""Tag of the layer's ``customLayerData["asmwarp"]`` layout described in the module docstring."""

USD_OUTPUT_SUFFIXES = (".usda", ".usdc", ".usd")
"""Extensions ``export_usd`` writes: text, binary (crate), and ``.usd`` (crate, USD's default)."""


ROOT_NAME = "Assembly"
"""Name of the default prim."""

GOLDEN_CONJUGATE = (math.sqrt(5.0) - 1.0) / 2.0
"""Hue step between consecutive parts' colours [turns]: successive multiples stay far apart."""


class UsdExportOrder(StrEnum):
    """Which time ranges ``export_usd`` writes."""

    BOTH = "both"
    """The removals, then the assembly steps when the plan has them."""
    DISASSEMBLY = "disassembly"
    """The removal steps (``plan["disassembly"]``)."""
    ASSEMBLY = "assembly"
    """The assembly steps (``plan["assembly_steps"]``, from ``asmwarp plan``)."""


@dataclass(frozen=True, kw_only=True)
class UsdExportConfig:
    """Presentation of a plan as a USD stage: timing, colours, path curves and camera."""

    time_codes_per_second: float = 1.0 / SimConfig().planning_dt
    """Playback rate [time codes / s]; one saved frame per time code, so the default plays each
    push at its simulated speed (a frame is one planning step, 0.1 s)."""
    step_gap: int = 5
    """Time codes from a step's last frame to the next step's first [time codes]; everything
    holds in between, so consecutive steps read apart (half a second at the default rate)."""
    phase_gap: int = 10
    """Time codes from the last frame of the disassembly range to the first of the assembly
    range [time codes]; removed parts glide to their start poses in between."""
    color_saturation: float = 0.55
    """HSV saturation of the parts' display colours [-]."""
    color_value: float = 0.9
    """HSV value of the parts' display colours [-]."""
    path_width: float = 0.004
    """Width of the motion-path curves, as a fraction of the framed box's diagonal [-]."""
    view_direction: tuple[float, float, float] = (-1.0, 1.0, -0.7)
    """Direction the camera looks along, in the input frame (any length) [-]: from the front
    right (+x, -y), above, down onto the centre of everything the plan moves through."""
    focal_length: float = 50.0
    """Camera focal length [tenths of a stage unit]; USD's fallback."""
    horizontal_aperture: float = 20.955
    """Camera horizontal aperture [tenths of a stage unit]; USD's fallback (35 mm Academy)."""
    vertical_aperture: float = 15.2908
    """Camera vertical aperture [tenths of a stage unit]; USD's fallback (35 mm Academy)."""
    frame_margin: float = 0.1
    """Room left around the framed box: it is grown about its centre by this fraction before the
    camera fits it into the view [-]."""
    held_color: tuple[float, float, float] = (0.95, 0.6, 0.1)
    """Display colour of a part while a gravity-aware plan's step holds it [RGB in 0..1]."""
    ground_size: float = 1.5
    """Edge of the ground plane's square as a multiple of the framed box's diagonal [-]."""
    clip_slack: float = 2.0
    """The clipping range reaches this factor nearer and farther than the framed box's bounding
    sphere [-]."""

    def __post_init__(self):
        view = np.asarray(self.view_direction, dtype=np.float64)
        if view.shape != (3,) or not np.all(np.isfinite(view)) or not np.any(view[:2]):
            raise ValueError(f"view_direction must be a finite 3-vector off the Z (up) axis, got {self.view_direction}")
        if self.step_gap < 1 or self.phase_gap < 1:
            raise ValueError("step_gap and phase_gap must be at least 1 time code")


@dataclass
class _Span:
    """One step placed on the time line."""

    phase: str
    index: int
    parts: list[str]
    status: str
    labels: list[str]
    start: int
    """Time code of the step's frame 0."""
    frames: list[dict[str, np.ndarray]]
    """Per saved frame, moving part id -> (4, 4) frame [input units]."""
    held: list[str]
    """Parts held while the step moves (a gravity-aware plan's ``stability``), else empty."""

    @property
    def end(self) -> int:
        """Time code of the step's last frame (its start when it has none)."""
        return self.start + max(len(self.frames), 1) - 1

    @property
    def key(self) -> str:
        return f"{self.phase}_{self.index:03d}"


PIVOT_SUFFIX = "pivot"
"""Suffix of the translate op pair that puts a part's rotation about its centre of mass."""

def check_usd_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path when its extension is one ``export_usd`` writes; raises InputError."""
    path = Path(path)
    if path.suffix.lower() not in USD_OUTPUT_SUFFIXES:
        raise InputError(path, f"is not a USD file name (use one of {', '.join(USD_OUTPUT_SUFFIXES)})")
    return path


def _spans(plan: Plan, source: str, assembly: Assembly, order: str,
           config: UsdExportConfig) -> tuple[list[_Span], dict[str, tuple[int, int]]]:
    """The steps on the time line, and ``{phase: (first, last)}`` time codes of each phase."""
    if order not in UsdExportOrder.values():
        raise ValueError(f"unknown order {order!r}; use one of {', '.join(UsdExportOrder.values())}")
    phases = [order]
    if order == UsdExportOrder.BOTH:
        phases = [p for p in (UsdExportOrder.DISASSEMBLY, UsdExportOrder.ASSEMBLY)
                  if p == UsdExportOrder.DISASSEMBLY or plan.assembly_steps is not None]
    known = set(assembly.part_ids)
    spans, ranges, t = [], {}, 0
    for phase in phases:
        first = t
        for k, step in enumerate(plan.steps(phase, source)):
            unknown = [p for p in step.parts if p not in known]
            if unknown:
                raise InputError(source, f"{phase} step {k + 1} moves part(s) {', '.join(unknown)} that the assembly "
                                 f"{assembly.name!r} lacks")
            span = _Span(phase=phase, index=k, parts=list(step.parts), status=step.status.value,
                         labels=[str(a.get("label", a.get("kind", ""))) for a in step.actions],
                         start=t, frames=[{p: frame[p] for p in step.parts} for frame in step.frames],
                         held=list((step.extra.get("stability") or {}).get("held", [])))
            spans.append(span)
            t = span.end + config.step_gap
        last = spans[-1].end if spans and spans[-1].phase == phase else first
        ranges[phase] = (first, last)
        t = last + config.phase_gap
    return spans, ranges


def _keyframes(part_ids: list[str], spans: list[_Span], ranges: dict) -> dict[str, dict[int, np.ndarray]]:
    """Part id -> {time code: (4, 4) pose}, with the holds described in the module docstring."""
    keys: dict[str, dict[int, np.ndarray]] = {p: {} for p in part_ids}
    for phase, (first, last) in ranges.items():
        in_phase = [s for s in spans if s.phase == phase and s.frames]
        for pid in part_ids:
            moves = [s for s in in_phase if pid in s.parts]
            track = keys[pid]
            track[first] = moves[0].frames[0][pid] if moves else np.eye(4)
            for s in moves:
                for i, frame in enumerate(s.frames):
                    track[s.start + i] = frame[pid]
            track[last] = track[max(track)]
    return {p: dict(sorted(track.items())) for p, track in keys.items()}


def _orient(rotation: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """(4,) quaternion (w, x, y, z) of a (3, 3) rotation, sign-aligned with ``previous``
    (w, x, y, z) so that slerp between the two takes the short way."""
    wxyz = np.roll(Rotation.from_matrix(rotation).as_quat(), 1)  # scipy is (x, y, z, w)
    if previous is not None and float(np.dot(wxyz, previous)) < 0.0:
        wxyz = -wxyz
    return wxyz


def _colors(count: int, config: UsdExportConfig) -> list[tuple[float, float, float]]:
    """(count,) distinct RGB display colours in [0, 1], by golden-ratio hue steps."""
    return [colorsys.hsv_to_rgb((k * GOLDEN_CONJUGATE) % 1.0, config.color_saturation, config.color_value)
            for k in range(count)]


def _prim_names(part_ids: list[str]) -> dict[str, str]:
    """Part id -> a valid prim name, unique among them."""
    from pxr import Tf

    return dict(zip(part_ids, unique_names([Tf.MakeValidIdentifier(pid) for pid in part_ids])))


def _framed_box(assembly: Assembly, keys: dict[str, dict[int, np.ndarray]]) -> np.ndarray:
    """(2, 3) bounds of every part at every one of its key poses [input units]."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for part in assembly.parts:
        # the convex hull's vertices carry the same extremes as the whole mesh, at a fraction of the cost
        hull = part.mesh.convex_hull.vertices
        for pose in keys[part.id].values():
            world = hull @ pose[:3, :3].T + pose[:3, 3]
            lo, hi = np.minimum(lo, world.min(axis=0)), np.maximum(hi, world.max(axis=0))
    return np.array([lo, hi])


def _define_camera(stage, path, box: np.ndarray, config: UsdExportConfig) -> None:
    """A static camera looking along ``config.view_direction`` at the centre of ``box``, from
    just far enough for every corner of the box grown by ``config.frame_margin`` to be in view,
    and never from inside the box's bounding sphere (so that the near clipping plane is ahead)."""
    from pxr import Gf, UsdGeom

    centre = box.mean(axis=0)
    forward = np.asarray(config.view_direction, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    # corner q at distance d along -forward from the centre: depth (q - c).f + d, and it is in
    # view when |(q - c).right| <= depth * tan(half horizontal fov), alike vertically
    corners = centre + (1.0 + config.frame_margin) * (_corners(box) - centre)
    offset = corners - centre
    tan_h = config.horizontal_aperture / (2.0 * config.focal_length)
    tan_v = config.vertical_aperture / (2.0 * config.focal_length)
    fit = np.maximum(np.abs(offset @ right) / tan_h, np.abs(offset @ up) / tan_v) - offset @ forward
    radius = float(np.linalg.norm(offset, axis=1).max())
    distance = max(float(fit.max()), (1.0 + config.frame_margin) * radius)
    # a USD camera looks down its local -Z with +Y up: its columns are right, up and -forward
    wxyz = _orient(np.column_stack([right, up, -forward]))
    camera = UsdGeom.Camera.Define(stage, path)
    camera.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*(centre - distance * forward)))
    camera.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(float(wxyz[0]), Gf.Vec3d(*wxyz[1:])))
    camera.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    camera.CreateFocalLengthAttr(config.focal_length)
    camera.CreateHorizontalApertureAttr(config.horizontal_aperture)
    camera.CreateVerticalApertureAttr(config.vertical_aperture)
    camera.CreateClippingRangeAttr(Gf.Vec2f((distance - radius) / config.clip_slack,
                                            (distance + radius) * config.clip_slack))


def _corners(box: np.ndarray) -> np.ndarray:
    """(8, 3) corners of a (2, 3) axis-aligned box."""
    return np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _define_part(stage, path, part, color, keys: dict[int, np.ndarray], held: list[tuple[int, int]] = (),
                 held_color=None) -> None:
    """The part's Xform with its time-sampled translate and orient, and its Mesh child; over the
    ``held`` (start, end) time ranges its ``asmwarp:held`` is true and its colour ``held_color``."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    xform = UsdGeom.Xform.Define(stage, path)
    xform.GetPrim().CreateAttribute(PART_ID_ATTR, Sdf.ValueTypeNames.String, custom=True,
                                    variability=Sdf.VariabilityUniform).Set(part.id)
    body = part.mesh if part.mesh.is_volume else part.mesh.convex_hull
    com = np.asarray(body.center_mass, dtype=np.float64)
    translate = xform.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
    xform.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble, PIVOT_SUFFIX).Set(Gf.Vec3d(*com))
    orient = xform.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
    xform.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble, PIVOT_SUFFIX, isInverseOp=True)
    previous = None
    for time, pose in keys.items():
        previous = _orient(pose[:3, :3], previous)
        # pose x = R x + t = (R com + t - com) + com + R (x - com)
        translate.Set(Gf.Vec3d(*(pose[:3, :3] @ com + pose[:3, 3] - com)), Usd.TimeCode(time))
        orient.Set(Gf.Quatd(float(previous[0]), Gf.Vec3d(*previous[1:])), Usd.TimeCode(time))

    mesh = UsdGeom.Mesh.Define(stage, path.AppendChild("Mesh"))
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(part.mesh.vertices, dtype=np.float32))
    faces = np.asarray(part.mesh.faces, dtype=np.int32)
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.ravel()))
    # CAD parts have sharp edges: one face normal per face corner shades them flat and true
    normals = np.repeat(np.asarray(part.mesh.face_normals, dtype=np.float32), 3, axis=0)
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))
    shade = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant)
    shade.Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    if held:
        flag = xform.GetPrim().CreateAttribute("asmwarp:held", Sdf.ValueTypeNames.Bool, custom=True)
        flag.Set(False, Usd.TimeCode(0))
        shade.Set(Vt.Vec3fArray([Gf.Vec3f(*color)]), Usd.TimeCode(0))
        for start, end in held:  # bools and this colour are held, not interpolated, between samples
            for time, on in ((start, True), (end + 1, False)):
                flag.Set(on, Usd.TimeCode(time))
                shade.Set(Vt.Vec3fArray([Gf.Vec3f(*(held_color if on else color))]), Usd.TimeCode(time))


def _define_gravity(stage, root, plan: Plan, box: np.ndarray, config: UsdExportConfig) -> dict:
    """A gravity-aware plan's ground plane under ``root`` and its ``customLayerData`` entry
    (``{"gravity": {ground_pose, base_part, max_grippers}}``); nothing for another plan."""
    from pxr import Vt

    gravity = plan.extra.get("gravity") or {}
    if not gravity.get("final"):
        return {}
    ground = np.asarray(gravity["final"]["ground_pose"], np.float64)
    _define_ground(stage, root.AppendChild("Ground"), ground, box, config.ground_size * float(np.linalg.norm(box[1] - box[0])))
    return {"gravity": {"ground_pose": Vt.DoubleArray(ground.ravel().tolist()), "base_part": gravity.get("base_part") or "",
                        "max_grippers": int(plan.extra.get("max_grippers") or 0)}}


def _define_ground(stage, path, pose: np.ndarray, box: np.ndarray, size: float) -> None:
    """A square Mesh on the plane that the ground pose (input frame -> world, z = 0 the ground)
    puts at z = 0, centred under the framed box's centre, ``size`` on a side."""
    from pxr import UsdGeom, Vt

    inverse = np.linalg.inv(pose)
    centre = pose[:3, :3] @ (0.5 * (box[0] + box[1])) + pose[:3, 3]
    half = 0.5 * size
    corners = np.array([[centre[0] + sx * half, centre[1] + sy * half, 0.0, 1.0]
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray((corners @ inverse.T)[:, :3], dtype=np.float32))
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))


def _define_path(stage, path, span: _Span, centroids: dict[str, np.ndarray], colors: dict, width: float) -> None:
    """One linear curve per moving part of ``span``: its centroid carried by each frame."""
    from pxr import Gf, UsdGeom, Vt

    centres = [np.array([f[p][:3, :3] @ centroids[p] + f[p][:3, 3] for f in span.frames]) for p in span.parts]
    points = Vt.Vec3fArray.FromNumpy(np.concatenate(centres).astype(np.float32))
    widths = Vt.FloatArray([width])
    curves = UsdGeom.BasisCurves.Define(stage, path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreatePointsAttr(points)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([len(span.frames)] * len(span.parts)))
    curves.CreateWidthsAttr(widths)
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    curves.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(points, widths))
    curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform).Set(
        Vt.Vec3fArray([Gf.Vec3f(*colors[p]) for p in span.parts]))
    prim = curves.GetPrim()
    for key, value in (("phase", span.phase), ("index", span.index), ("start", float(span.start)),
                       ("end", float(span.end)), ("parts", Vt.StringArray(span.parts))):
        prim.SetCustomDataByKey(f"asmwarp:{key}", value)


def _plan_to_export(plan: Plan | dict | str | os.PathLike, assembly: Assembly | None,
                    meters_per_unit: float | None) -> tuple[str, Plan, Assembly, float]:
    """(the plan's name for messages, the plan, its assembly, metres per unit) of an export: the
    plan read where a path is given, the assembly loaded where none is, the unit the plan
    recorded where none is given. Raises InputError for a file that is no plan, a recorded unit
    that is no positive length, or parts that do not match the assembly's."""
    plan, source = Plan.load(plan)
    if meters_per_unit is None:
        recorded = plan.assembly.get("meters_per_unit", 1.0)
        if not (isinstance(recorded, (int, float)) and math.isfinite(recorded) and recorded > 0.0):
            raise InputError(source, f"records meters_per_unit {recorded!r}, not a positive length [m]")
        meters_per_unit = float(recorded)
    if assembly is None:
        assembly = plan.load_assembly()
    if set(plan.parts) != set(assembly.part_ids):
        missing = sorted(set(assembly.part_ids) - set(plan.parts))
        extra = sorted(set(plan.parts) - set(assembly.part_ids))
        raise InputError(source, f"its parts do not match assembly {assembly.name!r} (missing from the plan: "
                         f"{', '.join(missing) or '-'}; not in the assembly: {', '.join(extra) or '-'})")
    return source, plan, assembly, meters_per_unit


def _export_layer(layer, path: Path) -> None:
    """Write a USD layer to ``path`` atomically. The temporary file keeps the extension, since
    USD picks the file format from it; USD creates it itself, with the permissions of any file it
    writes (mkstemp's would be 0600)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex}{path.suffix}")
    try:
        if not layer.Export(str(tmp)):
            raise OSError(f"USD could not write {tmp}")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def export_usd(plan: Plan | dict | str | os.PathLike, assembly: Assembly | None, path: str | os.PathLike, *,
               order: str = UsdExportOrder.BOTH, meters_per_unit: float | None = None,
               config: UsdExportConfig = UsdExportConfig()) -> Path:
    """Write a plan as an animated USD stage (conventions in the module docstring).

    Args:
        plan: a Plan, its JSON (schema ``asmwarp.plan/1``) or the path of a plan file.
        assembly: the assembly the plan moves, in its input frame and units; None loads the one
            the plan names (``Plan.load_assembly``).
        path: the USD file to write: ``.usda`` (text), ``.usdc`` or ``.usd`` (binary crate).
        order: ``"both"`` (the removals, then the assembly steps when the plan has them),
            ``"disassembly"`` or ``"assembly"``.
        meters_per_unit: metres per input length unit [m], the stage's ``metersPerUnit``; None:
            the plan's ``assembly.meters_per_unit`` (its input's unit), else 1.0 (metres).
        config: timing, colours, path widths and camera.

    Returns:
        ``path``, written atomically (a temporary file in the same folder, then a rename).

    Raises:
        InputError: the plan is not a plan, names parts the assembly lacks (or lacks some of
            the assembly's), has malformed frames, has no assembly steps for ``order="assembly"``,
            ``path`` has another extension, or ``meters_per_unit`` is not positive.
    """
    from pxr import Sdf, Usd, UsdGeom, Vt

    path = check_usd_path(path)
    if meters_per_unit is not None and not (math.isfinite(meters_per_unit) and meters_per_unit > 0.0):
        raise InputError(f"meters_per_unit {meters_per_unit}", "must be a positive length [m]")
    source, plan, assembly, meters_per_unit = _plan_to_export(plan, assembly, meters_per_unit)
    spans, ranges = _spans(plan, source, assembly, order, config)
    keys = _keyframes(assembly.part_ids, spans, ranges)
    box = _framed_box(assembly, keys)

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    stage.SetTimeCodesPerSecond(config.time_codes_per_second)
    stage.SetFramesPerSecond(config.time_codes_per_second)
    stage.SetStartTimeCode(min(first for first, _ in ranges.values()))
    stage.SetEndTimeCode(max(last for _, last in ranges.values()))
    root = UsdGeom.Xform.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(ROOT_NAME))
    stage.SetDefaultPrim(root.GetPrim())
    parts_scope = UsdGeom.Scope.Define(stage, root.GetPath().AppendChild("Parts")).GetPath()
    paths_scope = UsdGeom.Scope.Define(stage, root.GetPath().AppendChild("Paths")).GetPath()

    names = _prim_names(assembly.part_ids)
    colors = dict(zip(assembly.part_ids, _colors(len(assembly.parts), config)))
    for part in assembly.parts:
        held = [(span.start, span.end) for span in spans if part.id in span.held]
        _define_part(stage, parts_scope.AppendChild(names[part.id]), part, colors[part.id], keys[part.id], held,
                     config.held_color)
    centroids = {p.id: np.asarray(p.mesh.centroid, dtype=np.float64) for p in assembly.parts}
    width = config.path_width * float(np.linalg.norm(box[1] - box[0]))
    steps, curve_paths = {}, {}
    for span in spans:
        # a linear curve needs two points: a step of one frame has no path
        if len(span.frames) >= 2:
            curve_paths[span.key] = paths_scope.AppendChild(span.key)
            _define_path(stage, curve_paths[span.key], span, centroids, colors, width)
        steps[span.key] = {"phase": span.phase, "index": span.index, "parts": Vt.StringArray(span.parts),
                           "status": span.status, "actions": Vt.StringArray(span.labels),
                           "start": float(span.start), "end": float(span.end),
                           "path": str(curve_paths.get(span.key, "")), "held": Vt.StringArray(span.held)}
    _define_camera(stage, root.GetPath().AppendChild("Camera"), box, config)
    gravity = _define_gravity(stage, root.GetPath(), plan, box, config)

    layer = stage.GetRootLayer()
    layer.documentation = f"asmwarp plan of {assembly.name!r} ({plan.status or '?'}), order {order}"
    layer.customLayerData = {"asmwarp": {
        "format": USD_FORMAT, "plan_schema": PLAN_SCHEMA, "assembly": assembly.name,
        "plan_status": str(plan.status or ""), "order": str(order),
        "phases": {phase: {"start": float(first), "end": float(last)} for phase, (first, last) in ranges.items()},
        "step_keys": Vt.StringArray([s.key for s in spans]), "steps": steps,
        **gravity,
    }}
    _export_layer(layer, path)
    return path
