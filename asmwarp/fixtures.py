"""Example assemblies built in code (tests, the README demo, benchmarks, ``asmwarp.dataset``):
two-part ones with a known removal path (sections 1-5, 7 and 8: pegs, an L channel, a washer on
a tilted shaft, threaded and lobed screws, a keyed peg, nested shells, a dovetail, a twist lock,
a ring on a curved tube), and multi-part ones (``box_with_lid``, ``pinned_plate``, ``stack``,
``peg_board``, ``bolted_flange``) with a known disassembly sequence in ``meta["sequence"]``
(sections 6 and 9). ``BUILTIN`` names the original seven, with their defaults.

Every fixture is built with manifold3d CSG, so each part is a watertight, outward-wound solid;
flat faces are refined so that no edge is longer than ``MAX_EDGE`` (paper App. B.1 step 9: the
simulator's contact points are the vertices). Each assembly is in its assembled pose, centred on
the origin and inside the ``BOX_SIZE`` normalisation cube; with default parameters the
bounding-box diagonal is below ``BOX_SIZE`` too, so it stays inside under any rotation (see
``rotated``). Non-default parameters that do not fit the box raise ValueError. Lengths are in simulation units.

``meta`` of every assembly holds ``generator`` (the function name), ``params`` (its arguments)
and ``removal``, a known-valid way to take the assembly apart::

    {"part": id of the part that comes out,
     "direction": unit vector [3] of the (final) translation that frees it,
     "needs_rotation": bool,
     "min_actions": fewest pushes of the paper's action space (unit forces/torques) needed,
     "path": list of segments [{"translate": [dx, dy, dz]} |
                               {"screw": {"axis", "point", "angle", "translation"}}],
     ... generator-specific keys (documented per function)}

Applying the ``path`` segments in order to the removed part (rigidly, the others fixed) takes it
from the assembled pose to a pose where it is clear of the rest without interpenetration.
"""

from __future__ import annotations

import copy
import math
from typing import Callable

import manifold3d as mf
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from asmwarp.assembly import Assembly, InputError, assembly_from_meshes
from asmwarp.parts import BUILTIN_PREFIX

MAX_EDGE = 0.5
"""Longest mesh edge of a fixture part [unit] (paper App. B.1 step 9)."""
BOX_SIZE = 10.0
"""Edge of the normalisation cube [unit]; fixture parts lie inside it."""
CIRCLE_SEGMENTS = 48
"""Polygon segments of round features (pegs, holes, shafts) [-]."""


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def _to_trimesh(solid: mf.Manifold, *, max_edge: float = MAX_EDGE) -> trimesh.Trimesh:
    """A watertight Trimesh of a manifold solid with no edge longer than ``max_edge``.

    Manifold's ``refine_to_length`` gives a well-shaped triangulation of flat faces (its edges
    are only *roughly* the length), then trimesh's crack-free ``subdivide_to_size`` guarantees
    the bound.
    """
    if solid.status() != mf.Error.NoError:
        raise RuntimeError(f"manifold construction failed: {solid.status()}")
    solid = solid.refine_to_length(max_edge)
    m = solid.to_mesh()
    v = np.asarray(m.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(m.tri_verts, dtype=np.int64)
    v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=max_edge, max_iter=20)
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=True)
    if not mesh.is_volume or mesh.volume <= 0:
        raise RuntimeError("fixture part is not a closed, outward-wound volume")
    return mesh


def _box(lo, hi) -> mf.Manifold:
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    return mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _cylinder(radius: float, z0: float, z1: float, segments: int = CIRCLE_SEGMENTS) -> mf.Manifold:
    """A z-aligned cylinder (polygon with ``segments`` sides, a vertex on +x) from z0 to z1."""
    return mf.Manifold.cylinder(z1 - z0, radius, -1.0, segments).translate((0.0, 0.0, z0))


def _finish(name: str, solids: dict[str, mf.Manifold], meta: dict) -> Assembly:
    """Mesh the parts, centre the assembly on the origin and shift the removal path to match."""
    meshes = {pid: _to_trimesh(s) for pid, s in solids.items()}
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    shift = -(lo + hi) / 2.0
    for m in meshes.values():
        m.apply_translation(shift)
    removal = meta["removal"]
    for seg in removal["path"]:
        if "screw" in seg:
            seg["screw"]["point"] = (np.asarray(seg["screw"]["point"]) + shift).tolist()
    if "axis_point" in removal:
        removal["axis_point"] = (np.asarray(removal["axis_point"]) + shift).tolist()
    if np.any(hi - lo > BOX_SIZE):
        raise ValueError(f"{name}: extents {np.round(hi - lo, 2).tolist()} do not fit the {BOX_SIZE}-unit box")
    meta["centre_shift"] = shift.tolist()
    return assembly_from_meshes(name, meshes, **meta)


def _unit(v) -> list[float]:
    v = np.asarray(v, dtype=float)
    return (v / np.linalg.norm(v)).tolist()


# ----------------------------------------------------------------------------------------------
# 1. peg in a blind hole
# ----------------------------------------------------------------------------------------------


def peg_in_hole(*, clearance: float = 0.05, peg_radius: float = 1.0, depth: float = 3.0) -> Assembly:
    """A cylindrical peg in a blind hole of a block; it comes out only along +z.

    Args:
        clearance: radial gap between peg and hole wall, and the gap between the peg's bottom
            and the hole floor [unit].
        peg_radius: radius of the peg [unit].
        depth: depth of the hole below the block's top face [unit].

    The block is ``2 * (peg_radius + 1.5)`` wide with a 1-unit floor under the hole; the peg
    sticks 2 units out above the block. ``meta["removal"]``: part "peg", direction +z,
    ``travel`` = the lift after which the peg's bottom is ``clearance`` above the block.
    """
    if clearance <= 0 or peg_radius <= 0 or depth <= clearance:
        raise ValueError("need clearance > 0, peg_radius > 0 and depth > clearance")
    half = peg_radius + 1.5
    floor = 1.0
    stick_out = 2.0
    block = _box((-half, -half, -depth - floor), (half, half, 0.0))
    hole = _cylinder(peg_radius + clearance, -depth, 1.0)
    block = block - hole
    peg = _cylinder(peg_radius, -depth + clearance, stick_out)
    travel = depth  # the peg's bottom goes from -depth + c to c above the block's top
    meta = {
        "generator": "peg_in_hole",
        "params": {"clearance": clearance, "peg_radius": peg_radius, "depth": depth},
        "removal": {
            "part": "peg",
            "direction": [0.0, 0.0, 1.0],
            "needs_rotation": False,
            "min_actions": 1,
            "travel": travel,
            "path": [{"translate": [0.0, 0.0, travel]}],
        },
    }
    return _finish("peg_in_hole", {"block": block, "peg": peg}, meta)


# ----------------------------------------------------------------------------------------------
# 2. slider in an L-shaped channel
# ----------------------------------------------------------------------------------------------


def l_channel(*, clearance: float = 0.05) -> Assembly:
    """A box slider in an L-shaped channel of a block: +x along the leg, then +z up and out.

    Args:
        clearance: gap between the slider and every channel wall in the assembled pose and
            along the removal path [unit].

    The slider is 2 x 2 x 1 (x, y, z). The horizontal leg lets it slide +x by ``shift`` = 2.5;
    only then is it under the vertical leg (open at the block's top), which it climbs by
    ``lift``. Every single axis-aligned straight motion is blocked (walls at ``clearance``
    in -x, ±y, ±z; in +x the slider passes under the vertical leg and hits the far wall).
    ``meta["removal"]``: part "slider", direction +z (the last segment), ``min_actions`` 2,
    ``shift`` and ``lift`` [unit].
    """
    if not 0 < clearance < 0.5:
        raise ValueError("need 0 < clearance < 0.5")
    c = clearance
    a, d, b = 2.0, 2.0, 1.0  # slider size in x, y, z
    shift = 2.5  # +x travel before the slider is under the vertical leg
    roof = 2.0  # block material above the horizontal leg (length of the vertical leg above it)
    wall = 1.0
    x0, z0 = 0.0, 0.0  # slider's min corner (x, z); y centred
    slider = _box((x0, -d / 2, z0), (x0 + a, d / 2, z0 + b))
    leg_h = _box((x0 - c, -d / 2 - c, z0 - c), (x0 + shift + a + c, d / 2 + c, z0 + b + c))
    top = z0 + b + c + roof
    leg_v = _box((x0 + shift - c, -d / 2 - c, z0 - c), (x0 + shift + a + c, d / 2 + c, top + 1.0))
    block = _box((x0 - c - wall, -d / 2 - c - wall, z0 - c - wall), (x0 + shift + a + c + wall, d / 2 + c + wall, top))
    block = block - (leg_h + leg_v)
    lift = top - z0 + c  # slider bottom ends `c` above the block's top
    meta = {
        "generator": "l_channel",
        "params": {"clearance": clearance},
        "removal": {
            "part": "slider",
            "direction": [0.0, 0.0, 1.0],
            "needs_rotation": False,
            "min_actions": 2,
            "shift": shift,
            "lift": lift,
            "path": [{"translate": [shift, 0.0, 0.0]}, {"translate": [0.0, 0.0, lift]}],
        },
    }
    return _finish("l_channel", {"block": block, "slider": slider}, meta)


# ----------------------------------------------------------------------------------------------
# 3. washer on a tilted shaft
# ----------------------------------------------------------------------------------------------


def washer_on_shaft(*, tilt_deg: float = 30.0, clearance: float = 0.05) -> Assembly:
    """A washer on a shaft tilted by ``tilt_deg`` from vertical about the y-axis (paper Fig. 2).

    Args:
        tilt_deg: angle between the shaft axis and +z, rotating about +y (so the axis leans
            towards +x) [degree]; 0 <= tilt_deg <= 45.
        clearance: radial gap between the washer's bore and the shaft [unit].

    The base plate is 5 x 4 x 0.8 with its top at z = 0; the shaft (radius 0.6) rises 5.5 units
    along its axis; the washer (bore radius 0.6 + clearance, outer radius 1.4, thickness 0.5)
    sits 2.0 units up the shaft. ``meta["removal"]``: part "washer", direction = the shaft axis
    (unit), ``travel`` along it; a +z force has the positive projection cos(tilt) on it.
    """
    if not 0.0 <= tilt_deg <= 45.0:
        raise ValueError("tilt_deg must lie in [0, 45]")
    if not 0 < clearance < 0.3:
        raise ValueError("need 0 < clearance < 0.3")
    t = math.radians(tilt_deg)
    axis = np.array([math.sin(t), 0.0, math.cos(t)])
    r_shaft, length, sink = 0.6, 5.5, 0.3  # shaft radius; length above and below the plate top
    r_out, thick, pos = 1.4, 0.5, 2.0  # washer outer radius, thickness, centre along the axis
    rot = np.eye(4)
    rot[:3, :3] = trimesh.transformations.rotation_matrix(t, [0, 1, 0])[:3, :3]
    place = rot[:3, :].tolist()  # Manifold.transform takes a 3x4 affine

    def tilted(solid: mf.Manifold) -> mf.Manifold:
        return solid.transform(place)

    shaft = tilted(_cylinder(r_shaft, -sink, length, 48))
    reach = length * axis[0]
    plate = _box((-2.5 + reach / 2, -2.0, -0.8), (2.5 + reach / 2, 2.0, 0.0))
    base = plate + shaft
    washer = tilted(_cylinder(r_out, pos - thick / 2, pos + thick / 2, 48) - _cylinder(r_shaft + clearance, pos - 1.0, pos + 1.0, 48))
    travel = length - (pos - thick / 2) + clearance  # washer's lower face ends past the shaft's top
    meta = {
        "generator": "washer_on_shaft",
        "params": {"tilt_deg": tilt_deg, "clearance": clearance},
        "removal": {
            "part": "washer",
            "direction": axis.tolist(),
            "needs_rotation": False,
            "min_actions": 1,
            "travel": travel,
            "axis_point": [0.0, 0.0, 0.0],
            "path": [{"translate": (axis * travel).tolist()}],
        },
    }
    return _finish("washer_on_shaft", {"base": base, "washer": washer}, meta)


# ----------------------------------------------------------------------------------------------
# 4. bolt and nut (helical)
# ----------------------------------------------------------------------------------------------


THREAD_PROFILES = ("cosine", "triangle")
"""Cross-section shapes of ``bolt_and_nut``'s shaft: w(theta) = cos(theta), or the triangle wave
with the same peaks, (2 / pi) asin(cos(theta)), whose twisted extrusion is a V thread."""


def _lobed_contour(radius: float, amplitude: float, lobes: int, points: int, profile: str = "cosine") -> np.ndarray:
    """(points, 2) CCW polygon r(phi) = radius + amplitude w(lobes phi), w from ``THREAD_PROFILES``."""
    phi = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    wave = np.cos(lobes * phi)
    if profile == "triangle":
        wave = (2.0 / np.pi) * np.arcsin(wave)
    r = radius + amplitude * wave
    return np.column_stack((r * np.cos(phi), r * np.sin(phi)))


def _helical_offset(poly: np.ndarray, clearance: float, rate: float, *, iterations: int = 6,
                    edge_checks: int = 1) -> np.ndarray:
    """Vertices of the cross-section of the 3D offset of a twisted prism.

    The twisted prism ``{(R(rate * z) p, z) : p in poly}`` is invariant under the screw motion
    (rotate by rate*t, lift by t), so the set of points at 3D distance ``clearance`` from it is
    a twisted prism with the same rate; its cross-section at z = 0 is found here. The distance
    of a point q in the plane z = 0 to the twisted surface is min_t sqrt(t^2 + d(R(-rate t) q)^2)
    where d is the planar distance to the polygon. Each vertex is pushed along its in-plane
    normal until that distance is ``clearance`` (the in-plane push is larger on the flanks,
    where the surface leans, up to clearance * sqrt(1 + (rate * dr/dphi)^2)). The hole's edges
    are chords, so the distance is also enforced at ``edge_checks`` evenly spaced points inside
    each edge (1: its midpoint); each vertex is scaled by the worst point on its two edges.
    """
    # dense samples of the polygon boundary for planar distances
    nxt = np.roll(poly, -1, axis=0)
    seg = np.linspace(0.0, 1.0, 200, endpoint=False)
    dense = (poly[:, None, :] + seg[None, :, None] * (nxt - poly)[:, None, :]).reshape(-1, 2)
    tree = cKDTree(dense)
    # vertex normals (outward for a CCW polygon): bisector of the adjacent edge normals
    prv = np.roll(poly, 1, axis=0)
    t = nxt - prv
    normal = np.column_stack((t[:, 1], -t[:, 0]))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # first-order push: clearance * sqrt(1 + (v . n)^2), v = rate * J p (twist velocity)
    vel = rate * np.column_stack((-poly[:, 1], poly[:, 0]))
    delta = clearance * np.sqrt(1.0 + np.einsum("ij,ij->i", vel, normal) ** 2)
    tmax = 2.0 * clearance
    ts = np.linspace(-tmax, tmax, 401)
    cos, sin = np.cos(-rate * ts), np.sin(-rate * ts)

    def distance(q: np.ndarray) -> np.ndarray:
        # rotate every q by -rate * t for every t: shape (len(q), n_t, 2)
        qx = q[:, 0:1] * cos[None, :] - q[:, 1:2] * sin[None, :]
        qy = q[:, 0:1] * sin[None, :] + q[:, 1:2] * cos[None, :]
        d, _ = tree.query(np.stack((qx, qy), axis=-1).reshape(-1, 2))
        return np.sqrt(d.reshape(len(q), -1) ** 2 + ts[None, :] ** 2).min(axis=1)

    inner = np.arange(1, edge_checks + 1) / (edge_checks + 1)  # fractions along an edge
    for _ in range(iterations):
        q = poly + delta[:, None] * normal
        q_next = np.roll(q, -1, axis=0)
        dv = distance(q)
        # (len(q), edge_checks) distances inside edge i, from vertex i to vertex i + 1
        de = distance(((1.0 - inner)[None, :, None] * q[:, None, :] + inner[None, :, None] * q_next[:, None, :]).reshape(-1, 2))
        dm = de.reshape(len(q), -1).min(axis=1)
        worst = np.minimum(dv, np.minimum(dm, np.roll(dm, 1)))
        delta = delta * clearance / worst
    return poly + delta[:, None] * normal


def bolt_and_nut(
    *,
    turns: float = 2.0,
    pitch: float = 1.0,
    lobes: int = 3,
    clearance: float = 0.05,
    radius: float = 0.9,
    lobe_depth: float = 0.2,
    nut_height: float = 1.0,
    contour_points: int = 30,
    divisions_per_turn: int = 30,
    right_handed: bool = True,
    profile: str = "cosine",
    nut_sides: int = 6,
    gap_checks: int = 1,
) -> Assembly:
    """A nut on a twisted, lobed bolt: it comes off only by screwing (rotate while lifting).

    The bolt is a head (disk of radius radius + 0.9, 0.8 thick, top at z = 0) with a shaft whose
    cross-section r(phi) = radius + lobe_depth w(lobes phi) (w the cosine or, with ``profile``
    "triangle", a triangle wave) turns by 360 degrees per ``pitch`` of height (a ``lobes``-start
    thread). The nut is a prism (hexagonal by default) with the matching twisted hole, the hole
    being the set of points within 3D distance ``clearance`` of the shaft (so the gap is
    ``clearance`` normal to the surface everywhere, not only in the cross-section plane; see
    ``gap_checks`` for how closely the polygon achieves it).

    Args:
        turns: full turns the nut must make to come off [-]; the shaft ends ``turns * pitch``
            above the head.
        pitch: lead of the thread: rise per full turn [unit].
        lobes: lobes of the cross-section [-] (>= 1; 1 gives an eccentric bump).
        clearance: 3D gap between nut and bolt, also the gap between the nut and the head [unit].
        radius: mean radius of the shaft's cross-section [unit].
        lobe_depth: amplitude of the lobes [unit].
        nut_height: thickness of the nut along z [unit]; at most ``turns * pitch``.
        contour_points: polygon vertices of the cross-section [-].
        divisions_per_turn: layers of the twisted extrusion per full turn [-].
        right_handed: the nut unscrews by turning counter-clockwise seen from +z (positive
            rotation about +z) while rising; False mirrors the thread.
        profile: shape of the lobes, one of ``THREAD_PROFILES``: "cosine" (rounded lobes), or
            "triangle" (a V thread with ``lobes`` starts and lead ``pitch``).
        nut_sides: sides of the nut's prism [-] (>= 3; 6 is a hexagon nut, 4 a square block).
        gap_checks: points inside each edge of the hole's cross-section where the 3D gap is
            enforced [-] (``_helical_offset``'s ``edge_checks``); 1, the midpoint, can leave
            the gap 10-20 % short of ``clearance`` between them on steep or deep lobes, 4 keeps
            it within a few percent.

    ``meta["removal"]``: part "nut", direction +z, ``needs_rotation`` True, ``min_actions`` 1
    (a torque about the axis; the thread turns it into the lift), ``axis`` [0, 0, 1],
    ``axis_point`` (a point on the axis, after centring), ``pitch`` (rise per turn, > 0),
    ``handedness`` (+1: rotation +angle about ``axis`` goes with the rise, -1: -angle),
    ``angle`` = handedness * 2 pi turns [rad] and ``travel`` = turns * pitch [unit]. After the
    screw the nut's bottom is ``clearance`` above the shaft's top.
    """
    if turns <= 0 or pitch <= 0 or lobes < 1 or clearance <= 0:
        raise ValueError("need turns > 0, pitch > 0, lobes >= 1, clearance > 0")
    if not 0 < lobe_depth < radius / 2:
        raise ValueError("need 0 < lobe_depth < radius / 2")
    if not 0 < nut_height <= turns * pitch:
        raise ValueError("need 0 < nut_height <= turns * pitch (the nut must fit on the shaft)")
    if profile not in THREAD_PROFILES or nut_sides < 3 or gap_checks < 1:
        raise ValueError(f"need profile in {THREAD_PROFILES}, nut_sides >= 3 and gap_checks >= 1")
    hand = 1.0 if right_handed else -1.0
    rate = hand * 2.0 * math.pi / pitch  # twist [rad / unit height]
    dz = pitch / divisions_per_turn  # layer spacing [unit]
    poly = _lobed_contour(radius, lobe_depth, lobes, contour_points, profile)
    hole_poly = _helical_offset(poly, clearance, rate, edge_checks=gap_checks)
    head_r = radius + 0.9
    head_h = 0.8
    travel = turns * pitch

    def twisted(contour: np.ndarray, layers: int) -> mf.Manifold:
        height = layers * dz
        cs = mf.CrossSection([contour.tolist()])
        # the shaft starts one layer below the head's top (fused into it); its phase is 0 there
        return mf.Manifold.extrude(cs, height, layers - 1, math.degrees(rate * height)).translate((0.0, 0.0, -dz))

    shaft_layers = int(round((travel + dz) / dz))
    shaft = twisted(poly, shaft_layers)  # from z = -dz to z = travel
    head = _cylinder(head_r, -head_h, 0.0, CIRCLE_SEGMENTS)
    bolt = head + shaft
    nut_lo, nut_hi = clearance, clearance + nut_height
    tool_layers = int(math.ceil((nut_hi + 2 * dz) / dz)) + 1
    tool = twisted(hole_poly, tool_layers)
    nut = _cylinder(head_r, nut_lo, nut_hi, nut_sides) - tool
    meta = {
        "generator": "bolt_and_nut",
        "params": {
            "turns": turns, "pitch": pitch, "lobes": lobes, "clearance": clearance,
            "radius": radius, "lobe_depth": lobe_depth, "nut_height": nut_height,
            "contour_points": contour_points, "divisions_per_turn": divisions_per_turn,
            "right_handed": right_handed, "profile": profile, "nut_sides": nut_sides, "gap_checks": gap_checks,
        },
        "removal": {
            "part": "nut",
            "direction": [0.0, 0.0, 1.0],
            "needs_rotation": True,
            "min_actions": 1,
            "axis": [0.0, 0.0, 1.0],
            "axis_point": [0.0, 0.0, 0.0],
            "pitch": pitch,
            "handedness": int(hand),
            "angle": hand * 2.0 * math.pi * turns,
            "travel": travel,
            "path": [{"screw": {"axis": [0.0, 0.0, 1.0], "point": [0.0, 0.0, 0.0],
                                "angle": hand * 2.0 * math.pi * turns, "translation": travel}}],
        },
    }
    return _finish("bolt_and_nut", {"bolt": bolt, "nut": nut}, meta)


# ----------------------------------------------------------------------------------------------
# 5. random global rotation
# ----------------------------------------------------------------------------------------------


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random 3x3 rotation matrix (normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotated(assembly: Assembly, rng: np.random.Generator) -> Assembly:
    """A copy of ``assembly`` with one random rotation about its bounding-box centre.

    The built-ins (default parameters) always stay inside the ``BOX_SIZE`` cube; an assembly
    whose rotated extents leave it raises ValueError.

    ``meta`` keeps the original's keys, with ``removal`` rotated (``direction``, ``axis``,
    ``axis_point`` and every path segment) and so ``interlock`` (``turn_axis``, ``turn_point``
    and every member's path segments, less ``actions``, whose labels name world axes), plus
    ``rotation`` (the 3x3 matrix R, applied as x' = R (x - centre) + centre),
    ``rotation_centre`` [3] and ``base`` (the original name).
    """
    rot = random_rotation(rng)
    centre = assembly.bounds().mean(axis=0)
    tf = np.eye(4)
    tf[:3, :3] = rot
    tf[:3, 3] = centre - rot @ centre
    meshes = {}
    for p in assembly.parts:
        m = p.mesh.copy()
        m.apply_transform(tf)
        meshes[p.id] = m

    def vec(v):
        return (rot @ np.asarray(v, dtype=float)).tolist()

    def pt(v):
        return (rot @ (np.asarray(v, dtype=float) - centre) + centre).tolist()

    def rotate_path(segments):
        out = []
        for seg in segments:
            if "translate" in seg:
                out.append({"translate": vec(seg["translate"])})
            else:
                s = seg["screw"]
                out.append({"screw": {**s, "axis": vec(s["axis"]), "point": pt(s["point"])}})
        return out

    meta = copy.deepcopy({k: v for k, v in assembly.meta.items() if k != "removal"})
    removal = copy.deepcopy(assembly.meta.get("removal", {}))
    if "direction" in removal:
        removal["direction"] = vec(removal["direction"])
    if "axis" in removal:
        removal["axis"] = vec(removal["axis"])
    if "axis_point" in removal:
        removal["axis_point"] = pt(removal["axis_point"])
    if removal.get("path"):
        removal["path"] = rotate_path(removal["path"])
    if "interlock" in meta:
        lock = meta["interlock"]
        lock["turn_axis"] = vec(lock["turn_axis"])
        lock["turn_point"] = pt(lock["turn_point"])
        lock["paths"] = {pid: rotate_path(segs) for pid, segs in lock["paths"].items()}
        lock.pop("actions", None)  # labels of world axes, which no longer match the members' axes
    meta.update(removal=removal, rotation=rot.tolist(), rotation_centre=centre.tolist(), base=assembly.name)
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    if np.any(hi - lo > BOX_SIZE):
        raise ValueError(f"rotated {assembly.name}: extents {np.round(hi - lo, 2).tolist()} leave the {BOX_SIZE}-unit box")
    return assembly_from_meshes(f"{assembly.name}_rotated", meshes, **meta)


# ----------------------------------------------------------------------------------------------
# 6. multi-part assemblies (a ground-truth disassembly sequence)
# ----------------------------------------------------------------------------------------------
#
# ``meta["sequence"]`` of these holds the known ground truth::
#
#     {"order": part ids in a valid disassembly order (the base last),
#      "precedence": {part: [parts that must be removed before it]} (every non-base part),
#      "base": id of the part that stays,
#      "directions": {part: unit vector [3] of the straight translation that removes it},
#      "travel": {part: distance along its direction after which its convex hull is clear of
#                 the hulls of the parts still present when it comes out (applying ``order``)}}
#
# Every precedence pair (b before a) is geometric: translating ``a`` along its direction with
# ``b`` present collides with ``b``; for pairs not listed (the base aside) the motion is free.
# ``meta["removal"]`` describes the first removal of ``order`` (the two-part convention).


def _cylinder_x(radius: float, x0: float, x1: float, segments: int = CIRCLE_SEGMENTS) -> mf.Manifold:
    """An x-aligned cylinder (polygon with ``segments`` sides, a vertex at -z) from x0 to x1."""
    return _cylinder(radius, x0, x1, segments).rotate((0.0, 90.0, 0.0))


def _sequence_meta(order: list[str], precedence: dict[str, list[str]], base: str,
                   directions: dict[str, list[float]], travel: dict[str, float]) -> dict:
    """``meta["sequence"]`` plus ``meta["removal"]`` (the first part of ``order``)."""
    first = order[0]
    d = np.asarray(directions[first], dtype=float)
    sequence = {
        "order": list(order) + [base],
        "precedence": {p: list(precedence.get(p, [])) for p in order},
        "base": base,
        "directions": {p: _unit(directions[p]) for p in order},
        "travel": {p: round(float(travel[p]), 12) for p in order},
    }
    removal = {
        "part": first,
        "direction": _unit(d),
        "needs_rotation": False,
        "min_actions": 1,
        "travel": round(float(travel[first]), 12),
        "path": [{"translate": (np.asarray(_unit(d)) * travel[first]).tolist()}],
    }
    return {"sequence": sequence, "removal": removal}


def box_with_lid(*, pegs: int = 2, clearance: float = 0.05) -> Assembly:
    """An open-top box with a lid and ``pegs`` pegs standing in blind holes of its floor.

    Args:
        pegs: number of pegs (1..6), laid out on a centred grid of up to 3 x 2 [-].
        clearance: gap between every pair of mating surfaces [unit] (0 < clearance <= 0.15).

    The box ("base") is 7 x 5 x 3.5 (walls 0.5, floor 1.0) with its floor's underside at z = 0.
    The lid is a 7 x 5 x 0.5 plate resting ``clearance`` above the walls, with a 0.4-thick,
    0.5-deep rim that reaches into the opening (``clearance`` from the walls), so it comes off
    only upward. Each peg (radius 0.4) stands in a 0.6-deep blind hole (radial and bottom gaps
    ``clearance``) and reaches up to ``clearance`` below the lid's underside, so the lid keeps
    it in. Part ids "base", "lid", "peg0", ... Truth: the lid (+z), then the pegs (+z, any
    order); the base stays.
    """
    if not 1 <= int(pegs) <= 6 or int(pegs) != pegs:
        raise ValueError("pegs must be an integer in 1..6")
    if not 0 < clearance <= 0.15:
        raise ValueError("need 0 < clearance <= 0.15")
    pegs = int(pegs)
    c = clearance
    w, d, h = 7.0, 5.0, 3.5  # box outer size (x, y, z); floor underside at z = 0
    wall, floor = 0.5, 1.0
    hole_depth, r_peg = 0.6, 0.4
    lid_t, rim_t, rim_d = 0.5, 0.4, 0.5  # lid plate thickness; rim thickness and depth
    pitch = 1.5  # peg spacing (0.4 between the holes at the largest clearance)
    inner_x, inner_y = w / 2 - wall, d / 2 - wall  # half sizes of the opening
    rim_in_x, rim_in_y = inner_x - c - rim_t, inner_y - c - rim_t  # half sizes inside the rim
    # peg centres keep 0.25 from the rim's inner face
    ax, ay = rim_in_x - 0.25 - r_peg, rim_in_y - 0.25 - r_peg
    per_row, per_col = int(2 * ax // pitch) + 1, int(2 * ay // pitch) + 1
    cols = min(pegs, per_row)
    rows = -(-pegs // cols)
    if rows > per_col:  # pragma: no cover - guarded by the 1..6 range
        raise ValueError(f"{pegs} pegs do not fit the box floor")
    centres = []
    for i in range(pegs):
        r, k = divmod(i, cols)
        n_in_row = min(cols, pegs - r * cols)
        centres.append(((k - (n_in_row - 1) / 2) * pitch, (r - (rows - 1) / 2) * pitch))

    box = _box((-w / 2, -d / 2, 0.0), (w / 2, d / 2, h))
    cavity = _box((-inner_x, -inner_y, floor), (inner_x, inner_y, h + 1.0))
    holes = [_cylinder(r_peg + c, floor - hole_depth, floor + 0.5).translate((x, y, 0.0)) for x, y in centres]
    base = box - mf.Manifold.batch_boolean([cavity] + holes, mf.OpType.Add)
    lid_z = h + c  # the lid plate's underside
    plate = _box((-w / 2, -d / 2, lid_z), (w / 2, d / 2, lid_z + lid_t))
    rim = (_box((-inner_x + c, -inner_y + c, lid_z - rim_d), (inner_x - c, inner_y - c, lid_z + lid_t / 2))
           - _box((-rim_in_x, -rim_in_y, lid_z - rim_d - 1.0), (rim_in_x, rim_in_y, lid_z)))
    lid = plate + rim
    peg_lo, peg_hi = floor - hole_depth + c, lid_z - c
    solids: dict[str, mf.Manifold] = {"base": base, "lid": lid}
    for i, (x, y) in enumerate(centres):
        solids[f"peg{i}"] = _cylinder(r_peg, peg_lo, peg_hi).translate((x, y, 0.0))
    peg_ids = [f"peg{i}" for i in range(pegs)]
    up = [0.0, 0.0, 1.0]
    order = ["lid"] + peg_ids
    travel = {"lid": rim_d}  # the rim's bottom ends `c` above the walls
    travel.update({p: h + c - peg_lo for p in peg_ids})  # the peg's bottom ends `c` above the walls
    meta = {
        "generator": "box_with_lid",
        "params": {"pegs": pegs, "clearance": clearance},
        **_sequence_meta(order, {p: ["lid"] for p in peg_ids}, "base", {p: up for p in order}, travel),
    }
    return _finish("box_with_lid", solids, meta)


def pinned_plate(*, posts: int = 2, pins: int = 2, clearance: float = 0.05) -> Assembly:
    """A plate and a cap slid over the posts of a base, held down by cross pins through the posts.

    Args:
        posts: vertical posts (radius 0.6) in a row along y, 2.4 apart (1..3) [-].
        pins: horizontal pins (radius 0.25, length 3, along x), one through each of the first
            ``pins`` posts (0..posts) [-].
        clearance: gap between every pair of mating surfaces [unit] (0 < clearance <= 0.15).

    The base is a 5-wide (x), 1-thick block with its top at z = 0 and the posts on it. The plate
    (4.4 wide, 0.6 thick) rests ``clearance`` above the base, the cap (3.4 wide, 0.6 thick)
    ``clearance`` above the plate; both have holes of radius 0.6 + ``clearance`` for the posts.
    Each pin lies in a cross hole (radius 0.25 + ``clearance``) of its post with its underside
    ``clearance`` above the cap's top; it sticks 0.9 out of the post on both sides, over the
    cap. Part ids "base", "plate", "cap", "pin0", ... Truth: the pins along x (pin i towards -x
    for even i, +x for odd i), then the cap (+z), then the plate (+z); the base stays. The cap
    is blocked by the pins, the plate by the cap and by every pin.
    """
    if int(posts) != posts or not 1 <= posts <= 3:
        raise ValueError("posts must be an integer in 1..3")
    if int(pins) != pins or not 0 <= pins <= posts:
        raise ValueError("pins must be an integer in 0..posts")
    if not 0 < clearance <= 0.15:
        raise ValueError("need 0 < clearance <= 0.15")
    posts, pins = int(posts), int(pins)
    c = clearance
    r_post, r_pin, spacing = 0.6, 0.25, 2.4
    ys = [(i - (posts - 1) / 2) * spacing for i in range(posts)]
    y_hi = max(ys)
    base_t, plate_t, cap_t = 1.0, 0.6, 0.6
    plate_lo = c
    cap_lo = plate_lo + plate_t + c
    cap_hi = cap_lo + cap_t
    z_pin = cap_hi + c + r_pin  # pin axis height
    pin_half = r_post + 0.9
    post_top = z_pin + r_pin + c + 0.6  # 0.6 of post above the cross hole
    base = _box((-2.5, -y_hi - 1.5, -base_t), (2.5, y_hi + 1.5, 0.0))
    post_solids = [_cylinder(r_post, -base_t / 2, post_top).translate((0.0, y, 0.0)) for y in ys]
    base = mf.Manifold.batch_boolean([base] + post_solids, mf.OpType.Add)
    cross = [_cylinder_x(r_pin + c, -r_post - 1.0, r_post + 1.0).translate((0.0, ys[i], z_pin)) for i in range(pins)]
    if cross:
        base = base - mf.Manifold.batch_boolean(cross, mf.OpType.Add)

    def holed(half_x: float, margin: float, z0: float, z1: float) -> mf.Manifold:
        slab = _box((-half_x, -y_hi - margin, z0), (half_x, y_hi + margin, z1))
        bores = [_cylinder(r_post + c, z0 - 0.5, z1 + 0.5).translate((0.0, y, 0.0)) for y in ys]
        return slab - mf.Manifold.batch_boolean(bores, mf.OpType.Add)

    solids: dict[str, mf.Manifold] = {
        "base": base,
        "plate": holed(2.2, 1.2, plate_lo, plate_lo + plate_t),
        "cap": holed(1.7, 0.9, cap_lo, cap_hi),
    }
    pin_ids = [f"pin{i}" for i in range(pins)]
    directions: dict[str, list[float]] = {"cap": [0.0, 0.0, 1.0], "plate": [0.0, 0.0, 1.0]}
    travel: dict[str, float] = {}
    for i, pid in enumerate(pin_ids):
        solids[pid] = _cylinder_x(r_pin, -pin_half, pin_half).translate((0.0, ys[i], z_pin))
        directions[pid] = [-1.0 if i % 2 == 0 else 1.0, 0.0, 0.0]
        travel[pid] = 2.5 + c + pin_half  # its inner end ends `c` past the base's side
    travel["cap"] = post_top + c - cap_lo  # its underside ends `c` above the posts
    travel["plate"] = post_top + c - plate_lo
    order = pin_ids + ["cap", "plate"]
    precedence = {p: [] for p in pin_ids}
    precedence["cap"] = list(pin_ids)
    precedence["plate"] = ["cap"] + pin_ids
    meta = {
        "generator": "pinned_plate",
        "params": {"posts": posts, "pins": pins, "clearance": clearance},
        **_sequence_meta(order, precedence, "base", directions, travel),
    }
    return _finish("pinned_plate", solids, meta)


def stack(*, layers: int = 6, clearance: float = 0.05) -> Assembly:
    """Washers stacked on the post of a base; only the top one can come off (straight up).

    Args:
        layers: total parts, the base included (2..10; the fixture targets 6..10) [-].
        clearance: radial gap between the washers' bores and the post, and the gap between a
            washer and the part below it [unit] (0 < clearance <= 0.15).

    The base is a 4 x 4 x 0.8 block with its top at z = 0 and a post of radius 0.6; the
    ``layers - 1`` washers (outer radius 1.4, bore 0.6 + ``clearance``, 0.5 thick) each rest
    ``clearance`` above the one below; the post ends 0.5 above the top washer. Part ids "base",
    "layer1" (lowest), ..., "layer{layers-1}" (top). Truth: top to bottom, each +z; a washer is
    blocked by every washer above it.
    """
    if int(layers) != layers or not 2 <= layers <= 10:
        raise ValueError("layers must be an integer in 2..10")
    if not 0 < clearance <= 0.15:
        raise ValueError("need 0 < clearance <= 0.15")
    layers = int(layers)
    c = clearance
    r_post, r_out, thick = 0.6, 1.4, 0.5
    n = layers - 1
    bottoms = [c + k * (thick + c) for k in range(n)]
    post_top = bottoms[-1] + thick + 0.5
    base = _box((-2.0, -2.0, -0.8), (2.0, 2.0, 0.0)) + _cylinder(r_post, -0.4, post_top)
    solids: dict[str, mf.Manifold] = {"base": base}
    ids = [f"layer{k + 1}" for k in range(n)]
    for pid, z in zip(ids, bottoms):
        solids[pid] = _cylinder(r_out, z, z + thick) - _cylinder(r_post + c, z - 0.5, z + thick + 0.5)
    order = ids[::-1]
    precedence = {pid: ids[k + 1:] for k, pid in enumerate(ids)}
    travel = {pid: post_top + c - z for pid, z in zip(ids, bottoms)}
    meta = {
        "generator": "stack",
        "params": {"layers": layers, "clearance": clearance},
        **_sequence_meta(order, precedence, "base", {p: [0.0, 0.0, 1.0] for p in ids}, travel),
    }
    return _finish("stack", solids, meta)


# ----------------------------------------------------------------------------------------------
# 7. more two-part shapes: keyed peg, nested shells, dovetail
# ----------------------------------------------------------------------------------------------


def _prism_offset(distance: float, sides: int) -> float:
    """Circumradius increase that moves every face of a regular ``sides``-gon prism out by
    ``distance`` (its apothem is the circumradius times cos(pi / sides))."""
    return distance / math.cos(math.pi / sides)


def _straight_removal(part: str, direction, travel: float) -> dict:
    """``meta["removal"]`` of a part that comes out with one straight push."""
    d = _unit(direction)
    return {
        "part": part,
        "direction": d,
        "needs_rotation": False,
        "min_actions": 1,
        "travel": travel,
        "path": [{"translate": (np.asarray(d) * travel).tolist()}],
    }


def keyed_peg(*, clearance: float = 0.05, peg_radius: float = 1.0, depth: float = 3.0,
              key_width: float = 0.5, key_depth: float = 0.3) -> Assembly:
    """A peg with a key along its side in a blind hole with a keyway: it comes out only along +z,
    and cannot turn.

    Args:
        clearance: gap between the peg (and key) and every wall of the hole, and between the
            peg's bottom and the hole floor [unit].
        peg_radius: radius of the peg [unit].
        depth: depth of the hole below the block's top face [unit].
        key_width: width of the key (along y) [unit]; below ``peg_radius``.
        key_depth: how far the key stands out of the peg (along +x) [unit].

    As ``peg_in_hole``: the block has a 1-unit floor and 1.5 units of wall beyond the keyway,
    and the peg sticks 2 units out above it. ``meta["removal"]``: part "peg", direction +z,
    ``travel`` = the lift after which the peg's bottom is ``clearance`` above the block.
    """
    if clearance <= 0 or peg_radius <= 0 or depth <= clearance:
        raise ValueError("need clearance > 0, peg_radius > 0 and depth > clearance")
    if not 0 < key_width < peg_radius or key_depth <= 0:
        raise ValueError("need 0 < key_width < peg_radius and key_depth > 0")
    c = clearance
    half = peg_radius + key_depth + 1.5  # 1.5 of wall beyond the keyway
    floor, stick_out = 1.0, 2.0
    block = _box((-half, -half, -depth - floor), (half, half, 0.0))
    hole = _cylinder(peg_radius + c, -depth, 1.0)
    keyway = _box((0.0, -key_width / 2 - c, -depth), (peg_radius + key_depth + c, key_width / 2 + c, 1.0))
    block = block - (hole + keyway)
    bottom = -depth + c
    peg = _cylinder(peg_radius, bottom, stick_out) + _box((0.0, -key_width / 2, bottom),
                                                          (peg_radius + key_depth, key_width / 2, stick_out))
    meta = {
        "generator": "keyed_peg",
        "params": {"clearance": clearance, "peg_radius": peg_radius, "depth": depth,
                   "key_width": key_width, "key_depth": key_depth},
        "removal": _straight_removal("peg", [0.0, 0.0, 1.0], depth),
    }
    return _finish("keyed_peg", {"block": block, "peg": peg}, meta)


def nested_shells(*, clearance: float = 0.05, radius: float = 2.0, height: float = 3.0,
                  wall: float = 0.4, sides: int = CIRCLE_SEGMENTS) -> Assembly:
    """An open cup ("inner") nested in a larger open cup ("outer"); it comes out only along +z.

    Args:
        clearance: gap between the cups' facing walls and floors [unit].
        radius: circumradius of the inner cup's outer wall [unit].
        height: height of the inner cup [unit]; it stands ``height / 3`` out of the outer one.
        wall: wall and floor thickness of both cups [unit].
        sides: sides of the cups' regular-polygon cross-section [-] (>= 3; 4 is a square box,
            ``CIRCLE_SEGMENTS`` a round cup; below that the inner cup cannot turn).

    Offsets are taken normal to the faces (``_prism_offset``), so the gap is ``clearance``
    on every face whatever ``sides``. ``meta["removal"]``: part "inner", direction +z,
    ``travel`` = the lift after which its bottom is ``clearance`` above the outer rim.
    """
    if int(sides) != sides or sides < 3:
        raise ValueError("sides must be an integer >= 3")
    if clearance <= 0 or wall <= 0 or height <= 2 * wall:
        raise ValueError("need clearance > 0, wall > 0 and height > 2 * wall")
    if radius <= _prism_offset(2 * wall, sides):
        raise ValueError("radius leaves no cavity inside the inner cup")
    c, n = clearance, int(sides)
    bottom = wall + c  # the inner cup's underside
    top = bottom + height
    rim = top - height / 3.0  # the outer cup's top
    inner = (_cylinder(radius, bottom, top, n)
             - _cylinder(radius - _prism_offset(wall, n), bottom + wall, top + 1.0, n))
    outer = (_cylinder(radius + _prism_offset(c + wall, n), 0.0, rim, n)
             - _cylinder(radius + _prism_offset(c, n), wall, rim + 1.0, n))
    meta = {
        "generator": "nested_shells",
        "params": {"clearance": clearance, "radius": radius, "height": height, "wall": wall, "sides": n},
        "removal": _straight_removal("inner", [0.0, 0.0, 1.0], rim - bottom + c),
    }
    return _finish("nested_shells", {"outer": outer, "inner": inner}, meta)


YZX = [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
"""3x4 affine taking a cross-section in (x, y) extruded along z to (y, z) extruded along x."""


def dovetail(*, clearance: float = 0.05, width: float = 2.0, depth: float = 1.0, angle_deg: float = 15.0,
             length: float = 5.0, cap: float = 1.0) -> Assembly:
    """A dovetail slider in a groove of a base, closed at -x: it comes out only along +x.

    Args:
        clearance: gap between the slider and the groove, normal to every face, and between its
            -x end and the groove's closed end [unit].
        width: width of the tail where it meets the base's top face (z = 0) [unit].
        depth: depth of the tail below the top face [unit].
        angle_deg: flank angle of the tail from vertical [degree] (0 < angle_deg < 45); the tail
            widens downwards by ``2 depth tan(angle)``.
        length: length of the slider and of the base along x [unit].
        cap: height of the slider's neck above the base's top face [unit].

    The groove is the slider's cross-section offset by ``clearance`` with mitred corners.
    ``meta["removal"]``: part "slider", direction +x, ``travel`` = ``length + clearance``.
    """
    if not 0 < angle_deg < 45 or min(width, depth, length, cap) <= 0:
        raise ValueError("need 0 < angle_deg < 45 and positive width, depth, length and cap")
    if not 0 < clearance < depth / 2:
        raise ValueError("need 0 < clearance < depth / 2")
    c = clearance
    bottom = width + 2 * depth * math.tan(math.radians(angle_deg))
    wall, floor, stop = 1.0, 1.0, 1.0  # base material beside, below and behind the groove
    # cross-section in (y, z), counter-clockwise
    profile = [(-bottom / 2, -depth), (bottom / 2, -depth), (width / 2, 0.0),
               (width / 2, cap), (-width / 2, cap), (-width / 2, 0.0)]
    section = mf.CrossSection([profile])
    groove = mf.Manifold.extrude(section.offset(c, mf.JoinType.Miter), length + c + 1.0).translate((0.0, 0.0, -c))
    half = bottom / 2 + c + wall
    block = _box((-half, -depth - c - floor, -c - stop), (half, 0.0, length))
    base = (block - groove).transform(YZX)
    slider = mf.Manifold.extrude(section, length).transform(YZX)
    meta = {
        "generator": "dovetail",
        "params": {"clearance": clearance, "width": width, "depth": depth, "angle_deg": angle_deg,
                   "length": length, "cap": cap},
        "removal": _straight_removal("slider", [1.0, 0.0, 0.0], length + c),
    }
    return _finish("dovetail", {"base": base, "slider": slider}, meta)


# ----------------------------------------------------------------------------------------------
# 8. rotational puzzles: a twist lock, a ring on a curved tube
# ----------------------------------------------------------------------------------------------


TWIST_LOCK_SLOT_PLAY = 2.5
"""Gap between the lined-up bit and each side of the twist lock's slot, in clearances [-]: the
bit turns on by up to one clearance at its tip before the stop holds it, and must still pass."""
TWIST_LOCK_STOP_WIDTH = 0.3
"""Thickness of the twist lock's stop across the slot [unit]."""
TWIST_LOCK_STOP_START = 0.5
"""Where the stop begins along the bit, as a fraction of its half length from the axis [-]."""


def twist_lock(*, clearance: float = 0.05, angle_deg: float = 90.0, bit_length: float = 2.4,
               bit_width: float = 0.8, bit_height: float = 0.5, plate: float = 0.6) -> Assembly:
    """A key whose bit sits turned in a round cavity under a slotted plate: it must turn back
    into line with the slot, where a stop holds it, then come out along +z.

    Args:
        clearance: smallest gap between the key and the lock (bit and cavity, bit and stop,
            handle and plate) [unit].
        angle_deg: how far the bit is turned from the slot about +z [degree]; large enough that
            a straight lift is blocked (checked).
        bit_length: length of the bit, and of the slot less ``2 clearance`` [unit].
        bit_width: width of the bit, and diameter of the round shaft [unit]; below
            ``bit_length / 1.5``.
        bit_height: thickness of the bit along z [unit].
        plate: thickness of the slotted plate over the cavity [unit].

    The lock ("lock") is a block with a round cavity (its floor at z = 0) under the plate, the
    slot along x through the plate, ``TWIST_LOCK_SLOT_PLAY`` clearances wider than the bit on
    each side. A stop in the cavity (``TWIST_LOCK_STOP_*``) lies ``clearance`` beside the lined-up
    bit's leading face, so that a turning push stalls with the bit in line (a free turn would go
    round past the slot and end where it began). The key ("key") is the bit, a round shaft
    through the slot and a handle shaped like the bit ``clearance`` above the plate.
    ``meta["removal"]``: part "key", direction +z, ``needs_rotation`` True, ``min_actions`` 2
    (a torque, then a force; a push up meets the flat underside of the plate, which cannot turn
    the bit), ``angle`` = -angle [rad] about +z, then ``travel`` up, after which the bit is
    ``clearance`` above the plate.
    """
    if bit_width <= 0 or bit_length < 1.5 * bit_width or bit_height <= 0 or plate <= 0 or clearance <= 0:
        raise ValueError("need positive sizes, clearance > 0 and bit_length >= 1.5 * bit_width")
    c = clearance
    theta = math.radians(angle_deg)
    # the turned bit's reach across the slot (half width), which must exceed the slot's
    slot_half = bit_width / 2 + TWIST_LOCK_SLOT_PLAY * c
    reach = (bit_length / 2) * abs(math.sin(theta)) + (bit_width / 2) * abs(math.cos(theta))
    if reach <= slot_half + c or abs(angle_deg) > 90.0:
        raise ValueError("angle_deg must turn the bit out of line with the slot (and lie in [-90, 90])")
    wall, floor, handle = 0.8, 0.8, 0.6  # lock material round and under the cavity; handle height
    cavity_h = bit_height + 2 * c
    cavity_r = _prism_offset(math.hypot(bit_length / 2, bit_width / 2) + c, CIRCLE_SEGMENTS)
    plate_top = cavity_h + plate
    half = cavity_r + wall
    # the stop: beside the +x half of the lined-up bit, on the side its leading face turns to
    # (the turn back is by -angle_deg), from into the floor to into the plate, into the wall
    side = -math.copysign(1.0, angle_deg)
    near, far = bit_width / 2 + c, bit_width / 2 + c + TWIST_LOCK_STOP_WIDTH
    stop = _box((TWIST_LOCK_STOP_START * bit_length / 2, min(side * near, side * far), -floor / 2),
                (cavity_r + wall / 2, max(side * near, side * far), cavity_h + plate / 2))
    lock = ((_box((-half, -half, -floor), (half, half, plate_top)) - _cylinder(cavity_r, 0.0, cavity_h) + stop)
            - _box((-bit_length / 2 - c, -slot_half, cavity_h / 2), (bit_length / 2 + c, slot_half, plate_top + 1.0)))
    bit = _box((-bit_length / 2, -bit_width / 2, c), (bit_length / 2, bit_width / 2, c + bit_height))
    grip = _box((-bit_length / 2, -bit_width / 2, plate_top + c), (bit_length / 2, bit_width / 2, plate_top + c + handle))
    shaft = _cylinder(bit_width / 2, c + bit_height / 2, plate_top + c + handle / 2)
    key = (bit + shaft + grip).rotate((0.0, 0.0, angle_deg))
    travel = plate_top
    meta = {
        "generator": "twist_lock",
        "params": {"clearance": clearance, "angle_deg": angle_deg, "bit_length": bit_length,
                   "bit_width": bit_width, "bit_height": bit_height, "plate": plate},
        "removal": {
            "part": "key",
            "direction": [0.0, 0.0, 1.0],
            "needs_rotation": True,
            "min_actions": 2,
            "axis": [0.0, 0.0, 1.0],
            "axis_point": [0.0, 0.0, 0.0],
            "angle": -theta,
            "travel": travel,
            "path": [{"screw": {"axis": [0.0, 0.0, 1.0], "point": [0.0, 0.0, 0.0], "angle": -theta, "translation": 0.0}},
                     {"translate": [0.0, 0.0, travel]}],
        },
    }
    return _finish("twist_lock", {"lock": lock, "key": key}, meta)


TUBE_SEGMENTS = 96
"""Segments of a full turn of ``ring_on_curved_tube``'s bend [-]."""
TUBE_SECTION_SEGMENTS = 24
"""Polygon segments of the tube's round cross-section [-]."""
SAG_SAMPLES = 241
"""Samples per direction of the tube surface when sizing the ring's bore [-]."""


def _tube_reach(bend_radius: float, tube_radius: float, phi: float, half_width: float) -> float:
    """Farthest distance from the axis of a ring that is tangent to the bend at angle ``phi`` [rad]
    of any point of the (ideal, round) tube's surface within ``half_width`` of the ring's mid-plane
    along that axis [unit]: the bore must clear it."""
    centre = bend_radius * np.array([math.cos(phi), math.sin(phi), 0.0])
    tangent = np.array([-math.sin(phi), math.cos(phi), 0.0])
    span = math.atan((half_width + tube_radius) / max(bend_radius - tube_radius, 1e-9))
    a, b = np.meshgrid(np.linspace(phi - span, phi + span, SAG_SAMPLES),
                       np.linspace(0.0, 2 * np.pi, SAG_SAMPLES), indexing="ij")
    radial = np.stack((np.cos(a), np.sin(a), np.zeros_like(a)), axis=-1)
    points = (bend_radius + tube_radius * np.cos(b))[..., None] * radial
    points[..., 2] = tube_radius * np.sin(b)
    rel = points - centre
    along = rel @ tangent
    across = np.linalg.norm(rel - along[..., None] * tangent, axis=-1)
    return float(across[np.abs(along) <= half_width].max())


def ring_on_curved_tube(*, clearance: float = 0.05, bend_radius: float = 3.0, tube_radius: float = 0.4,
                        arc_deg: float = 150.0, ring_width: float = 0.6, ring_thickness: float = 0.4,
                        ring_at: float = 0.5) -> Assembly:
    """A ring on a tube bent round a circular arc: it comes off only by following the bend,
    a rotation about the bend's axis, past the tube's free end (the paper's "others").

    Args:
        clearance: smallest gap between the ring and the tube [unit].
        bend_radius: radius of the tube's centre line [unit].
        tube_radius: radius of the tube [unit].
        arc_deg: angle the tube turns through, from +x counter-clockwise about +z [degree]
            (at most 180).
        ring_width: the ring's length along its axis [unit].
        ring_thickness: the ring's wall thickness [unit].
        ring_at: where the ring sits, as a fraction of the arc [-]; it must clear the base
            block and the free end (checked).

    The tube ("tube") is fixed at angle 0 in a block below the x-axis and free at ``arc_deg``.
    The bore of the ring is sized from the tube's surface within ``ring_width / 2 + clearance``
    of the ring's mid-plane (``_tube_reach``), plus the sag of the bend's facets, so the gap is
    at least ``clearance`` anywhere along the bend. ``meta["removal"]``: part "ring",
    ``needs_rotation`` True, ``min_actions`` 1 (a push along the tube, which turns the ring;
    a lower bound), ``axis`` +z through ``axis_point`` (the bend's centre), ``angle`` [rad]
    that takes the ring past the free end by ``clearance``, then a translation of ``travel``
    along the tube's tangent there (``direction``), after which the ring is outside a sphere
    about the bend's centre that holds the tube and its block.
    """
    if not 0 < arc_deg <= 180 or not 0 < ring_at < 1:
        raise ValueError("need 0 < arc_deg <= 180 and 0 < ring_at < 1")
    if min(bend_radius, tube_radius, ring_width, ring_thickness, clearance) <= 0:
        raise ValueError("need positive sizes and clearance")
    c, R = clearance, bend_radius
    arc, phi0 = math.radians(arc_deg), math.radians(arc_deg * ring_at)
    sag = (R + tube_radius) * (1.0 - math.cos(math.pi / TUBE_SEGMENTS))  # chords of the bend
    reach = _tube_reach(R, tube_radius, phi0, ring_width / 2 + c) + sag
    bore = _prism_offset(reach + c, CIRCLE_SEGMENTS)
    outer = bore + ring_thickness
    if R <= outer + ring_width / 2:
        raise ValueError("bend_radius is too small for the ring")
    # angular half extent of the ring seen from the bend's axis
    spread = math.atan((ring_width / 2) / (R - outer))
    # the block: half size round the tube, depth below the x-axis, how far it grips the tube
    block_half, block_depth, overlap = tube_radius + 0.6, 1.0, tube_radius
    low = math.asin(min(1.0, (overlap + c) / (R - outer)))  # the ring must stay above the block
    if phi0 - spread <= low or phi0 + spread >= arc - math.asin(min(1.0, c / (R - outer))):
        raise ValueError("ring_at puts the ring on the base block or off the tube's end")
    section = mf.CrossSection.circle(tube_radius, TUBE_SECTION_SEGMENTS).translate((R, 0.0))
    tube = mf.Manifold.revolve(section, TUBE_SEGMENTS, arc_deg)
    block = _box((R - block_half, -block_depth, -block_half), (R + block_half, overlap, block_half))
    ring = (_cylinder(outer, -ring_width / 2, ring_width / 2)
            - _cylinder(bore, -ring_width / 2 - 1.0, ring_width / 2 + 1.0))
    ring = ring.rotate((-90.0, 0.0, 0.0)).rotate((0.0, 0.0, math.degrees(phi0)))
    ring = ring.translate((R * math.cos(phi0), R * math.sin(phi0), 0.0))
    turn = arc - phi0 + spread + c / (R - outer)
    final = phi0 + turn
    tangent = [-math.sin(final), math.cos(final), 0.0]
    # clear of a sphere about the bend's centre through the block's far corner
    rest = math.hypot(math.hypot(R + block_half, block_depth), block_half)
    travel = math.sqrt((rest + c + math.hypot(outer, ring_width / 2)) ** 2 - R ** 2)
    meta = {
        "generator": "ring_on_curved_tube",
        "params": {"clearance": clearance, "bend_radius": bend_radius, "tube_radius": tube_radius,
                   "arc_deg": arc_deg, "ring_width": ring_width, "ring_thickness": ring_thickness,
                   "ring_at": ring_at},
        "removal": {
            "part": "ring",
            "direction": tangent,
            "needs_rotation": True,
            "min_actions": 1,
            "axis": [0.0, 0.0, 1.0],
            "axis_point": [0.0, 0.0, 0.0],
            "angle": turn,
            "travel": travel,
            "path": [{"screw": {"axis": [0.0, 0.0, 1.0], "point": [0.0, 0.0, 0.0], "angle": turn, "translation": 0.0}},
                     {"translate": (np.asarray(tangent) * travel).tolist()}],
        },
    }
    return _finish("ring_on_curved_tube", {"tube": tube + block, "ring": ring}, meta)


# ----------------------------------------------------------------------------------------------
# 9. many-part assemblies: a peg board, a bolted flange
# ----------------------------------------------------------------------------------------------


def _grid(count: int, cols: int, pitch: float) -> list[tuple[float, float]]:
    """``count`` points on rows of ``cols`` (the last row may be short), each row centred."""
    rows = -(-count // cols)
    out = []
    for i in range(count):
        r, k = divmod(i, cols)
        in_row = min(cols, count - r * cols)
        out.append(((k - (in_row - 1) / 2) * pitch, (r - (rows - 1) / 2) * pitch))
    return out


def _ids(prefix: str, count: int) -> list[str]:
    """``prefix`` + zero-padded index, so that ids sort in index order."""
    width = len(str(count - 1))
    return [f"{prefix}{i:0{width}d}" for i in range(count)]


PEG_BOARD_MARGIN = 0.6
"""``peg_board``'s base and plate reach this many pitches beyond the outer pegs [-]."""


def peg_board_pitch_limit(pegs: int, cols: int, box: float = BOX_SIZE) -> float:
    """Largest ``pitch`` of ``peg_board(pegs=..., cols=...)`` whose footprint fits a cube of edge
    ``box`` [unit] (the board is much thinner than wide)."""
    rows = -(-int(pegs) // int(cols))
    return box / (max(int(cols), rows) - 1 + 2 * PEG_BOARD_MARGIN)


def peg_board(*, pegs: int = 6, cols: int = 3, pitch: float = 1.2, clearance: float = 0.05,
              segments: int = 24) -> Assembly:
    """Headed pegs through a cover plate into blind holes of a base: the pegs come out first
    (+z, any order), then the plate (+z).

    Args:
        pegs: number of pegs [-] (>= 1).
        cols: pegs per row [-] (1..pegs); rows are centred, the last one may be short.
        pitch: spacing of the pegs, and the scale of the board: the peg radius is 0.25, the head
            radius 0.4 and the head height 0.25 of it, the holes are 0.6 of it deep, the base is
            1.0 and the plate 0.4 of it thick, reaching ``PEG_BOARD_MARGIN`` of it beyond the outer
            pegs [unit] (``peg_board_pitch_limit`` gives the largest that fits the box).
        clearance: gap between every pair of mating surfaces [unit] (0 < clearance <= 0.1 pitch).
        segments: polygon segments of the pegs and their holes [-].

    Part ids "base", "plate", "peg0".."pegN" (zero-padded). Truth: the pegs (+z, any order),
    then the plate (+z, blocked by every peg); the base stays.
    """
    if int(pegs) != pegs or pegs < 1 or int(cols) != cols or not 1 <= cols <= pegs:
        raise ValueError("need integers pegs >= 1 and 1 <= cols <= pegs")
    if pitch <= 0 or not 0 < clearance <= 0.1 * pitch:
        raise ValueError("need pitch > 0 and 0 < clearance <= 0.1 pitch")
    c, n = clearance, int(segments)
    r_peg, r_head, head_h = 0.25 * pitch, 0.4 * pitch, 0.25 * pitch
    hole_depth, base_t, plate_t, margin = 0.6 * pitch, 1.0 * pitch, 0.4 * pitch, PEG_BOARD_MARGIN * pitch
    centres = _grid(int(pegs), int(cols), pitch)
    xs, ys = [x for x, _ in centres], [y for _, y in centres]
    lo = (min(xs) - margin, min(ys) - margin)
    hi = (max(xs) + margin, max(ys) + margin)
    plate_lo, plate_hi = c, c + plate_t
    holes = [_cylinder(r_peg + c, -hole_depth, 0.5, n).translate((x, y, 0.0)) for x, y in centres]
    bores = [_cylinder(r_peg + c, plate_lo - 0.5, plate_hi + 0.5, n).translate((x, y, 0.0)) for x, y in centres]
    solids: dict[str, mf.Manifold] = {
        "base": _box((*lo, -base_t), (*hi, 0.0)) - mf.Manifold.batch_boolean(holes, mf.OpType.Add),
        "plate": _box((*lo, plate_lo), (*hi, plate_hi)) - mf.Manifold.batch_boolean(bores, mf.OpType.Add),
    }
    ids = _ids("peg", int(pegs))
    peg_lo, head_lo = -hole_depth + c, plate_hi + c
    for pid, (x, y) in zip(ids, centres):
        peg = _cylinder(r_peg, peg_lo, head_lo + head_h / 2, n) + _cylinder(r_head, head_lo, head_lo + head_h, n)
        solids[pid] = peg.translate((x, y, 0.0))
    up = [0.0, 0.0, 1.0]
    travel = {pid: plate_hi + c - peg_lo for pid in ids}  # the peg's bottom ends `c` above the plate
    travel["plate"] = c  # with the pegs gone it is already clear of the base
    precedence = {pid: [] for pid in ids}
    precedence["plate"] = list(ids)
    meta = {
        "generator": "peg_board",
        "params": {"pegs": int(pegs), "cols": int(cols), "pitch": pitch, "clearance": clearance, "segments": n},
        **_sequence_meta(ids + ["plate"], precedence, "base", {p: up for p in ids + ["plate"]}, travel),
    }
    return _finish("peg_board", solids, meta)


def pinned_cover(*, pins: int = 2, clearance: float = 0.03, cover_gap: float = 0.0) -> Assembly:
    """A block, a cover plate lying on it and ``pins`` headed pins in a row through the cover into
    blind holes of the block (issue 30's four-part product, as CAD draws it: the cover's underside
    on the block's top).

    Args:
        pins: number of pins (1..4), in a row along x [-].
        clearance: radial gap of the pins in their holes, between each head and the cover, and
            below each pin's end [unit] (0 < clearance <= 0.1). The default, below
            ``SearchConfig.translation_threshold`` (0.05; the assembly spans the 10-unit cube, so
            these are simulation units), makes every depth-1 push of the cover stall at once while
            a pin is in: the cover is blocked by the pins (and the block) in every direction.
        cover_gap: gap between the cover and the block [unit] (0 <= cover_gap <= 0.1); 0: the
            faces coincide, so once the pins are out the cover is free where it lies, touching
            the block.

    The block is 10 x 6 x 3 with its top at z = 0; the cover 10 x 6 x 1. Each pin has a shaft of
    radius 0.5 reaching 1.5 into the block and a head of radius 0.9, 0.6 high, over the cover.
    Part ids "base", "cover", "pin0", ... Truth: the pins (+z, any order), then the cover (+z);
    the base stays. The pins are the smallest parts, so a sequence probes them before the cover.
    """
    if int(pins) != pins or not 1 <= pins <= 4:
        raise ValueError("pins must be an integer in 1..4")
    if not 0 < clearance <= 0.1 or not 0 <= cover_gap <= 0.1:
        raise ValueError("need 0 < clearance <= 0.1 and 0 <= cover_gap <= 0.1")
    pins, c, g = int(pins), clearance, cover_gap
    r_pin, r_head, head_h, hole_depth = 0.5, 0.9, 0.6, 1.5
    xs = [(i - (pins - 1) / 2) * 10.0 / max(pins, 2) for i in range(pins)]
    cover_lo, cover_hi = g, g + 1.0
    head_lo = cover_hi + c
    holes = [_cylinder(r_pin + c, -hole_depth, 0.5).translate((x, 0.0, 0.0)) for x in xs]
    bores = [_cylinder(r_pin + c, cover_lo - 0.5, cover_hi + 0.5).translate((x, 0.0, 0.0)) for x in xs]
    solids: dict[str, mf.Manifold] = {
        "base": _box((-5.0, -3.0, -3.0), (5.0, 3.0, 0.0)) - mf.Manifold.batch_boolean(holes, mf.OpType.Add),
        "cover": _box((-5.0, -3.0, cover_lo), (5.0, 3.0, cover_hi)) - mf.Manifold.batch_boolean(bores, mf.OpType.Add),
    }
    ids = [f"pin{i}" for i in range(pins)]
    pin_lo = -hole_depth + c
    for pid, x in zip(ids, xs):
        pin = _cylinder(r_pin, pin_lo, head_lo + head_h / 2) + _cylinder(r_head, head_lo, head_lo + head_h)
        solids[pid] = pin.translate((x, 0.0, 0.0))
    up = [0.0, 0.0, 1.0]
    travel = {pid: cover_hi + c - pin_lo for pid in ids}  # the pin's end ends `c` above the cover
    travel["cover"] = c  # with the pins gone it is clear of the block
    precedence = {pid: [] for pid in ids}
    precedence["cover"] = list(ids)
    meta = {
        "generator": "pinned_cover",
        "params": {"pins": pins, "clearance": clearance, "cover_gap": cover_gap},
        **_sequence_meta(ids + ["cover"], precedence, "base", {p: up for p in ids + ["cover"]}, travel),
    }
    return _finish("pinned_cover", solids, meta)


def mortise_frame(*, clearance: float = 0.03) -> Assembly:
    """A wall and, in front of it, a frame of two legs and two rails joined by mortise and tenon,
    which comes apart only as a group of four (issue 30's chair, reduced to what makes it hard).

    Each rail's tenons run along x into a mortise of each leg; each leg's tenon runs along +y into
    a mortise of the wall. No part moves alone (every leg is held by a rail's tenon and its own
    in the wall, every rail by both legs), no pair and no triple does (the part left out holds
    it), but the four together slide out along -y, off the legs' tenons. Every gap is
    ``clearance`` [unit] (0 < clearance <= 0.1): below ``SearchConfig.translation_threshold``, so
    a blocked first push stalls at once.

    Part ids "wall" (the base), "leg_left", "leg_right", "rail_low", "rail_high". Truth
    (``meta["group_removal"]``): the four non-wall parts out together along -y by the tenons'
    reach plus the clearance; the wall stays.
    """
    if not 0 < clearance <= 0.1:
        raise ValueError("need 0 < clearance <= 0.1")
    c = clearance
    leg_half, tenon_half, reach = 0.5, 0.25, 0.5  # leg section, leg tenon section, its depth in the wall
    rail_z = {"rail_low": 1.4, "rail_high": 4.6}
    rail_y, rail_half_y, rail_half_z = -0.5, 0.3, 0.4
    tenon_y, tenon_z = 0.15, 0.2  # half sections of a rail's tenons
    legs = {"leg_left": -3.5, "leg_right": 3.5}
    face = legs["leg_right"] - leg_half  # |x| of the legs' inner faces
    wall = _box((-4.5, 1.0, 0.0), (4.5, 3.0, 6.0))
    solids: dict[str, mf.Manifold] = {}
    for name, x in legs.items():
        side = float(np.sign(x))
        leg = _box((x - leg_half, -1.0, 0.0), (x + leg_half, 1.0 - c, 6.0))
        leg += _box((x - tenon_half, 1.0 - c, 3.0 - tenon_half), (x + tenon_half, 1.0 + reach, 3.0 + tenon_half))
        wall -= _box((x - tenon_half - c, 1.0 - 2.0 * c, 3.0 - tenon_half - c),
                     (x + tenon_half + c, 1.0 + reach + c, 3.0 + tenon_half + c))
        for z in rail_z.values():  # mortises from the inner face to c beyond the tenons' tips (the leg's axis)
            lo_x, hi_x = sorted((side * (face - c), x + side * c))
            leg -= _box((lo_x, rail_y - tenon_y - c, z - tenon_z - c), (hi_x, rail_y + tenon_y + c, z + tenon_z + c))
        solids[name] = leg
    for name, z in rail_z.items():
        rail = _box((-face + c, rail_y - rail_half_y, z - rail_half_z), (face - c, rail_y + rail_half_y, z + rail_half_z))
        for x in legs.values():
            lo_x, hi_x = sorted((float(np.sign(x)) * (face - c), x))
            rail += _box((lo_x, rail_y - tenon_y, z - tenon_z), (hi_x, rail_y + tenon_y, z + tenon_z))
        solids[name] = rail
    solids["wall"] = wall
    travel = reach + 2.0 * c  # the legs' tenons clear of the wall
    out = sorted(set(solids) - {"wall"})
    meta = {
        "generator": "mortise_frame",
        "params": {"clearance": clearance},
        "group_removal": {"parts": out, "direction": [0.0, -1.0, 0.0], "travel": travel},
        "removal": {"part": out[0], "direction": [0.0, -1.0, 0.0], "needs_rotation": False, "min_actions": 1,
                    "travel": travel, "path": [{"translate": [0.0, -travel, 0.0]}]},
    }
    return _finish("mortise_frame", solids, meta)


LATTICE_SECTION = 0.15
"""``beam_lattice``: half a beam's section, per pitch [-]."""


def beam_lattice_clearance_limit(beams: int, length: float = 9.0) -> float:
    """``beam_lattice``'s largest clearance for ``beams`` beams a layer over ``length`` [unit]: an
    eighth of a beam's section (a notch is a quarter of it deep)."""
    return LATTICE_SECTION * length / beams / 4.0


def beam_lattice(*, layers: int = 4, beams: int = 3, length: float = 9.0, clearance: float = 0.05) -> Assembly:
    """Layers of square beams crossing at right angles and cross-halved into each other, on a base
    plate, like the logs of a log cabin: an interlocking stack of ``layers`` x ``beams`` parts
    (issue 30's large assembly that is not a peg board).

    Even layers run along x, odd ones along y, ``beams`` to a layer at a pitch of ``length`` /
    ``beams``; a beam's section is w = 0.3 pitch square, and each layer sits half a beam (s = w / 2)
    above the one below. Wherever two beams of neighbouring layers cross, each is notched a
    quarter of its height (s / 2), the lower one from the top and the upper one from the bottom,
    so that each stands in the other's notch: the pair can part only vertically. A beam is thus
    held upwards by every beam of the layer above, and sideways and along its axis by the
    layers above and below: only the top layer comes off (+z), then the next. Every gap is
    ``clearance`` [unit] (0 < clearance <= s / 4).

    Part ids "base" and "L{layer}_b{beam}" (zero-padded). Truth (``meta["sequence"]``): layer by
    layer from the top, each beam (+z) after every beam of the layer above it; the base stays.
    """
    if int(layers) != layers or layers < 1 or int(beams) != beams or beams < 1:
        raise ValueError("need integers layers >= 1 and beams >= 1")
    layers, beams = int(layers), int(beams)
    pitch = length / beams
    half = LATTICE_SECTION * pitch  # s: half a beam's section, and the rise from one layer to the next
    limit = beam_lattice_clearance_limit(beams, length)
    if not 0 < clearance <= limit:
        raise ValueError(f"need 0 < clearance <= {limit:g} (an eighth of a beam's section)")
    c = clearance
    centres = [(j - (beams - 1) / 2.0) * pitch for j in range(beams)]
    ends = (-length / 2.0, length / 2.0)
    z0 = [k * (half + c) for k in range(layers)]  # each layer's bottom

    def box(k: int, along: tuple[float, float], across: tuple[float, float], z: tuple[float, float]) -> mf.Manifold:
        """A box spanning ``along`` the axis of layer k's beams and ``across`` it."""
        (a0, a1), (b0, b1) = along, across
        return _box((a0, b0, z[0]), (a1, b1, z[1])) if k % 2 == 0 else _box((b0, a0, z[0]), (b1, a1, z[1]))

    def beam(k: int, at: float) -> mf.Manifold:
        top = z0[k] + 2.0 * half
        solid = box(k, ends, (at - half, at + half), (z0[k], top))
        for x in centres:  # a notch wherever a beam of the layer above or below crosses it
            if k + 1 < layers:
                solid -= box(k, (x - half - c, x + half + c), (at - 2 * half, at + 2 * half), (z0[k] + 1.5 * half, top + 1))
            if k > 0:
                solid -= box(k, (x - half - c, x + half + c), (at - 2 * half, at + 2 * half), (z0[k] - 1, z0[k] + 0.5 * half))
        return solid

    digits = len(str(layers - 1))
    ids = {(k, j): f"L{k:0{digits}d}_b{j}" for k in range(layers) for j in range(beams)}
    solids: dict[str, mf.Manifold] = {pid: beam(k, centres[j]) for (k, j), pid in ids.items()}
    solids["base"] = _box((ends[0], ends[0], -c - 2.0 * half), (ends[1], ends[1], -c))
    order = [ids[k, j] for k in reversed(range(layers)) for j in range(beams)]
    precedence = {ids[k, j]: [ids[k + 1, i] for i in range(beams)] if k + 1 < layers else []
                  for k in range(layers) for j in range(beams)}
    # a beam rises by s to clear the layer below; the bottom layer is clear of the plate at once
    travel = {ids[k, j]: (half + c if k else c) for k in range(layers) for j in range(beams)}
    meta = {
        "generator": "beam_lattice",
        "params": {"layers": layers, "beams": beams, "length": length, "clearance": clearance},
        **_sequence_meta(order, precedence, "base", {p: [0.0, 0.0, 1.0] for p in order}, travel),
    }
    return _finish("beam_lattice", solids, meta)


FLANGE_WASHER = 2.0
"""``bolted_flange``: outer radius of a washer, and the flanges' reach beyond one, per bolt radius [-]."""
FLANGE_CIRCLE = 6.0
"""``bolted_flange``: smallest bolt-circle radius per bolt radius [-]."""


def _flange_rim(bolts: int, bolt_radius: float) -> tuple[float, float]:
    """(bolt-circle radius, flange radius) of ``bolted_flange`` [unit]: washers a bolt radius
    apart round the circle, the flange a washer's diameter beyond it."""
    spacing = 2 * FLANGE_WASHER * bolt_radius + bolt_radius
    circle = max(FLANGE_CIRCLE * bolt_radius, bolts * spacing / (2 * math.pi))
    return circle, circle + 2 * FLANGE_WASHER * bolt_radius


def flange_bolt_radius_limit(bolts: int, box: float = BOX_SIZE) -> float:
    """Largest ``bolt_radius`` of ``bolted_flange(bolts=...)`` whose flanges fit a cube of edge
    ``box`` [unit] (the flange radius grows linearly with it)."""
    return box / (2 * _flange_rim(int(bolts), 1.0)[1])


def bolted_flange(*, bolts: int = 4, bolt_radius: float = 0.3, clearance: float = 0.05,
                  segments: int = 24) -> Assembly:
    """Two round flanges held by bolts on a bolt circle, each with a washer and a nut.

    Args:
        bolts: number of bolts [-] (>= 1).
        bolt_radius: radius of the bolts' plain shafts, and the scale of the fasteners: washers
            have outer radius 2, thickness 0.6; nuts and heads are hexagons of circumradius 1.8,
            1.6 and 1.2 thick; the shaft ends 0.8 above the nut (all times ``bolt_radius``) [unit].
        clearance: gap between every pair of mating surfaces [unit]
            (0 < clearance <= 0.3 ``bolt_radius``).
        segments: polygon segments of the shafts, bores and washers [-].

    The flanges are 0.6 thick; the bolt circle's radius is the larger of ``FLANGE_CIRCLE``
    ``bolt_radius`` and what spaces the washers one ``bolt_radius`` apart; the flanges reach a
    washer's diameter beyond it (``flange_bolt_radius_limit`` gives the largest that fits the box).
    The lower flange ("base") has its top at z = 0, the upper ("flange") rests ``clearance``
    above; heads are under the base, washers and nuts on the flange. Part ids "base", "flange",
    "bolt<i>", "washer<i>", "nut<i>" (zero-padded). Truth: the nuts (+z), the washers (+z, each
    after its nut), the bolts (-z: plain shafts slide out of the nuts, so they are free any
    time), then the flange (+z, blocked by every bolt, washer and nut); the base stays.
    """
    if int(bolts) != bolts or bolts < 1:
        raise ValueError("bolts must be an integer >= 1")
    if bolt_radius <= 0 or not 0 < clearance <= 0.3 * bolt_radius:
        raise ValueError("need bolt_radius > 0 and 0 < clearance <= 0.3 bolt_radius")
    k, c, r, n = int(bolts), clearance, bolt_radius, int(segments)
    r_washer, r_hex = FLANGE_WASHER * r, 1.8 * r
    washer_t, nut_h, head_h, end = 0.6 * r, 1.6 * r, 1.2 * r, 0.8 * r
    flange_t = 0.6
    circle, rim = _flange_rim(k, r)
    angles = [2 * math.pi * i / k for i in range(k)]
    centres = [(circle * math.cos(a), circle * math.sin(a)) for a in angles]
    flange_lo = c
    flange_hi = flange_lo + flange_t
    washer_lo = flange_hi + c
    nut_lo = washer_lo + washer_t + c
    shaft_top = nut_lo + nut_h + end
    head_hi = -flange_t - c

    def at(solid: mf.Manifold, xy: tuple[float, float]) -> mf.Manifold:
        return solid.translate((xy[0], xy[1], 0.0))

    def holed(z0: float, z1: float) -> mf.Manifold:
        bores = [at(_cylinder(r + c, z0 - 0.5, z1 + 0.5, n), xy) for xy in centres]
        return _cylinder(rim, z0, z1, CIRCLE_SEGMENTS * 2) - mf.Manifold.batch_boolean(bores, mf.OpType.Add)

    solids: dict[str, mf.Manifold] = {"base": holed(-flange_t, 0.0), "flange": holed(flange_lo, flange_hi)}
    bolt_ids, washer_ids, nut_ids = _ids("bolt", k), _ids("washer", k), _ids("nut", k)
    bore = _cylinder(r + c, -1.0, shaft_top + 1.0, n)
    for xy, b, w, m in zip(centres, bolt_ids, washer_ids, nut_ids):
        solids[b] = at(_cylinder(r_hex, head_hi - head_h, head_hi, 6) + _cylinder(r, head_hi - head_h / 2, shaft_top, n), xy)
        solids[w] = at(_cylinder(r_washer, washer_lo, washer_lo + washer_t, n) - bore, xy)
        solids[m] = at(_cylinder(r_hex, nut_lo, nut_lo + nut_h, 6) - bore, xy)
    up, down = [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]
    directions = {p: up for p in nut_ids + washer_ids + ["flange"]}
    directions.update({b: down for b in bolt_ids})
    travel = {m: shaft_top + c - nut_lo for m in nut_ids}  # its underside ends `c` above the shaft
    travel.update({w: shaft_top + c - washer_lo for w in washer_ids})
    travel.update({b: shaft_top + flange_t + c for b in bolt_ids})  # the shaft ends `c` below the base
    travel["flange"] = c  # with the fasteners gone it is already clear of the base
    precedence: dict[str, list[str]] = {m: [] for m in nut_ids}
    precedence.update({w: [m] for w, m in zip(washer_ids, nut_ids)})
    precedence.update({b: [] for b in bolt_ids})
    precedence["flange"] = nut_ids + washer_ids + bolt_ids
    order = nut_ids + washer_ids + bolt_ids + ["flange"]
    meta = {
        "generator": "bolted_flange",
        "params": {"bolts": k, "bolt_radius": bolt_radius, "clearance": clearance, "segments": n},
        **_sequence_meta(order, precedence, "base", directions, travel),
    }
    return _finish("bolted_flange", solids, meta)


# ----------------------------------------------------------------------------------------------
# 10. registry
# ----------------------------------------------------------------------------------------------


BUILTIN: dict[str, Callable[[], Assembly]] = {
    "peg_in_hole": peg_in_hole,
    "l_channel": l_channel,
    "washer_on_shaft": washer_on_shaft,
    "bolt_and_nut": bolt_and_nut,
    "box_with_lid": box_with_lid,
    "pinned_plate": pinned_plate,
    "stack": stack,
}
"""Built-in fixtures by name, each called with its defaults."""


def builtin(name: str) -> Assembly:
    """The built-in fixture ``name`` with default parameters; KeyError lists the names."""
    try:
        factory = BUILTIN[name]
    except KeyError:
        raise KeyError(f"no built-in assembly {name!r} (known: {', '.join(sorted(BUILTIN))})") from None
    return factory()


def builtin_assembly(source: str) -> Assembly:
    """The assembly a ``builtin:NAME`` source names (the command line's input, a plan's
    ``assembly.source``), with ``meta["builtin"]`` set so that a plan names it the same way.
    Raises InputError naming the source and the known names."""
    name = source[len(BUILTIN_PREFIX):] if source.startswith(BUILTIN_PREFIX) else source
    if name not in BUILTIN:
        raise InputError(source, f"no such built-in assembly (have: {', '.join(sorted(BUILTIN))})")
    asm = builtin(name)
    asm.meta["builtin"] = name
    return asm


def apply_path_pose(removal: dict, fraction: float = 1.0) -> np.ndarray:
    """(4, 4) pose of the removed part after ``fraction`` (0..1) of ``removal["path"]``.

    Segments are treated as equally long in the parameter; useful to sample the known path.
    """
    segs = removal["path"]
    pose = np.eye(4)
    u = min(max(fraction, 0.0), 1.0) * len(segs)
    for i, seg in enumerate(segs):
        s = min(max(u - i, 0.0), 1.0)
        if s <= 0:
            break
        pose = _segment_pose(seg, s) @ pose
    return pose


def _segment_pose(seg: dict, s: float) -> np.ndarray:
    if "translate" in seg:
        tf = np.eye(4)
        tf[:3, 3] = s * np.asarray(seg["translate"], dtype=float)
        return tf
    sc = seg["screw"]
    axis = np.asarray(sc["axis"], dtype=float)
    tf = trimesh.transformations.rotation_matrix(s * sc["angle"], axis, sc["point"])
    tf[:3, 3] += s * sc["translation"] * axis / np.linalg.norm(axis)
    return tf


# ----------------------------------------------------------------------------------------------
# 11. an interlocking assembly (paper §6.4, Fig. 9): two parts must move at once, differently
# ----------------------------------------------------------------------------------------------

INTERLOCK_MEMBERS = ("turner", "lifter")
"""``interlock_turn_lift``'s parts that come out together (the base stays)."""
INTERLOCK_CONTOUR_POINTS = 36
"""Polygon vertices of the twisted shaft's lobed cross-section [-]."""
INTERLOCK_LAYER = 0.125
"""Target layer height of the twisted shaft and of the lifter's twisted hole [unit]."""
INTERLOCK_GAP_CHECKS = 2
"""Points inside each edge of the hole's cross-section where the 3D gap is enforced [-]
(``_helical_offset``'s ``edge_checks``)."""
INTERLOCK_FLOOR = 0.5
"""Base material under the well [unit]."""
INTERLOCK_WALL = 0.5
"""Base material beside the square chamber [unit]."""
INTERLOCK_SHAFT_RADIUS = 0.8
"""Mean radius of the shaft's lobed cross-section [unit]."""
INTERLOCK_FLANGE_RADIUS = 1.45
"""Radius of the turner's round flange [unit]; it passes the lip's opening."""
INTERLOCK_FLANGE_THICKNESS = 0.6
"""Thickness of the flange and its lugs [unit]."""
INTERLOCK_LUG_RADIUS = 2.3
"""Outer radius of the flange's two lugs [unit]; they reach under the lip."""
INTERLOCK_LUG_WIDTH_DEG = 30.0
"""Angular width of a lug [degree]."""
INTERLOCK_SLOT_WIDTH_DEG = 40.0
"""Angular width of a slot of the lip [degree]; wider than a lug."""
INTERLOCK_STOP_WIDTH_DEG = 20.0
"""Angular width of the bayonet's stops [deg]: blocks under the lip that a lug meets just past its
slot, so a turning push stalls with the lugs lined up (a real bayonet mount's detent)."""
INTERLOCK_STOP_GAP = 2.0
"""Clearance between a lined-up lug and its stop, as a multiple of the clearance at the lug's
radius [-]: the lug stays inside its slot when the contact lets it sink into the stop."""
INTERLOCK_LIP_GAP = 0.15
"""Radial gap between the flange and the lip's round opening [unit] (not a blocking contact)."""
INTERLOCK_CHAMBER_GAP = 0.1
"""Radial gap between the lugs' tips and the round lower chamber's wall [unit] (not blocking)."""
INTERLOCK_LIP_THICKNESS = 0.5
"""Thickness of the lip (the bayonet ring) [unit]."""
INTERLOCK_LIFTER_HALF = 2.45
"""Half width of the lifter's square outside [unit]; the square chamber is ``clearance`` wider."""
INTERLOCK_SHAFT_HEADROOM = 0.5
"""Lifter height above the shaft's top [unit] (the hole goes through)."""
INTERLOCK_STICK_OUT = 0.25
"""How far the lifter's top stands above the base's top [unit]."""


def _sector(r_in: float, r_out: float, centre_deg: float, width_deg: float, segments: int = CIRCLE_SEGMENTS) -> mf.CrossSection:
    """A CCW annular sector from ``r_in`` (0: a pie slice) to ``r_out``, ``width_deg`` wide about
    ``centre_deg``; the outer arc is a polygon whose vertices lie on ``r_out``."""
    n = max(2, int(math.ceil(segments * width_deg / 360.0)))
    a = np.radians(centre_deg + np.linspace(-width_deg / 2, width_deg / 2, n + 1))
    outer = np.column_stack((r_out * np.cos(a), r_out * np.sin(a)))
    if r_in > 0:
        inner = np.column_stack((r_in * np.cos(a[::-1]), r_in * np.sin(a[::-1])))
    else:
        inner = np.zeros((1, 2))
    return mf.CrossSection([np.vstack((outer, inner)).tolist()])


def interlock_turn_lift(*, clearance: float = 0.05, lift: float = 2.0, turn_deg: float = 90.0, lobes: int = 3,
                        lobe_depth: float = 0.35, contour_points: int = INTERLOCK_CONTOUR_POINTS) -> Assembly:
    """A 3-part interlocking assembly (paper §6.4, Fig. 9): the turner must turn while the lifter
    rises; no single part and no rigid pair of parts can move.

    Geometry (before centring; the well's axis is z, the floor of the well at z = 0; every
    blocking contact has the gap ``clearance`` = c):

    * ``base``: a square cup (``2 (INTERLOCK_LIFTER_HALF + c + INTERLOCK_WALL)`` wide, floor
      ``INTERLOCK_FLOOR`` thick) with a vertical well: a round lower chamber (radius
      ``INTERLOCK_LUG_RADIUS + INTERLOCK_CHAMBER_GAP``) from z = 0 to the lip; the lip, a bayonet
      ring ``INTERLOCK_LIP_THICKNESS`` thick with a round opening (radius
      ``INTERLOCK_FLANGE_RADIUS + INTERLOCK_LIP_GAP``) and two slots (``INTERLOCK_SLOT_WIDTH_DEG``
      wide, at 0 and 180 degrees, cut out to the lower chamber's radius); above the lip a square
      chamber (half width ``INTERLOCK_LIFTER_HALF + c``) open at the top.
    * ``turner``: a round flange (radius ``INTERLOCK_FLANGE_RADIUS``, ``INTERLOCK_FLANGE_THICKNESS``
      thick, c above the floor) with two lugs (``INTERLOCK_LUG_WIDTH_DEG`` wide, out to
      ``INTERLOCK_LUG_RADIUS``) c under the lip, turned ``turn_deg`` clockwise (seen from +z) from
      the slots; a vertical shaft rises from it through the lip's opening into the lifter. The
      shaft's cross-section is r(phi) = ``INTERLOCK_SHAFT_RADIUS`` + lobe_depth cos(lobes phi),
      twisted at the rate k = -radians(turn_deg) / lift about z (a left-handed thread, so that a
      counter-clockwise turn lifts); it ends ``lift - c`` above the lifter's underside.
    * ``lifter``: a square block (half width ``INTERLOCK_LIFTER_HALF``) c above the lip, keyed in
      the square chamber (it can only translate along z), with a through hole matching the shaft
      (the set of points within 3D distance c of it, ``_helical_offset``); its top is
      ``INTERLOCK_SHAFT_HEADROOM`` above the shaft's top and ``INTERLOCK_STICK_OUT`` above the
      base's.

    Turning the turner by theta about the well's axis (the lifter not turning) pushes the lifter up
    by -theta / k = lift * theta / radians(turn_deg): the turn by ``turn_deg`` that lines the lugs
    up with the slots lifts the lifter clear of the shaft's top by c; then both go up and out
    (the lifter above the turner; the square chamber admits the lugs). A straight lift of the
    turner is held by the lugs under the lip and the lifter, a turn alone by the keyed lifter; the
    lifter alone is held by the twisted shaft; the turner and the lifter as one body are held by
    the lugs (lift) and the square chamber (turn); the base with either of the others, by the
    third.

    Args:
        clearance: gap of every blocking contact (the 3D gap of the twisted coupling, the
            lifter's sides in the square chamber, its underside over the lip, the flange over
            the floor, the lugs under the lip) [unit] (0 < clearance <= 0.1).
        lift: how far the lifter rises while the turner turns by ``turn_deg`` [unit]
            (1 <= lift <= 2.5); also the shaft's engagement in the lifter plus c.
        turn_deg: the turn that lines the lugs up with the slots [degree]
            (40 <= turn_deg <= 90: the lugs must start under the lip).
        lobes: lobes of the shaft's cross-section [-] (>= 2).
        lobe_depth: amplitude of the lobes [unit] (0 < lobe_depth <= 0.4).
        contour_points: polygon vertices of the cross-section [-].

    With the defaults the parts are 6.0 x 6.0 x 4.2 (bounding box) in all, the lift 2.0 per
    90 degrees (k = -pi / 4 rad per unit height, the shaft twisting by about -126 degrees over its
    2.8 units).

    ``meta["interlock"]``: ``members`` ["turner", "lifter"], ``base`` "base", ``turn_axis``
    [0, 0, 1], ``turn_point`` (a point on the well's axis, after centring), ``turn_deg`` (> 0:
    counter-clockwise seen from +z), ``twist_rate`` k [rad / unit], ``lift`` (the lifter's rise
    during the turn), ``travel`` (the straight rise of both afterwards, after which the turner's
    underside is c above the base's top), ``paths`` (per member, two segments applied in lockstep
    in the ``removal`` path convention: the turn, then the rise) and ``actions`` ({"turner":
    "torque +z", "lifter": "+z"}, labels of ``asmwarp.actions.action_set``).
    ``interlock_solution`` samples the motion. ``meta["removal"]`` keeps the two-part keys for
    the pair: ``part`` None, ``parts`` the members, ``direction`` +z, ``needs_rotation`` True,
    ``min_actions`` 2 (one per member), ``axis``, ``axis_point``, and an empty ``path`` (no single
    part comes out).
    """
    if not 0 < clearance <= 0.1:
        raise ValueError("need 0 < clearance <= 0.1")
    if not 1.0 <= lift <= 2.5:
        raise ValueError("need 1 <= lift <= 2.5")
    if not 40.0 <= turn_deg <= 90.0:
        raise ValueError("need 40 <= turn_deg <= 90 (the lugs must start under the lip)")
    if int(lobes) != lobes or lobes < 2 or not 0 < lobe_depth <= 0.4 or contour_points < 4 * lobes:
        raise ValueError("need integer lobes >= 2, 0 < lobe_depth <= 0.4 and contour_points >= 4 lobes")
    c, n = clearance, CIRCLE_SEGMENTS
    theta = math.radians(turn_deg)
    rate = -theta / lift  # twist [rad / unit height]; < 0: a CCW turn of the turner lifts
    # heights
    flange_lo = c
    flange_hi = flange_lo + INTERLOCK_FLANGE_THICKNESS
    lip_lo = flange_hi + c
    lip_hi = lip_lo + INTERLOCK_LIP_THICKNESS
    lifter_lo = lip_hi + c
    shaft_hi = lifter_lo + lift - c  # the lifter's underside ends c above it after the turn
    lifter_hi = shaft_hi + INTERLOCK_SHAFT_HEADROOM
    base_hi = lifter_hi - INTERLOCK_STICK_OUT
    # radii
    lip_r = INTERLOCK_FLANGE_RADIUS + INTERLOCK_LIP_GAP
    chamber_r = INTERLOCK_LUG_RADIUS + INTERLOCK_CHAMBER_GAP
    square = INTERLOCK_LIFTER_HALF + c  # half width of the square chamber
    outer = square + INTERLOCK_WALL
    if INTERLOCK_SHAFT_RADIUS + lobe_depth + 2 * c >= lip_r or chamber_r + c >= square:
        raise ValueError("the shaft does not pass the lip, or the lugs the square chamber")  # pragma: no cover
    # the twisted shaft and the tool of the lifter's hole share their layers (phase 0 at z_ref)
    z_ref = flange_hi - 2 * INTERLOCK_LAYER  # the shaft starts inside the flange
    layers = int(math.ceil((shaft_hi - z_ref) / INTERLOCK_LAYER))
    dz = (shaft_hi - z_ref) / layers
    poly = _lobed_contour(INTERLOCK_SHAFT_RADIUS, lobe_depth, int(lobes), int(contour_points))
    hole_poly = _helical_offset(poly, c, rate, edge_checks=INTERLOCK_GAP_CHECKS)

    def twisted(contour: np.ndarray, k: int) -> mf.Manifold:
        height = k * dz
        return mf.Manifold.extrude(mf.CrossSection([contour.tolist()]), height, k - 1,
                                   math.degrees(rate * height)).translate((0.0, 0.0, z_ref))

    shaft = twisted(poly, layers)
    tool = twisted(hole_poly, int(math.ceil((lifter_hi + dz - z_ref) / dz)))
    # base
    slots = [mf.Manifold.extrude(_sector(0.0, chamber_r, a, INTERLOCK_SLOT_WIDTH_DEG), lip_hi + 0.5) for a in (0.0, 180.0)]
    cavity = mf.Manifold.batch_boolean(
        [_cylinder(chamber_r, 0.0, lip_lo, n), _cylinder(lip_r, 0.0, lip_hi + 0.5, n), *slots,
         _box((-square, -square, lip_hi), (square, square, base_hi + 1.0))], mf.OpType.Add)
    # the stops, just past each slot in the sense of the lifting turn, from into the floor to into the lip
    stop_gap = math.degrees(INTERLOCK_STOP_GAP * c / INTERLOCK_LUG_RADIUS)
    stop_centre = INTERLOCK_LUG_WIDTH_DEG / 2 + stop_gap + INTERLOCK_STOP_WIDTH_DEG / 2
    stops = [mf.Manifold.extrude(_sector(INTERLOCK_FLANGE_RADIUS + c, chamber_r + c, a + stop_centre,
                                         INTERLOCK_STOP_WIDTH_DEG), lip_lo + 1.5 * c).translate((0.0, 0.0, -c))
             for a in (0.0, 180.0)]
    base = _box((-outer, -outer, -INTERLOCK_FLOOR), (outer, outer, base_hi)) - cavity
    base = mf.Manifold.batch_boolean([base, *stops], mf.OpType.Add)
    # turner: lugs turned -turn_deg from the slots (a +turn_deg turn lines them up)
    lugs = [mf.Manifold.extrude(_sector(0.0, INTERLOCK_LUG_RADIUS, a - turn_deg, INTERLOCK_LUG_WIDTH_DEG),
                                INTERLOCK_FLANGE_THICKNESS).translate((0.0, 0.0, flange_lo)) for a in (0.0, 180.0)]
    turner = mf.Manifold.batch_boolean([_cylinder(INTERLOCK_FLANGE_RADIUS, flange_lo, flange_hi, n), *lugs, shaft],
                                       mf.OpType.Add)
    # lifter
    h = INTERLOCK_LIFTER_HALF
    lifter = _box((-h, -h, lifter_lo), (h, h, lifter_hi)) - tool
    travel = base_hi  # the turner's underside goes from c to c above the base's top
    axis = [0.0, 0.0, 1.0]
    up = [0.0, 0.0, 1.0]
    meta = {
        "generator": "interlock_turn_lift",
        "params": {"clearance": clearance, "lift": lift, "turn_deg": turn_deg, "lobes": int(lobes),
                   "lobe_depth": lobe_depth, "contour_points": int(contour_points)},
        "removal": {
            "part": None,
            "parts": list(INTERLOCK_MEMBERS),
            "direction": up,
            "needs_rotation": True,
            "min_actions": 2,
            "axis": axis,
            "axis_point": [0.0, 0.0, 0.0],
            "path": [],
        },
        "interlock": {
            "members": list(INTERLOCK_MEMBERS),
            "base": "base",
            "turn_axis": axis,
            "turn_point": [0.0, 0.0, 0.0],
            "turn_deg": float(turn_deg),
            "twist_rate": rate,
            "lift": lift,
            "travel": travel,
            "paths": {
                "turner": [{"screw": {"axis": axis, "point": [0.0, 0.0, 0.0], "angle": theta, "translation": 0.0}},
                           {"translate": [0.0, 0.0, travel]}],
                "lifter": [{"translate": [0.0, 0.0, lift]}, {"translate": [0.0, 0.0, travel]}],
            },
            "actions": {"turner": "torque +z", "lifter": "+z"},
        },
    }
    asm = _finish("interlock_turn_lift", {"base": base, "turner": turner, "lifter": lifter}, meta)
    shift = np.asarray(asm.meta["centre_shift"])
    lock = asm.meta["interlock"]
    lock["turn_point"] = (np.asarray(lock["turn_point"]) + shift).tolist()
    for seg in lock["paths"]["turner"]:
        if "screw" in seg:
            seg["screw"]["point"] = (np.asarray(seg["screw"]["point"]) + shift).tolist()
    return asm


def interlock_solution(assembly: Assembly, *, frames: int = 12) -> list[dict[str, np.ndarray]]:
    """The known simultaneous disassembly motion of ``interlock_turn_lift``: (4, 4) poses of its
    members per frame, from the assembled state (frame 0, identities) to the disassembled one.

    Phase 1 (``frames`` steps): the turner turns by 0 .. ``turn_deg`` about the well's axis while
    the lifter rises by the coupled 0 .. ``lift`` (no turn). Phase 2 (``frames`` steps): both rise
    by 0 .. ``travel`` together. Returns ``2 frames + 1`` dicts {member: pose}, read from
    ``assembly.meta["interlock"]`` (which ``rotated`` keeps in the rotated frame).
    """
    if frames < 1:
        raise ValueError("frames must be >= 1")
    paths = assembly.meta["interlock"]["paths"]
    out = []
    for i in range(2 * frames + 1):
        fraction = i / (2 * frames)
        out.append({pid: apply_path_pose({"path": path}, fraction) for pid, path in paths.items()})
    return out
