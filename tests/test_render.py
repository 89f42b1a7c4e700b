"""Tests of the ray-cast renderer (kernels/render.py) and of plan pictures (asmwarp/render.py).

References: analytic silhouettes (a sphere's rays within its radius of the centre, a cube's
orthographic square), Lambert's law on known face normals, and for pictures the convex hull of a
box part's projected corners, which is exactly its silhouette.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
import warp as wp
from PIL import Image
from scipy import ndimage
from scipy.spatial import Delaunay

from asmwarp.assembly import InputError, assembly_from_meshes
from asmwarp.kernels.render import Camera, render
from asmwarp.render import (
    RenderConfig,
    exploded_poses,
    frame_camera,
    part_colors,
    plan_camera,
    render_exploded,
    render_plan_gif,
    render_plan_sheet,
)

SHADE = {"ambient": 0.3, "diffuse": 0.7, "background": (1.0, 0.9, 0.8)}
"""Kernel lighting of the kernel tests; the background is no part colour times any shade."""
HEADLIGHT = (0.0, 0.0, 1.0)
"""Key light towards the viewer, camera frame: a face seen head-on gets ambient + diffuse."""
GEOM_EPS = 1e-4
"""Rays this close to a silhouette bound [unit] are left undecided (float32 ray arithmetic)."""
COLOR_TOL = 3
"""uint8 error allowed in a picture's pixel against shade x colour (rounding, box filter)."""
CFG = RenderConfig(panel_width=96, panel_height=80, label_height=12, path_width=0)
"""Small panels without paths: colours can be checked inside each part's silhouette."""
ERODE = 2
"""Pixels trimmed from a silhouette's edge before its colour is checked (outline, anti-aliasing) [px]."""


def _mesh(mesh: trimesh.Trimesh, device: str) -> wp.Mesh:
    return wp.Mesh(points=wp.array(np.asarray(mesh.vertices, np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(np.asarray(mesh.faces, np.int32).ravel(), dtype=wp.int32, device=device))


def _translation(t) -> np.ndarray:
    return trimesh.transformations.translation_matrix(t)


def _reference_rays(camera: Camera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(height, width, 3) unit directions of a pinhole camera's pixel-centre rays, written from
    the documented convention independently of the kernel; and the eye."""
    eye = np.asarray(camera.eye, float)
    forward = np.asarray(camera.target, float) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, camera.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan = math.tan(math.radians(camera.fov_deg) / 2)
    x = (2 * (np.arange(width) + 0.5) / width - 1) * tan * width / height
    y = (1 - 2 * (np.arange(height) + 0.5) / height) * tan
    d = forward + x[None, :, None] * right + y[:, None, None] * up
    return d / np.linalg.norm(d, axis=2, keepdims=True), eye


# --------------------------------------------------------------------------------------------
# the kernel


def test_sphere_silhouette_matches_analytic_projection(device):
    """A ray hits the polyhedral sphere when it passes within its inscribed radius of the
    centre, and misses beyond its circumscribed radius (the vertices, on the unit sphere)."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    inner = float(np.abs(np.einsum("ij,ij->i", sphere.face_normals, sphere.triangles[:, 0])).min())
    centre = np.array([0.2, -0.1, 0.3])
    camera = Camera(eye=(0.5, -4.0, 1.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=40.0)
    width, height = 64, 48
    _, index = render([_mesh(sphere, device)], _translation(centre)[None, None], np.array([[1.0, 0.0, 0.0]]),
                      camera, width, height, visible=None, light=HEADLIGHT, **SHADE, device=device)
    dirs, eye = _reference_rays(camera, width, height)
    dist = np.linalg.norm(np.cross(centre - eye, dirs), axis=2)
    hit, miss = dist < inner - GEOM_EPS, dist > 1.0 + GEOM_EPS
    assert hit.sum() > 0.1 * width * height and miss.sum() > 0.1 * width * height
    np.testing.assert_array_equal(index[0][hit], 0)
    np.testing.assert_array_equal(index[0][miss], -1)
    assert (~hit & ~miss).sum() < 0.1 * hit.sum()  # the rim band between the two radii is thin
    # project() inverts the ray generation: the centre lands in the pixel whose ray passes nearest
    pixel, _ = camera.project(centre[None], width, height)
    assert np.unravel_index(np.argmin(dist), dist.shape) == (int(pixel[0, 1]), int(pixel[0, 0]))


def test_cube_orthographic_square_and_lambert_shading(device):
    """Orthographic view down -z of a unit cube: the silhouette is the square |x|, |y| < 0.5, lit
    head-on; tilted 30 deg about x, the face under the image centre has cos 30 to the light."""
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    camera = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov_deg=30.0, ortho_height=2.0)
    size = 33  # odd, so that the middle pixel's ray is the optical axis
    tilt = trimesh.transformations.rotation_matrix(math.radians(30.0), [1.0, 0.0, 0.0])
    colors = np.array([[[0.2, 0.6, 1.0]], [[1.0, 0.5, 0.25]]])
    rgb, index = render([_mesh(cube, device)], np.stack([np.eye(4), tilt])[:, None], colors, camera, size, size,
                        visible=None, light=HEADLIGHT, **SHADE, device=device)
    centres = 2 * (np.arange(size) + 0.5) / size - 1  # pixel centres [unit]: half-height 1, square image
    x, y = np.meshgrid(centres, -centres)
    inside = (np.abs(x) < 0.5 - GEOM_EPS) & (np.abs(y) < 0.5 - GEOM_EPS)
    outside = (np.abs(x) > 0.5 + GEOM_EPS) | (np.abs(y) > 0.5 + GEOM_EPS)
    np.testing.assert_array_equal(index[0][inside], 0)
    np.testing.assert_array_equal(index[0][outside], -1)
    lit = colors[0, 0] * (SHADE["ambient"] + SHADE["diffuse"])
    np.testing.assert_allclose(rgb[0][inside], np.broadcast_to(lit, rgb[0][inside].shape), atol=1e-6)
    np.testing.assert_allclose(rgb[0][outside], np.broadcast_to(SHADE["background"], rgb[0][outside].shape), atol=1e-6)
    mid = size // 2
    assert index[1, mid, mid] == 0
    tilted = colors[1, 0] * (SHADE["ambient"] + SHADE["diffuse"] * math.cos(math.radians(30.0)))
    np.testing.assert_allclose(rgb[1, mid, mid], tilted, atol=1e-5)
    # lit from behind the cube (away from the viewer): the face seen gets the ambient light only
    rgb, _ = render([_mesh(cube, device)], np.eye(4)[None, None], colors[0], camera, size, size, visible=None,
                    light=(-1.0, 0.0, -1.0), **SHADE, device=device)
    np.testing.assert_allclose(rgb[0][inside], np.broadcast_to(colors[0, 0] * SHADE["ambient"], rgb[0][inside].shape),
                               atol=1e-6)


def test_two_parts_index_colour_hiding_and_nearest_hit(device):
    """Each part's projected centre shows its index and colour; a hidden part shows what is
    behind it; the sphere (tested first) moved in front of the cube wins the cube's pixel."""
    meshes = [_mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.5), device),
              _mesh(trimesh.creation.box(extents=(1.0, 1.0, 1.0)), device)]
    camera = Camera(eye=(0.0, -6.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=40.0)
    width, height = 64, 48
    sphere_at, cube_at = [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    sphere_front = [2.0 / 3.0, -2.0, 0.0]  # on the eye's ray to the cube's centre
    poses = np.stack([
        [_translation(sphere_at), _translation(cube_at)],
        [_translation(sphere_at), _translation(cube_at)],
        [_translation(sphere_front), _translation(cube_at)],
    ])
    visible = np.array([[True, True], [False, True], [True, True]])
    colors = np.array([[0.9, 0.2, 0.1], [0.1, 0.4, 0.9]])
    rgb, index = render(meshes, poses, colors, camera, width, height, visible=visible, light=HEADLIGHT, **SHADE,
                        device=device)
    pixels, depth = camera.project(np.array([sphere_at, cube_at]), width, height)
    assert (depth > 0).all()
    (sc, sr), (cc, cr) = pixels.astype(int)
    assert index[0, sr, sc] == 0 and index[0, cr, cc] == 1
    for (r, c), part in (((sr, sc), 0), ((cr, cc), 1)):
        shade = rgb[0, r, c] / colors[part]
        np.testing.assert_allclose(shade, shade[0], atol=1e-5)  # the part's colour times one shade
        assert SHADE["ambient"] - 1e-6 <= shade[0] <= SHADE["ambient"] + SHADE["diffuse"] + 1e-6
    assert index[1, sr, sc] == -1 and index[1, cr, cc] == 1
    np.testing.assert_allclose(rgb[1, sr, sc], SHADE["background"], atol=1e-6)
    assert index[2, cr, cc] == 0


# --------------------------------------------------------------------------------------------
# plan pictures

A_LIFT, B_SLIDE = np.array([0.0, 0.0, 3.0]), np.array([3.0, 0.0, 0.0])
"""Where the plan's steps take part a (up) and part b (sideways) [unit]."""
NFRAME = 7
"""Frames per step of the hand-written plan."""


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=_translation((lo + hi) / 2))


def _step(part: str, travel: np.ndarray, label: str, *, reverse: bool = False) -> dict:
    frames = [{part: _translation(travel * k / (NFRAME - 1)).tolist()} for k in range(NFRAME)]
    return {
        "parts": [part], "status": "success", "frames": frames[::-1] if reverse else frames,
        "actions": [{"kind": "force", "axis": [0, 0, 1], "magnitude": 100.0, "label": label,
                     "start_frame": 0, "end_frame": NFRAME - 1}],
        "depth": 1, "nodes_expanded": 1, "sim_steps": NFRAME, "max_penetration": 0.0,
    }


@pytest.fixture(scope="module")
def scene():
    """A plate (z in [-1, 0]) with two unit blocks a and b on it, placed so that seen from the
    default view a block projects onto the plate's top; a plan lifts a by A_LIFT, then
    slides b by B_SLIDE; its assembly steps reverse that (b first)."""
    assembly = assembly_from_meshes("blocks", {
        "base": _box([-2, -2, -1], [2, 2, 0]),
        "a": _box([-0.5, -1.5, 0], [0.5, -0.5, 1]),
        "b": _box([1.0, -1.5, 0], [2.0, -0.5, 1]),
    })
    plan = {
        "schema": "asmwarp.plan/1", "assembly": {"name": "blocks", "source": "inline"},
        "parts": ["a", "b", "base"], "status": "success", "planner": "hand", "config": {}, "seed": 0,
        "device": "cpu", "time_s": 0.0,
        "disassembly": [_step("a", A_LIFT, "+z"), _step("b", B_SLIDE, "+x")],
        "assembly_steps": [_step("b", B_SLIDE, "-x", reverse=True), _step("a", A_LIFT, "-z", reverse=True)],
    }
    return assembly, plan


def _corners(assembly, part: str, offset) -> np.ndarray:
    """(8, 3) corners of the part's bounding box moved by ``offset`` [unit]."""
    lo, hi = assembly.parts[assembly.index(part)].mesh.bounds + np.asarray(offset, float)
    return np.array([[(hi if c >> axis & 1 else lo)[axis] for axis in range(3)] for c in range(8)])


def _silhouette(camera: Camera, assembly, part: str, offset, config: RenderConfig = CFG, *,
                erode: int = ERODE, dilate: int = 0) -> np.ndarray:
    """(panel_height, panel_width) bool: pixels inside the box part's projected hull when moved by
    ``offset``, label strip False."""
    pixels, depth = camera.project(_corners(assembly, part, offset), config.panel_width, config.view_height)
    assert (depth > 0).all()
    cols, rows = np.meshgrid(np.arange(config.panel_width) + 0.5, np.arange(config.view_height) + 0.5)
    inside = Delaunay(pixels).find_simplex(np.stack([cols.ravel(), rows.ravel()], axis=1)) >= 0
    mask = inside.reshape(rows.shape)
    if erode:
        mask = ndimage.binary_erosion(mask, iterations=erode)
    if dilate:
        mask = ndimage.binary_dilation(mask, iterations=dilate)
    assert mask.any()
    return np.concatenate([np.zeros((config.label_height, config.panel_width), bool), mask])


def _tinted(pixels: np.ndarray, color, config: RenderConfig = CFG) -> np.ndarray:
    """(N,) bool: which uint8 pixels are ``color`` times a shade the lighting can give."""
    c = 255.0 * np.asarray(color, float)
    p = pixels.reshape(-1, 3).astype(float)
    shade = p @ c / (c @ c)
    close = (np.abs(p - shade[:, None] * c) <= COLOR_TOL).all(axis=1)
    return close & (shade >= config.ambient - 0.02) & (shade <= config.ambient + config.diffuse + 0.02)


def _shows_plate_top(panel: np.ndarray, camera: Camera, assembly, part: str) -> bool:
    """Whether the panel shows the grey plate's top (normal +z, one shade) all over where the
    part stands in the assembled state: the part is absent."""
    right, up, forward = camera.basis()
    light = np.asarray(CFG.light) @ np.stack([right, up, -forward])
    shade = CFG.ambient + CFG.diffuse * max(light[2] / np.linalg.norm(light), 0.0)
    seen = panel[_silhouette(camera, assembly, part, 0)].astype(float)
    return bool((np.abs(seen - 255 * np.asarray(CFG.fixed_color) * shade) <= COLOR_TOL).all())


def _panels(path, config: RenderConfig = CFG) -> list[np.ndarray]:
    sheet = np.asarray(Image.open(path).convert("RGB"))
    h, w = config.panel_height, config.panel_width
    return [sheet[r:r + h, c:c + w] for r in range(0, sheet.shape[0], h) for c in range(0, sheet.shape[1], w)]


def test_sheet_size_and_part_colours(scene, tmp_path):
    assembly, plan = scene
    path = render_plan_sheet(plan, assembly, tmp_path / "steps.png", config=CFG)
    assert Image.open(path).size == (2 * CFG.panel_width, CFG.panel_height)
    assert [p.name for p in tmp_path.iterdir()] == ["steps.png"]  # the temporary file was renamed
    camera = plan_camera(plan, assembly, config=CFG)
    blue, orange = part_colors(assembly, CFG)[[assembly.index("a"), assembly.index("b")]]
    first, second = _panels(path)
    a_out = _silhouette(camera, assembly, "a", A_LIFT)
    b_rest, b_out = _silhouette(camera, assembly, "b", 0), _silhouette(camera, assembly, "b", B_SLIDE)
    assert _tinted(first[a_out], blue).all()  # step 1: a highlighted where it ends
    assert _tinted(first[b_rest & ~a_out], CFG.fixed_color).all()  # b in place, grey
    assert not _tinted(first, orange).any()
    assert _tinted(second[b_out], orange).all()  # step 2: b highlighted where it ends
    assert not _tinted(second, blue).any()
    assert _shows_plate_top(second, camera, assembly, "a")  # a was removed by step 1
    assert (first[:CFG.label_height] < 128).all(axis=2).any()  # the label's (anti-aliased) black text


def test_sheet_draws_centre_paths(scene, tmp_path):
    assembly, plan = scene
    config = RenderConfig(panel_width=96, panel_height=80, label_height=12, path_width=3, path_color=(1.0, 0.0, 1.0))
    camera = plan_camera(plan, assembly, config=config)
    panels = _panels(render_plan_sheet(plan, assembly, tmp_path / "paths.png", config=config), config)
    centres = {p.id: p.mesh.bounds.mean(axis=0) for p in assembly.parts}
    for panel, mid in zip(panels, (centres["a"] + A_LIFT / 2, centres["b"] + B_SLIDE / 2)):
        pixel, _ = camera.project(mid[None], config.panel_width, config.view_height)
        # a 3 px line covers the pixel of its centre line's point
        np.testing.assert_array_equal(panel[int(pixel[0, 1]) + config.label_height, int(pixel[0, 0])], [255, 0, 255])


def test_assembly_phase_sheet(scene, tmp_path):
    """Assembly steps: the base is in place from the start, each part is shown at its start pose
    (the first frame), and parts not yet placed are absent."""
    assembly, plan = scene
    path = render_plan_sheet(plan, assembly, tmp_path / "assembly.png", phase="assembly", config=CFG)
    camera = plan_camera(plan, assembly, phase="assembly", config=CFG)
    blue, orange = part_colors(assembly, CFG)[[assembly.index("a"), assembly.index("b")]]
    first, second = _panels(path)
    assert _tinted(first[_silhouette(camera, assembly, "b", B_SLIDE)], orange).all()
    assert _shows_plate_top(first, camera, assembly, "a")  # a is not placed yet
    assert _tinted(second[_silhouette(camera, assembly, "a", A_LIFT)], blue).all()
    assert _tinted(second[_silhouette(camera, assembly, "b", 0)], CFG.fixed_color).all()


def _gif_frames(path) -> tuple[list[np.ndarray], list[int]]:
    frames, durations = [], []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
            durations.append(im.info["duration"])
    return frames, durations


def test_gif_changes_only_where_parts_move(scene, tmp_path):
    assembly, plan = scene
    path = render_plan_gif(plan, assembly, tmp_path / "anim.gif", config=CFG)
    frames, durations = _gif_frames(path)
    assert len(frames) == 2 * NFRAME
    assert durations == [CFG.gif_frame_ms] * (2 * NFRAME - 1) + [CFG.gif_end_ms]
    camera = plan_camera(plan, assembly, config=CFG)
    swept = np.zeros(frames[0].shape[:2], bool)
    swept[:CFG.label_height] = True  # the label names the step
    for part, travel in (("a", A_LIFT), ("b", B_SLIDE)):
        for k in range(NFRAME):
            swept |= _silhouette(camera, assembly, part, travel * k / (NFRAME - 1), erode=0, dilate=ERODE)
    first, last = frames[0], frames[-1]
    assert (~swept).sum() > 0.3 * swept.size
    np.testing.assert_array_equal(first[~swept], last[~swept])
    a_rest = _silhouette(camera, assembly, "a", 0)
    assert (first[a_rest] != last[a_rest]).any(axis=1).all()  # a highlighted, then gone
    b_out = _silhouette(camera, assembly, "b", B_SLIDE)
    assert (first[b_out] != last[b_out]).any(axis=1).all()  # nothing there, then b


def test_gif_subsamples_to_max_frames(scene, tmp_path):
    assembly, plan = scene
    config = RenderConfig(panel_width=48, panel_height=40, label_height=0, gif_max_frames=5)
    frames, _ = _gif_frames(render_plan_gif(plan, assembly, tmp_path / "short.gif", config=config))
    assert len(frames) == config.gif_max_frames


def test_exploded_view(scene, tmp_path):
    assembly, _ = scene
    config = RenderConfig(panel_width=160, panel_height=120, label_height=12, explode_factor=1.0)
    poses = exploded_poses(assembly, config.explode_factor)
    centre = assembly.bounds().mean(axis=0)
    for part, pose in zip(assembly.parts, poses):
        c = part.mesh.bounds.mean(axis=0)
        np.testing.assert_allclose(pose[:3, :3], np.eye(3))
        np.testing.assert_allclose(c + pose[:3, 3], c + config.explode_factor * (c - centre))
    path = render_exploded(assembly, tmp_path / "exploded.png", config=config)
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape == (config.panel_height, config.panel_width, 3)
    corners = [_corners(assembly, part.id, pose[:3, 3]) for part, pose in zip(assembly.parts, poses)]
    camera = frame_camera(np.concatenate(corners), config, config.panel_width, config.view_height)
    for part, color, pose in zip(assembly.parts, part_colors(assembly, config), poses):
        mask = _silhouette(camera, assembly, part.id, pose[:3, 3], config)
        assert _tinted(image[mask], color, config).mean() > 0.5  # the id label covers some of it


# --------------------------------------------------------------------------------------------
# bad input


def test_bad_plans_raise_input_error_and_write_nothing(scene, tmp_path):
    assembly, plan = scene
    cases = {
        "not 4x4": (lambda p: p["disassembly"][0]["frames"][2].update(a=np.eye(3).tolist()), "step 1 frame 2"),
        "unknown part": (lambda p: p["disassembly"][1]["frames"][0].update(ghost=np.eye(4).tolist()), "ghost"),
        "no assembly steps": (lambda p: p.pop("assembly_steps"), "assembly_steps"),
    }
    for name, (corrupt, words) in cases.items():
        bad = json.loads(json.dumps(plan))
        corrupt(bad)
        plan_file = tmp_path / f"{name}.json"
        plan_file.write_text(json.dumps(bad))
        out = tmp_path / f"{name}.png"
        with pytest.raises(InputError) as err:
            render_plan_sheet(plan_file, assembly, out, phase="assembly" if name == "no assembly steps" else
                              "disassembly", config=CFG)
        assert str(plan_file) in str(err.value) and words in str(err.value)
        assert not out.exists()
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".json"] * len(cases)


def test_config_rejects_a_view_along_up():
    with pytest.raises(ValueError, match="parallel"):
        RenderConfig(view_direction=(0.0, 0.0, 2.0), up=(0.0, 0.0, 1.0))
