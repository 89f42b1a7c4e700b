"""Signed-distance grids (kernels/sdf.py, asmwarp/sdf.py) against analytic and exact references.

Conventions: our SDF is negative inside; trimesh's ``signed_distance`` is positive inside, so it
is compared negated. Every grid is built once per module (and device). The banded build
parameters come from ``SdfConfig()`` so that the tests follow the shipped defaults.

Bounds used below (h = fine cell, hc = coarse cell = coarse_factor * h, per axis):

* Jensen bound on trilinear interpolation of any 1-Lipschitz f: with weights w_n (sum 1,
  sum w_n n = p), |I f(p) - f(p)| <= sum w_n |n - p| <= sqrt(sum w_n |n - p|^2)
  = sqrt(sum_i h_i^2 f_i (1 - f_i)) <= |h| / 2: half the cell diagonal.
* For convex f (sphere, box) the interpolant never underestimates (Jensen): I f >= f.
* For C2 f, the tensor-product linear error is <= sum_i h_i^2 / 8 * max |d_ii f|; for the
  distance to a sphere of radius rho the second derivatives are <= 1 / rho.
* Near a ridge where f = max(a.x, b.x) (a convex edge seen from inside, a facet kink), the
  error is <= |(b - a) * h| / 4 (same Jensen argument applied to max(0, t) = (t + |t|) / 2).
"""

from __future__ import annotations

import inspect
import math
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from asmwarp.config import SdfConfig
from asmwarp.kernels.sdf import CULL_BLOCK, build_sdf, build_sdf_exact, cull_grid, may_penetrate, sample_sdf
from asmwarp.sdf import cache_dir, grid_layout, mesh_key, part_sdf

CFG = SdfConfig()
"""The shipped build parameters."""
F32 = 1e-5
"""Agreement of two float32 evaluations of the same distance: positions and values below ~3
units carry ~2e-7 rounding each; 1e-5 leaves a wide margin and is far below any cell."""
RNG_SEED = 12345


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


class Grid:
    """A built grid and the quantities the bounds need."""

    def __init__(self, mesh: trimesh.Trimesh, config: SdfConfig, device: str, exact: bool = False):
        self.mesh = mesh
        self.config = config
        self.device = device
        self.origin, self.h, self.dims = grid_layout(mesh.vertices.min(0), mesh.vertices.max(0), config)
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        self.values = build(v, f, self.origin, self.h, self.dims, config, device)
        self.exact = build_sdf_exact(v, f, self.origin, self.h, self.dims, device=device) if exact else None
        self.hc = self.h * config.coarse_factor
        self.coarse_diag = float(np.linalg.norm(self.hc))
        self.band = config.band_cells * self.coarse_diag
        self.upper = self.origin + (self.dims - 1) * self.h
        self.nodes = node_positions(self.origin, self.h, self.dims)
        self.coarse = coarse_interpolant(v, f, self.origin, self.h, self.dims, config, device)
        """The coarse value the refine pass sees at every fine node (rebuilt with the same kernels)."""

    @property
    def refined(self) -> np.ndarray:
        """Nodes the build queries exactly (|coarse| <= band), less a 1e-5 sliver at the band's
        edge where float32 rounding of the node position may flip the test."""
        return np.abs(self.coarse) <= self.band - F32

    def sample(self, points: np.ndarray) -> np.ndarray:
        return sample_sdf(self.values, self.origin, self.h, points, device=self.device)


def build(v, f, origin, h, dims, config: SdfConfig, device: str, **override) -> np.ndarray:
    """build_sdf with every keyword it takes from ``config`` (as part_sdf does), unless overridden."""
    kwargs = {}
    for name, par in inspect.signature(build_sdf).parameters.items():
        if par.kind is not par.KEYWORD_ONLY or name == "device":
            continue
        if name in override:
            kwargs[name] = override[name]
        elif hasattr(config, name):
            kwargs[name] = getattr(config, name)
    return build_sdf(v, f, origin, h, dims, device=device, **kwargs)


def node_positions(origin, h, dims) -> np.ndarray:
    axes = [origin[i] + np.arange(dims[i]) * h[i] for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def coarse_interpolant(v, f, origin, h, dims, config, device) -> np.ndarray:
    """The coarse grid (exact at coarse nodes, as build_sdf's first pass) sampled at fine nodes."""
    hc = np.asarray(h) * config.coarse_factor
    hi = origin + (dims - 1) * h
    cdims = (np.ceil((hi - origin) / hc - 1e-9).astype(np.int64) + 1).astype(np.int32)
    coarse = build_sdf_exact(v, f, origin, hc, cdims, device=device)
    nodes = node_positions(origin, h, dims).reshape(-1, 3)
    return sample_sdf(coarse, origin, hc, nodes, device=device)[:, 0].reshape(tuple(dims))


def near_surface_points(mesh: trimesh.Trimesh, n: int, spread: float, seed: int) -> np.ndarray:
    """Surface samples pushed along the face normal by a uniform offset in [-spread, spread]."""
    pts, fi = trimesh.sample.sample_surface(mesh, n, seed=seed)
    off = np.random.default_rng(seed).uniform(-spread, spread, (n, 1))
    return pts + mesh.face_normals[fi] * off


def box_sdf(p: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact SDF of the box |x_i| <= b_i, negative inside."""
    q = np.abs(p) - b
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def make_nut(hole_r: float = 0.45) -> trimesh.Trimesh:
    """Hexagonal prism (circumradius 1, height 0.6) minus a 48-gon hole of radius hole_r."""
    prism = trimesh.creation.cylinder(radius=1.0, height=0.6, sections=6)
    hole = trimesh.creation.cylinder(radius=hole_r, height=1.0, sections=48)
    nut = trimesh.boolean.difference([prism, hole], engine="manifold")
    assert nut.is_watertight and nut.is_volume
    return nut


# ---------------------------------------------------------------------------------------------
# module-scoped grids (one build per device)
# ---------------------------------------------------------------------------------------------

SPHERE_R = 1.0
BOX_B = np.array([0.53, 0.37, 0.29])
"""Half extents; with margin 0.12 no grid node lies on the surface (a zero has no sign)."""
NUT_HOLE_R, NUT_HEIGHT = 0.45, 0.6
TORUS_R, TORUS_r = 1.0, 0.35


@pytest.fixture(scope="module")
def sphere(device) -> Grid:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=SPHERE_R)
    return Grid(mesh, SdfConfig(margin=0.3), device)


@pytest.fixture(scope="module")
def box(device) -> Grid:
    mesh = trimesh.creation.box(extents=2 * BOX_B)
    return Grid(mesh, SdfConfig(margin=0.12), device)


@pytest.fixture(scope="module")
def torus(device) -> Grid:
    mesh = trimesh.creation.torus(major_radius=TORUS_R, minor_radius=TORUS_r, major_sections=48,
                                  minor_sections=24)
    return Grid(mesh, SdfConfig(margin=0.2), device, exact=True)


@pytest.fixture(scope="module")
def nut(device) -> Grid:
    return Grid(make_nut(), SdfConfig(margin=0.2), device)


def sphere_facet_error(mesh: trimesh.Trimesh) -> float:
    """r minus the inscribed radius: the deepest point of a face below the true sphere. The
    icosphere is convex with vertices on the sphere, so ball(r - eps) c mesh c ball(r), hence
    |x| - r <= sdf_mesh <= |x| - r + eps everywhere (SDFs are monotone under inclusion)."""
    plane = np.abs(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0]))
    return float(SPHERE_R - plane.min())


# ---------------------------------------------------------------------------------------------
# 1. sphere
# ---------------------------------------------------------------------------------------------


def test_sphere_nodes(sphere: Grid):
    eps = sphere_facet_error(sphere.mesh)
    assert 1e-4 < eps < 1e-3  # r (1 - cos) of the ~2 degree facets at subdivision 5
    ref = np.linalg.norm(sphere.nodes, axis=-1) - SPHERE_R
    err = sphere.values - ref
    band = sphere.refined
    assert band.sum() > 10_000
    # refined nodes hold the exact mesh distance: 0 <= err <= eps (+ float32)
    assert err[band].min() >= -F32
    assert err[band].max() <= eps + F32
    # every cell touching the surface is built from exact nodes: nodes within a fine cell
    # diagonal of the surface are refined
    assert band[np.abs(ref) < np.linalg.norm(sphere.h)].all()
    # far nodes keep the coarse interpolant: Jensen, |err| <= coarse half diagonal (+ facets);
    # reached at the sphere's centre, a coarse cell centre on the medial axis
    far = ~band
    assert np.abs(err[far]).max() <= 0.5 * sphere.coarse_diag + eps + F32
    # the mesh SDF lies in [ref, ref + eps], so ref's sign is the mesh's where |ref| > eps
    signed = np.abs(ref) > eps + F32
    assert (np.sign(sphere.values) == np.sign(ref))[signed].all()


def test_sphere_samples(sphere: Grid):
    """Trilinear samples within 2 cells of the surface: the sphere SDF is convex, so the
    interpolant lies above it; its excess is <= sum h_i^2 / 8 * (1 / rho_min) with
    rho_min = r - 2h, and the node values exceed it by at most the facet error."""
    rng = np.random.default_rng(RNG_SEED)
    h = sphere.h.max()
    dirs = rng.normal(size=(4000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rad = SPHERE_R + rng.uniform(-2 * h, 2 * h, 4000)
    s = sphere.sample(dirs * rad[:, None])
    err = s[:, 0] - (rad - SPHERE_R)
    bound = sphere_facet_error(sphere.mesh) + np.sum(sphere.h**2) / 8 / (SPHERE_R - 3 * h)
    assert err.min() >= -F32
    assert err.max() <= bound + F32, (err.max(), bound)


# ---------------------------------------------------------------------------------------------
# 2. box
# ---------------------------------------------------------------------------------------------


def test_box_layout_and_nodes(box: Grid):
    np.testing.assert_allclose(box.h, np.minimum(0.05, 2 * BOX_B / 20))
    ref = box_sdf(box.nodes, BOX_B)
    assert np.abs(ref).min() > 1e-3  # no node on the surface, so every sign is defined
    band = box.refined
    assert band[np.abs(ref) < np.linalg.norm(box.h)].all()  # cells touching the surface
    # exact mesh distance = exact box distance; 1e-4 allows float32 vertices and positions
    np.testing.assert_allclose(box.values[band], ref[band], atol=1e-4, rtol=0)
    # far nodes: Jensen bound (half coarse diagonal)
    assert np.abs(box.values - ref).max() <= 0.5 * box.coarse_diag + F32
    assert (np.sign(box.values) == np.sign(ref)).all()


# ---------------------------------------------------------------------------------------------
# 3. banded build == exact build (torus)
# ---------------------------------------------------------------------------------------------


def test_banded_matches_exact_on_refined_nodes(torus: Grid):
    """The build's contract: nodes whose coarse value is within the band are queried exactly,
    the others keep the coarse interpolant; the sign is the exact one everywhere."""
    band = torus.refined
    assert band.sum() > 5_000
    np.testing.assert_allclose(torus.values[band], torus.exact[band], atol=F32, rtol=0)
    outside = np.abs(torus.coarse) > torus.band + F32
    np.testing.assert_allclose(torus.values[outside], torus.coarse[outside], atol=F32, rtol=0)
    assert (np.sign(torus.values) == np.sign(torus.exact)).all()
    # Jensen bound on what the coarse interpolant may err by
    assert np.abs(torus.values - torus.exact).max() <= 0.5 * torus.coarse_diag + F32


def test_banded_matches_exact_within_band(torus: Grid):
    """Exact wherever the *true* distance is within SdfConfig.band_cells' promise: the coarse
    interpolant errs by at most half a coarse diagonal, so |d| < band - diag/2 is refined."""
    radius = torus.band - 0.5 * torus.coarse_diag
    assert radius > 0.09  # the promise: about 0.1 unit with the default cells
    m = np.abs(torus.exact) < radius
    err = np.abs(torus.values - torus.exact)[m]
    assert err.max() <= F32, (
        f"{(err > F32).sum()} of {m.sum()} nodes with |d| < {radius:.3f} differ from "
        f"the exact build by up to {err.max():.4f}"
    )


def test_cpu_build_does_not_depend_on_threads():
    """A CPU build split over 1 or 3 host threads gives the grid of the default split (every
    core), bit for bit, banded and exact: each node is computed alone. (Host threads split CPU
    builds only, so this runs on the CPU whatever devices exist.)"""
    mesh = trimesh.creation.torus(major_radius=TORUS_R, minor_radius=TORUS_r, major_sections=48, minor_sections=24)
    config = SdfConfig(margin=0.2)
    origin, h, dims = grid_layout(mesh.vertices.min(0), mesh.vertices.max(0), config)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    banded = [build(v, f, origin, h, dims, config, "cpu", threads=t) for t in (0, 1, 3)]
    exact = [build_sdf_exact(v, f, origin, h, dims, device="cpu", threads=t) for t in (0, 3)]
    for grid in banded[1:]:
        np.testing.assert_array_equal(grid, banded[0])
    np.testing.assert_array_equal(exact[1], exact[0])
    assert np.any(banded[0] < 0.0) and np.any(banded[0] > 0.0)


def test_signs_resolved_from_neighbours(torus: Grid):
    """A wide band: most band nodes are farther than a cell from the surface and take their sign
    from a neighbouring region instead of a winding-number query; still exact in the band, and
    the same sign everywhere."""
    cfg = SdfConfig(margin=0.2, band_cells=1.5)
    v, f = np.asarray(torus.mesh.vertices), np.asarray(torus.mesh.faces)
    vals = build(v, f, torus.origin, torus.h, torus.dims, cfg, torus.device)
    band = np.abs(torus.coarse) <= cfg.band_cells * torus.coarse_diag - F32
    np.testing.assert_allclose(vals[band], torus.exact[band], atol=F32, rtol=0)
    assert (np.sign(vals) == np.sign(torus.exact)).all()


# ---------------------------------------------------------------------------------------------
# 4. torus and nut against trimesh's exact mesh distance
# ---------------------------------------------------------------------------------------------


def _trimesh_sdf(mesh, pts):
    return -trimesh.proximity.signed_distance(mesh, pts)  # trimesh: positive inside


def _check_nodes_vs_trimesh(g: Grid, n: int = 800):
    idx = np.flatnonzero(g.refined.ravel())
    idx = np.random.default_rng(RNG_SEED).choice(idx, size=min(n, idx.size), replace=False)
    pts = g.nodes.reshape(-1, 3)[idx]
    np.testing.assert_allclose(g.values.ravel()[idx], _trimesh_sdf(g.mesh, pts), atol=F32, rtol=0)


def test_torus_vs_trimesh(torus: Grid):
    _check_nodes_vs_trimesh(torus)
    pts = near_surface_points(torus.mesh, 1500, 2 * torus.h.max(), seed=1)
    ref = _trimesh_sdf(torus.mesh, pts)
    # smooth term: sum h_i^2 / 8 / rho_min (rho_min = r - 2 h for the tube's inner side);
    # facet kinks: |dn| h_max / 4 with |dn| = 2 sin(pi / minor_sections) (the larger dihedral)
    h = torus.h
    tol = np.sum(h**2) / 8 / (TORUS_r - 2 * h.max()) + 2 * math.sin(math.pi / 24) * h.max() / 4
    assert tol < 0.15 * h.max()
    np.testing.assert_allclose(torus.sample(pts)[:, 0], ref, atol=tol, rtol=0)
    # centre of the ring: outside, at distance = apothem of the inner 48-gon; a medial-axis point
    # beyond the band, so the coarse interpolant (under, by <= half a coarse diagonal)
    centre = torus.sample(np.zeros((1, 3)))[0, 0]
    apothem = (TORUS_R - TORUS_r) * math.cos(math.pi / 48)
    assert 0 < centre <= apothem + F32
    assert centre >= apothem - 0.5 * torus.coarse_diag


def test_nut_vs_trimesh(nut: Grid):
    _check_nodes_vs_trimesh(nut)
    pts = near_surface_points(nut.mesh, 1500, 2 * nut.h.max(), seed=2)
    ref = _trimesh_sdf(nut.mesh, pts)
    # sharp convex edges: inside, f = max of two planes, error <= |dn * h| / 4 = 0.29 h_max for
    # a 90 degree top/side edge at h = (0.05, 0.05, 0.03); outside, the distance to an edge or a
    # vertex (a cone) errs by at most 0.15 h (edge) / 0.26 h (vertex) at a cube cell's centre.
    # warp-notes measured 0.013 = 0.26 h at h = 0.05. Hence 0.3 h_max.
    tol = 0.3 * nut.h.max()
    np.testing.assert_allclose(nut.sample(pts)[:, 0], ref, atol=tol, rtol=0)


def test_nut_signs(nut: Grid):
    # the symmetry axis, through the hole: outside the material, at the hole's apothem
    z = np.linspace(-0.45, 0.45, 37)
    axis = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    vals = nut.sample(axis)[:, 0]
    apothem = NUT_HOLE_R * math.cos(math.pi / 48)
    assert (vals > 0).all(), vals
    inside = np.abs(z) <= NUT_HEIGHT / 2
    # f = apothem there (|d| > band, so coarse interpolant: concave kink, <= half coarse diag under)
    assert vals[inside].max() <= apothem + F32
    assert vals[inside].min() >= apothem - 0.5 * nut.coarse_diag
    exact_axis = _trimesh_sdf(nut.mesh, axis)
    assert (exact_axis > 0).all()
    # inside the material: a ring midway between the hole and the flats
    rm = (NUT_HOLE_R + math.sqrt(3) / 2) / 2
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.concatenate([np.stack([rm * np.cos(t), rm * np.sin(t), np.full_like(t, zz)], 1)
                           for zz in (-0.2, 0.0, 0.2)])
    assert (nut.sample(ring)[:, 0] < 0).all()
    assert (_trimesh_sdf(nut.mesh, ring) < 0).all()


def test_small_hole_nut_signs_in_band(device):
    """A hole narrower than the band, so the nodes on and around the symmetry axis get the
    fine pass's sign (warp-notes saw pseudo-normal signs fail on a nut's axis). Every node's
    sign must equal the exact (winding-number) build's, and the axis must read positive."""
    mesh = make_nut(hole_r=0.1)
    cfg = SdfConfig(margin=0.2)
    origin, h, dims = grid_layout(mesh.vertices.min(0), mesh.vertices.max(0), cfg)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    vals = build(v, f, origin, h, dims, cfg, device)
    exact = build_sdf_exact(v, f, origin, h, dims, device=device)
    bad = (np.sign(vals) != np.sign(exact)) & (np.abs(exact) > F32)  # nodes on a face have no sign
    assert not bad.any(), f"{bad.sum()} sign errors, e.g. at {node_positions(origin, h, dims)[bad][:5]}"
    z = np.linspace(-0.29, 0.29, 59)
    axis = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    assert (sample_sdf(vals, origin, h, axis, device=device)[:, 0] > 0).all()


# ---------------------------------------------------------------------------------------------
# 5. gradients
# ---------------------------------------------------------------------------------------------


def test_sphere_gradient_direction(sphere: Grid):
    """Angle to the radial direction <= facet normal deviation (a face's normal against its
    vertices' radii) + the trilinear gradient's first-order error, h |diag Hess| / 2 =
    h sqrt(2) / (2 rho_min) rad, + 0.5 degree for the O(h^2) terms."""
    rng = np.random.default_rng(RNG_SEED + 1)
    h = sphere.h.max()
    dirs = rng.normal(size=(3000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rad = SPHERE_R + rng.uniform(-h, h, 3000)
    g = sphere.sample(dirs * rad[:, None])[:, 1:]
    m = sphere.mesh
    facet = angle_deg(np.repeat(m.face_normals, 3, axis=0), m.triangles.reshape(-1, 3)).max()
    bound = facet + math.degrees(h * math.sqrt(2) / (2 * (SPHERE_R - 2 * h))) + 0.5
    assert bound < 5.0  # "a few degrees"
    assert angle_deg(g, dirs).max() <= bound


def test_box_face_normals(box: Grid):
    """At face centres the SDF is linear (d = n.p - b) over the whole enclosing cell, on both
    sides of the face, so the trilinear gradient is the face normal exactly (float32)."""
    pts, normals = [], []
    for axis in range(3):
        for s in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = s
            for off in (-0.3, 0.0, 0.3):
                pts.append(n * (BOX_B[axis] + off * box.h[axis]))
                normals.append(n)
    out = box.sample(np.array(pts))
    np.testing.assert_allclose(out[:, 1:], np.array(normals), atol=1e-3, rtol=0)
    np.testing.assert_allclose(out[:, 0], box_sdf(np.array(pts), BOX_B), atol=1e-4, rtol=0)


def test_gradient_is_derivative_of_interpolant(sphere: Grid):
    """Inside one cell the interpolant is linear along each axis, so a central difference with
    both points in the same cell equals the analytic partial exactly; float32 rounding of values
    (~1e-7) and of positions (~1e-7 |p| / h in cell fraction) over a step of 2 * 0.1 h gives
    < 1e-4; atol 1e-3."""
    rng = np.random.default_rng(RNG_SEED + 2)
    n = 300
    idx = np.flatnonzero(sphere.refined.ravel())
    cell = np.array(np.unravel_index(rng.choice(idx, n), tuple(sphere.dims))).T
    cell = np.minimum(cell, sphere.dims - 2)
    frac = rng.uniform(0.2, 0.8, (n, 3))
    p = sphere.origin + (cell + frac) * sphere.h
    grad = sphere.sample(p)[:, 1:]
    fd = np.empty_like(grad)
    for i in range(3):
        step = np.zeros(3)
        step[i] = 0.1 * sphere.h[i]
        fd[:, i] = (sphere.sample(p + step)[:, 0] - sphere.sample(p - step)[:, 0]) / (2 * step[i])
    np.testing.assert_allclose(grad, fd, atol=1e-3, rtol=0)


@pytest.mark.parametrize("name", ["sphere", "torus"])
def test_gradient_magnitude_near_surface(name, device, request):
    """warp-notes: |grad| of the trilinear interpolant is within [0.3, 1.2] near the surface
    (within one cell). Holds on smooth shapes (measured ~[0.91, 1.03])."""
    g: Grid = request.getfixturevalue(name)
    pts = near_surface_points(g.mesh, 2000, g.h.max(), seed=7)
    mag = np.linalg.norm(g.sample(pts)[:, 1:], axis=1)
    assert mag.min() >= 0.3 and mag.max() <= 1.2, (mag.min(), mag.max())


@pytest.mark.parametrize("name", ["box", "nut"])
def test_gradient_magnitude_sharp_shapes(name, device, request):
    """With sharp edges and corners the [0.3, 1.2] range of warp-notes does NOT hold within one
    cell of the surface (box corner: 0.146, box/nut up to 1.26, identical on the exact build, so
    a property of trilinear interpolation, not of the banded build). What the math supports:
    each gradient component is a blend of difference quotients of a 1-Lipschitz function, so
    |grad| <= sqrt(3); and [0.3, 1.2] holds on face interiors, here points farther than two
    cell diagonals from every edge of the part (where f is linear over the whole cell)."""
    g: Grid = request.getfixturevalue(name)
    pts = near_surface_points(g.mesh, 2000, g.h.max(), seed=7)
    mag = np.linalg.norm(g.sample(pts)[:, 1:], axis=1)
    assert mag.max() <= math.sqrt(3) + 1e-4
    # distance to the nearest sharp edge (dihedral > 30 degrees)
    edges = g.mesh.face_adjacency_edges[g.mesh.face_adjacency_angles > math.radians(30)]
    a, b = g.mesh.vertices[edges[:, 0]], g.mesh.vertices[edges[:, 1]]
    ab = b - a
    t = np.clip(np.einsum("pek,ek->pe", pts[:, None] - a[None], ab) / np.sum(ab**2, 1), 0, 1)
    dist = np.linalg.norm(pts[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(1)
    face_interior = dist > 2 * np.linalg.norm(g.h)
    assert face_interior.sum() > 200
    m = mag[face_interior]
    assert m.min() >= 0.3 and m.max() <= 1.2, (m.min(), m.max())


# ---------------------------------------------------------------------------------------------
# 6. outside the grid
# ---------------------------------------------------------------------------------------------


def test_outside_grid_is_conservative(sphere: Grid):
    rng = np.random.default_rng(RNG_SEED + 3)
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    far = dirs * rng.uniform(2.5, 6.0, (500, 1))  # the grid spans |x_i| <= 1.3
    assert (np.abs(far).max(axis=1) > sphere.upper.max()).all()
    clamped = np.clip(far, sphere.origin, sphere.upper)
    v_far = sphere.sample(far)[:, 0]
    v_clamped = sphere.sample(clamped)[:, 0]
    assert (v_far > 0).all()
    assert (v_far >= v_clamped - F32).all()
    np.testing.assert_allclose(v_far, v_clamped + np.linalg.norm(far - clamped, axis=1), atol=1e-4)
    # never deeper than the truth: f is 1-Lipschitz, so f(p) <= f(clamped) + |p - clamped|
    assert (v_far >= np.linalg.norm(far, axis=1) - SPHERE_R - F32).all()


# ---------------------------------------------------------------------------------------------
# 6b. the contact kernels' cull grid
# ---------------------------------------------------------------------------------------------


def test_cull_grid_is_the_least_node_of_each_block():
    """Against a loop over the blocks, on a grid whose sizes are not multiples of the block (the
    last block of each axis is partial)."""
    b = int(CULL_BLOCK)
    values = np.random.default_rng(RNG_SEED + 4).normal(size=(2 * b + 2, b + 1, 3 * b)).astype(np.float32)
    cull = cull_grid(values)
    nblock = [-(-(n - 1) // b) for n in values.shape]
    assert cull.shape == tuple(nblock)
    for i, j, k in np.ndindex(*cull.shape):
        block = values[i * b:(i + 1) * b + 1, j * b:(j + 1) * b + 1, k * b:(k + 1) * b + 1]
        assert cull[i, j, k] == block.min()


@pytest.mark.parametrize("name", ["torus", "nut"])
def test_cull_never_drops_a_penetrating_point(name, device, request):
    """Where the cull says a point cannot penetrate, the trilinear sample is >= 0 (exactly, so
    the contact kernels' results do not change), inside the grid and out; and it rules out most
    points more than two block diagonals outside the surface."""
    g: Grid = request.getfixturevalue(name)
    rng = np.random.default_rng(RNG_SEED + 5)
    span = g.upper - g.origin
    points = np.concatenate([
        rng.uniform(g.origin - 0.2 * span, g.upper + 0.2 * span, (20000, 3)),
        near_surface_points(g.mesh, 20000, 2.0 * float(np.linalg.norm(g.h)), RNG_SEED + 5),
    ])
    value = g.sample(points)[:, 0]
    may = may_penetrate(g.values, g.origin, g.h, points, device=g.device)
    assert (value[~may] >= 0.0).all()
    assert may[value < 0.0].all()
    far = value > float(np.linalg.norm(g.h)) * int(CULL_BLOCK) * 2.0
    assert far.sum() > 1000
    assert (~may[far]).mean() > 0.9


# ---------------------------------------------------------------------------------------------
# 7. cache and layout
# ---------------------------------------------------------------------------------------------


def test_session_cache_dir_is_temporary():
    assert os.environ["ASMWARP_CACHE_DIR"]
    assert cache_dir() == Path(os.environ["ASMWARP_CACHE_DIR"])
    assert Path.home() / ".cache" not in cache_dir().parents


@pytest.fixture
def cache_case(tmp_path, monkeypatch):
    """A mesh read from an input folder, and an empty cache folder of its own."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("ASMWARP_CACHE_DIR", str(cache))
    inputs = tmp_path / "input"
    inputs.mkdir()
    trimesh.creation.box(extents=(1.0, 0.6, 0.4)).export(inputs / "part.stl")
    mesh = trimesh.load(inputs / "part.stl", force="mesh")
    return mesh, inputs, cache


def _same(a, b):
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.origin, b.origin)
    np.testing.assert_array_equal(a.h, b.h)


def test_cache_hit_and_miss(cache_case, device):
    mesh, inputs, cache = cache_case
    v, f = mesh.vertices, mesh.faces
    g1, hit1 = part_sdf(v, f, CFG, device=device)
    g2, hit2 = part_sdf(v, f, CFG, device=device)
    assert (hit1, hit2) == (False, True)
    _same(g1, g2)
    files = sorted(cache.rglob("*.npz"))
    assert [p.name for p in files] == [f"{mesh_key(v, f, CFG)}.npz"]
    assert sorted(p.name for p in inputs.iterdir()) == ["part.stl"]
    # another parameter set: another key, a miss, a second entry
    other = SdfConfig(margin=CFG.margin + 0.05)
    assert mesh_key(v, f, other) != mesh_key(v, f, CFG)
    g3, hit3 = part_sdf(v, f, other, device=device)
    assert not hit3
    assert not np.array_equal(g3.origin, g1.origin)
    assert len(list(cache.rglob("*.npz"))) == 2
    # use_cache=False neither reads nor writes
    g4, hit4 = part_sdf(v, f, CFG, device=device, use_cache=False)
    assert not hit4
    _same(g1, g4)


@pytest.mark.parametrize("damage", ["garbage", "empty", "truncated", "bitflip"])
def test_corrupt_cache_is_rebuilt(cache_case, device, damage):
    mesh, _, cache = cache_case
    v, f = mesh.vertices, mesh.faces
    good, _ = part_sdf(v, f, CFG, device=device)
    path = cache / f"{mesh_key(v, f, CFG)}.npz"
    data = path.read_bytes()
    damaged = {
        "garbage": b"this is not an npz file",
        "empty": b"",
        "truncated": data[: len(data) // 2],
        "bitflip": data[:200] + bytes([data[200] ^ 0xFF]) + data[201:],
    }[damage]
    path.write_bytes(damaged)
    g, hit = part_sdf(v, f, CFG, device=device)
    assert not hit
    _same(g, good)
    g, hit = part_sdf(v, f, CFG, device=device)  # the entry was replaced
    assert hit
    _same(g, good)


def test_cache_keeps_to_its_limit_dropping_the_least_recently_used(cache_case, monkeypatch):
    """Three grids (three margins), each about the same size; a limit of two entries keeps the two
    used last, and a cache hit counts as a use (it touches the entry's mtime)."""
    mesh, _, cache = cache_case
    v, f = mesh.vertices, mesh.faces
    cfgs = [SdfConfig(margin=CFG.margin + 0.01 * k) for k in range(3)]
    path = {k: cache / f"{mesh_key(v, f, c)}.npz" for k, c in enumerate(cfgs)}
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "0")  # no limit while filling
    for k in (0, 1):
        part_sdf(v, f, cfgs[k], device="cpu")
        os.utime(path[k], (1000.0 + k, 1000.0 + k))  # entry 0 is the older
    _, hit = part_sdf(v, f, cfgs[0], device="cpu")
    assert hit and path[0].stat().st_mtime > 1001.0  # the hit made entry 0 the most recent
    sizes = {k: p.stat().st_size for k, p in path.items() if p.exists()}
    limit = sizes[0] + sizes[1] + sizes[1] // 2  # room for two entries, not three
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", str(limit))
    _, hit = part_sdf(v, f, cfgs[2], device="cpu")
    assert not hit
    assert {k for k, p in path.items() if p.exists()} == {0, 2}  # entry 1, used longest ago, went
    assert sum(p.stat().st_size for p in cache.glob("*.npz")) <= limit
    # the entry just written stays even when it alone is over the limit
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "1")
    part_sdf(v, f, cfgs[1], device="cpu")
    assert [p.name for p in cache.glob("*.npz")] == [path[1].name]


def test_cache_limit_must_be_a_byte_count(cache_case, monkeypatch):
    from asmwarp.assembly import InputError

    mesh, _, cache = cache_case
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "4GB")
    with pytest.raises(InputError, match="ASMWARP_CACHE_MAX_BYTES.*whole number of bytes.*'4GB'"):
        part_sdf(mesh.vertices, mesh.faces, CFG, device="cpu")
    assert not cache.exists() or not list(cache.iterdir())  # stopped before building or writing


def test_grid_layout_long_thin_box():
    lo, hi = np.zeros(3), np.array([10.0, 1.0, 0.4])
    cfg = SdfConfig()
    origin, h, dims = grid_layout(lo, hi, cfg)
    np.testing.assert_allclose(h, [0.05, 0.05, 0.02], rtol=1e-12)
    np.testing.assert_allclose(origin, lo - cfg.margin)
    upper = origin + (dims - 1) * h
    assert (upper >= hi + cfg.margin - 1e-9).all()  # covers bounds + margin ...
    assert (upper < hi + cfg.margin + h).all()  # ... by less than one extra cell


# ----------------------------------------------------------------------------------------------
# refinement where the paper's cells cannot hold a part's fine features (asmwarp.sdf.refined_part_sdf)

TOOTH_PITCH = 0.06
"""Pitch of the serrated test faces [unit]: about one of the paper's cells, as a small screw's
thread (01738's is 0.19 a turn)."""
TOOTH_DEPTH = 0.03
"""Tooth height [unit]."""
TOOTH_GAP = 0.01
"""Clearance between the two serrated faces [unit], as 01738's screw in its hole."""


def _serrated(teeth: int, *, comb: bool) -> trimesh.Trimesh:
    """A 2-unit-thick slab (y in [-1, 0]) with ``teeth`` triangular teeth on its top face, or
    (``comb``) the mating block above it (y up to 1), its teeth filling the slab's gaps."""
    import manifold3d as mf

    x = np.arange(2 * teeth + 1) * TOOTH_PITCH / 2
    y = np.where(np.arange(2 * teeth + 1) % 2 == 0, 0.0, TOOTH_DEPTH)
    edge = np.c_[x, y]
    if comb:
        outline = np.vstack([edge, [[x[-1], 1.0], [0.0, 1.0]]])
    else:
        outline = np.vstack([[[0.0, -1.0], [x[-1], -1.0]], edge[::-1]])
    mesh = mf.CrossSection([outline]).extrude(2.0).to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def _true_error(grid, mesh: trimesh.Trimesh, points: np.ndarray, config: SdfConfig) -> float:
    """The refinement's error measure (how much closer than they are the grid reads the points),
    with trimesh's exact distances as the reference."""
    got = sample_sdf(grid.values, grid.origin, grid.h, points, device="cpu")[:, 0]
    near = np.abs(got) < config.error_band
    exact = -trimesh.proximity.signed_distance(mesh, points[near])
    return max(float(np.quantile(exact - got[near], config.error_quantile)), 0.0)


@pytest.fixture(scope="module")
def serrated_pair():
    slab, comb = _serrated(30, comb=False), _serrated(30, comb=True)
    comb.apply_translation([0.0, TOOTH_GAP, 0.0])
    assert slab.is_watertight and comb.is_watertight
    points = trimesh.remesh.subdivide_to_size(comb.vertices, comb.faces, max_edge=0.02)[0]
    return slab, points[points[:, 1] < 0.1][::8]  # the comb's toothed face, 22k points


def test_a_grid_too_coarse_for_fine_teeth_is_refined_until_it_fits(serrated_pair):
    from asmwarp.sdf import refined_part_sdf

    slab, points = serrated_pair
    coarse, _ = part_sdf(slab.vertices, slab.faces, CFG, device="cpu", use_cache=False)
    assert _true_error(coarse, slab, points, CFG) > 2 * CFG.max_error  # the teeth defeat 0.05 cells
    grid, hit, fit = refined_part_sdf(slab.vertices, slab.faces, points, CFG, device="cpu", use_cache=False)
    assert not hit and fit.refine == 2 and fit.samples > 1000  # 0.0083 at 0.025 cells, 0.004 at 0.0125
    np.testing.assert_allclose(grid.h, CFG.max_cell / 4)
    assert _true_error(grid, slab, points, CFG) == pytest.approx(fit.error, abs=1e-4)  # a subset's quantile
    assert fit.error <= CFG.max_error


def test_flat_faces_keep_the_papers_cells():
    """A box beside a box is never refined: trilinear interpolation is exact for a plane, and
    never reads a point closer to a convex edge than it is."""
    from asmwarp.sdf import refined_part_sdf

    box = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
    other = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
    other.apply_translation([2.0 + TOOTH_GAP, 0.3, 0.0])
    points = trimesh.remesh.subdivide_to_size(other.vertices, other.faces, max_edge=0.05)[0]
    grid, _, fit = refined_part_sdf(box.vertices, box.faces, points, CFG, device="cpu", use_cache=False)
    assert fit.refine == 0 and fit.samples > 0 and fit.error < 1e-4
    np.testing.assert_allclose(grid.h, CFG.max_cell)


@pytest.mark.parametrize("limit", [{"max_nodes": 300_000}, {"min_cell": 0.05}, {"max_error": math.inf}])
def test_refinement_stops_at_its_limits(serrated_pair, limit):
    """The slab's grid at 0.025 cells has 360k nodes: each limit keeps the paper's cells."""
    from asmwarp.sdf import refined_part_sdf

    slab, points = serrated_pair
    cfg = SdfConfig(**limit)
    grid, _, fit = refined_part_sdf(slab.vertices, slab.faces, points, cfg, device="cpu", use_cache=False)
    assert fit.refine == 0 and fit.error > 2 * CFG.max_error
    np.testing.assert_allclose(grid.h, CFG.max_cell)


def test_refined_layout_halves_each_axis_down_to_the_least_cell():
    lo, hi = np.zeros(3), np.array([10.0, 1.0, 0.2])  # the paper's cells: 0.05, 0.05, 0.01
    cfg = SdfConfig()
    np.testing.assert_allclose(grid_layout(lo, hi, cfg, 1)[1], [0.025, 0.025, 0.01])  # 0.01 < min_cell stays
    np.testing.assert_allclose(grid_layout(lo, hi, cfg, 2)[1], [0.0125, 0.0125, 0.01])
    np.testing.assert_allclose(grid_layout(lo, hi, cfg, 3)[1], [0.0125, 0.0125, 0.01])  # nothing left to halve
