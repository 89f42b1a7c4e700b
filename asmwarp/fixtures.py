"""Example assemblies built in code (tests, the README demo, benchmarks): two-part ones with a
known removal path, and multi-part ones (``box_with_lid``, ``pinned_plate``, ``stack``) with a
known disassembly sequence in ``meta["sequence"]`` (section 6).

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

from asmwarp.assembly import Assembly, assembly_from_meshes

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


def _lobed_contour(radius: float, amplitude: float, lobes: int, points: int) -> np.ndarray:
    """(points, 2) CCW polygon r(phi) = radius + amplitude cos(lobes phi)."""
    phi = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    r = radius + amplitude * np.cos(lobes * phi)
    return np.column_stack((r * np.cos(phi), r * np.sin(phi)))


def _helical_offset(poly: np.ndarray, clearance: float, rate: float, *, iterations: int = 6) -> np.ndarray:
    """Vertices of the cross-section of the 3D offset of a twisted prism.

    The twisted prism ``{(R(rate * z) p, z) : p in poly}`` is invariant under the screw motion
    (rotate by rate*t, lift by t), so the set of points at 3D distance ``clearance`` from it is
    a twisted prism with the same rate; its cross-section at z = 0 is found here. The distance
    of a point q in the plane z = 0 to the twisted surface is min_t sqrt(t^2 + d(R(-rate t) q)^2)
    where d is the planar distance to the polygon. Each vertex is pushed along its in-plane
    normal until that distance is ``clearance`` (the in-plane push is larger on the flanks,
    where the surface leans, up to clearance * sqrt(1 + (rate * dr/dphi)^2)).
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

    for _ in range(iterations):
        q = poly + delta[:, None] * normal
        # the hole's edges are chords: their midpoints count too, so the gap is >= clearance
        dv = distance(q)
        dm = distance(0.5 * (q + np.roll(q, -1, axis=0)))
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
) -> Assembly:
    """A nut on a twisted, lobed bolt: it comes off only by screwing (rotate while lifting).

    The bolt is a head (disk of radius radius + 0.9, 0.8 thick, top at z = 0) with a shaft whose
    cross-section r(phi) = radius + lobe_depth cos(lobes phi) turns by 360 degrees per ``pitch``
    of height (a ``lobes``-start thread). The nut is a hexagonal prism with the matching twisted
    hole, the hole being the set of points within 3D distance ``clearance`` of the shaft (so the
    gap is ``clearance`` normal to the surface everywhere, not only in the cross-section plane).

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
    hand = 1.0 if right_handed else -1.0
    rate = hand * 2.0 * math.pi / pitch  # twist [rad / unit height]
    dz = pitch / divisions_per_turn  # layer spacing [unit]
    poly = _lobed_contour(radius, lobe_depth, lobes, contour_points)
    hole_poly = _helical_offset(poly, clearance, rate)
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
    nut = _cylinder(head_r, nut_lo, nut_hi, 6) - tool
    meta = {
        "generator": "bolt_and_nut",
        "params": {
            "turns": turns, "pitch": pitch, "lobes": lobes, "clearance": clearance,
            "radius": radius, "lobe_depth": lobe_depth, "nut_height": nut_height,
            "contour_points": contour_points, "divisions_per_turn": divisions_per_turn,
            "right_handed": right_handed,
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
    ``axis_point`` and every path segment), plus ``rotation`` (the 3x3 matrix R, applied as
    x' = R (x - centre) + centre), ``rotation_centre`` [3] and ``base`` (the original name).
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

    meta = copy.deepcopy({k: v for k, v in assembly.meta.items() if k != "removal"})
    removal = copy.deepcopy(assembly.meta.get("removal", {}))
    if "direction" in removal:
        removal["direction"] = vec(removal["direction"])
    if "axis" in removal:
        removal["axis"] = vec(removal["axis"])
    if "axis_point" in removal:
        removal["axis_point"] = pt(removal["axis_point"])
    path = []
    for seg in removal.get("path", []):
        if "translate" in seg:
            path.append({"translate": vec(seg["translate"])})
        else:
            s = seg["screw"]
            path.append({"screw": {**s, "axis": vec(s["axis"]), "point": pt(s["point"])}})
    if path:
        removal["path"] = path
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
# 7. registry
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
