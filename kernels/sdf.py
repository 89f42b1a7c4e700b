"""Signed-distance grids: construction from a triangle mesh, and trilinear sampling.

A grid is dense, x-major (node (i, j, k) at ``offset + (i * ny + j) * nz + k``), negative inside.
Signs come from the mesh's generalised winding number, which has no sign errors on a nut's
symmetry axis where the normal and ray-vote methods fail (warp-notes) and tolerates small holes;
it is evaluated on the coarse grid and next to the surface only (see ``build_sdf``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from .threads import host_cores, run_slabs

wp.set_module_options({"enable_backward": False})

WINDING_ACCURACY = wp.constant(2.0)
"""Dipole accuracy (beta) of the fast winding number away from the surface (Warp's default)."""
SHELL_WINDING_ACCURACY = wp.constant(1.0)
"""Beta next to the surface, where the nearby triangles dominate and are summed exactly either
way: faster, with the same signs as beta = 2 on the tests' shapes and real CAD parts."""
WINDING_THRESHOLD = wp.constant(0.5)
"""Winding number above which a point is inside (Warp's default)."""
INDEX_EPS = wp.constant(1.0e-4)
"""Points on a grid's upper face would round past the last cell; clamp by this [cells]."""
CULL_BLOCK = wp.constant(4)
"""Fine cells per axis in one block of a cull grid (``cull_grid``): the cull grid is then 1/64
of the SDF grid's size, and one read rules out a point more than a block outside the surface."""


@wp.func
def grid_coords(dims: wp.vec3i, origin: wp.vec3, inv_h: wp.vec3, p: wp.vec3):
    """``p`` in cell units [cells], and the same clamped into the grid's last cell."""
    u = wp.cw_mul(p - origin, inv_h)
    hi = wp.vec3(float(dims[0] - 1), float(dims[1] - 1), float(dims[2] - 1)) - wp.vec3(INDEX_EPS)
    uc = wp.vec3(wp.clamp(u[0], 0.0, hi[0]), wp.clamp(u[1], 0.0, hi[1]), wp.clamp(u[2], 0.0, hi[2]))
    return u, uc


@wp.func
def sdf_may_reach(
    cull: wp.array(dtype=float),
    offset: int,
    dims: wp.vec3i,
    origin: wp.vec3,
    inv_h: wp.vec3,
    p: wp.vec3,
    level: float,
):
    """False where ``sdf_sample`` at ``p`` cannot be below ``level`` [unit], from one read of the
    cull grid (``cull_grid``; ``offset`` is the part's first block in ``cull``): a trilinear
    value is a convex combination of its cell's corners, which rounds to no less than their
    least (rounding is monotone), and the outside term only adds."""
    u, uc = grid_coords(dims, origin, inv_h, p)
    bi = int(wp.floor(uc[0])) // CULL_BLOCK
    bj = int(wp.floor(uc[1])) // CULL_BLOCK
    bk = int(wp.floor(uc[2])) // CULL_BLOCK
    nby = (dims[1] - 2) // CULL_BLOCK + 1
    nbz = (dims[2] - 2) // CULL_BLOCK + 1
    return cull[offset + (bi * nby + bj) * nbz + bk] < level


@wp.func
def sdf_sample(
    data: wp.array(dtype=Any),
    offset: int,
    dims: wp.vec3i,
    origin: wp.vec3,
    inv_h: wp.vec3,
    p: wp.vec3,
):
    """Trilinear value and gradient at ``p``: vec4(d, dd/dx, dd/dy, dd/dz) [unit, -].

    Outside the grid the value is the clamped sample plus the distance to the grid box, a
    conservative (never too deep) estimate; the gradient is the clamped one. ``data`` holds
    float32 or float16 nodes (``GRID_DTYPES``); the arithmetic is float32 either way.
    """
    u, uc = grid_coords(dims, origin, inv_h, p)
    i = int(wp.floor(uc[0]))
    j = int(wp.floor(uc[1]))
    k = int(wp.floor(uc[2]))
    fx = uc[0] - float(i)
    fy = uc[1] - float(j)
    fz = uc[2] - float(k)
    sy = dims[2]
    sx = dims[1] * dims[2]
    base = offset + i * sx + j * sy + k
    c000 = float(data[base])
    c001 = float(data[base + 1])
    c010 = float(data[base + sy])
    c011 = float(data[base + sy + 1])
    c100 = float(data[base + sx])
    c101 = float(data[base + sx + 1])
    c110 = float(data[base + sx + sy])
    c111 = float(data[base + sx + sy + 1])
    # interpolate along z, then y, then x; keep the partials for the analytic gradient
    c00 = c000 + (c001 - c000) * fz
    c01 = c010 + (c011 - c010) * fz
    c10 = c100 + (c101 - c100) * fz
    c11 = c110 + (c111 - c110) * fz
    c0 = c00 + (c01 - c00) * fy
    c1 = c10 + (c11 - c10) * fy
    d = c0 + (c1 - c0) * fx
    gx = c1 - c0
    gy = (c01 - c00) + ((c11 - c10) - (c01 - c00)) * fx
    dz00 = c001 - c000
    dz01 = c011 - c010
    dz10 = c101 - c100
    dz11 = c111 - c110
    dz0 = dz00 + (dz01 - dz00) * fy
    dz1 = dz10 + (dz11 - dz10) * fy
    gz = dz0 + (dz1 - dz0) * fx
    outside = wp.length(wp.cw_div(u - uc, inv_h))
    return wp.vec4(d + outside, gx * inv_h[0], gy * inv_h[1], gz * inv_h[2])


@wp.func
def exact_sdf(mesh: wp.uint64, p: wp.vec3, max_dist: float):
    """Exact signed distance of ``p`` to the mesh [unit], negative inside by the winding number;
    ``max_dist`` where no face lies within it."""
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, WINDING_ACCURACY, WINDING_THRESHOLD)
    if q.result:
        return q.sign * wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    return max_dist


@wp.kernel
def sdf_dense_kernel(
    # Model:
    mesh: wp.uint64,
    origin: wp.vec3,
    h: wp.vec3,
    dims: wp.vec3i,
    max_dist: float,
    first: int,
    # Data out:
    sdf_out: wp.array(dtype=float),
):
    """Exact signed distance at nodes first .. first + dim - 1. Launch with dim = nodes."""
    tid = wp.tid() + first
    k = tid % dims[2]
    j = (tid // dims[2]) % dims[1]
    i = tid // (dims[1] * dims[2])
    sdf_out[tid] = exact_sdf(mesh, origin + wp.cw_mul(wp.vec3(float(i), float(j), float(k)), h), max_dist)


@wp.kernel
def sdf_refine_kernel(
    # Model:
    mesh: wp.uint64,
    coarse: wp.array(dtype=float),
    coarse_dims: wp.vec3i,
    coarse_origin: wp.vec3,
    coarse_inv_h: wp.vec3,
    origin: wp.vec3,
    h: wp.vec3,
    dims: wp.vec3i,
    band: float,
    coarse_diag: float,
    shell: float,
    first: int,
    # Data out:
    sdf_out: wp.array(dtype=float),
    sign_out: wp.array(dtype=wp.int8),
):
    """Fine grid: interpolate the coarse grid, and query exactly within ``band`` of the surface.
    The winding-number sign is paid only within ``shell`` of the surface; other band nodes get
    their distance with sign 0 (unknown), resolved on the host. Launch with dim = fine nodes
    (from node ``first``)."""
    tid = wp.tid() + first
    k = tid % dims[2]
    j = (tid // dims[2]) % dims[1]
    i = tid // (dims[1] * dims[2])
    p = origin + wp.cw_mul(wp.vec3(float(i), float(j), float(k)), h)
    c = sdf_sample(coarse, 0, coarse_dims, coarse_origin, coarse_inv_h, p)[0]
    sign_out[tid] = wp.int8(wp.sign(c))
    sdf_out[tid] = c
    if wp.abs(c) > band:
        return
    q = wp.mesh_query_point_no_sign(mesh, p, wp.abs(c) + coarse_diag)
    if not q.result:
        return
    dist = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    sdf_out[tid] = dist
    sign_out[tid] = wp.int8(0)
    if dist < shell:
        w = wp.mesh_query_point_sign_winding_number(mesh, p, dist + coarse_diag, SHELL_WINDING_ACCURACY,
                                                    WINDING_THRESHOLD)
        sdf_out[tid] = w.sign * dist
        sign_out[tid] = wp.int8(w.sign)


@wp.kernel
def sdf_sample_kernel(
    # Model:
    data: wp.array(dtype=float),
    offset: int,
    dims: wp.vec3i,
    origin: wp.vec3,
    inv_h: wp.vec3,
    # Data in:
    points: wp.array(dtype=wp.vec3),
    # Data out:
    out: wp.array(dtype=wp.vec4),
):
    """Value and gradient at arbitrary points. Launch with dim = points."""
    tid = wp.tid()
    out[tid] = sdf_sample(data, offset, dims, origin, inv_h, points[tid])


@wp.kernel
def sdf_may_penetrate_kernel(
    # Model:
    cull: wp.array(dtype=float),
    offset: int,
    dims: wp.vec3i,
    origin: wp.vec3,
    inv_h: wp.vec3,
    # Data in:
    points: wp.array(dtype=wp.vec3),
    # Data out:
    out: wp.array(dtype=wp.int32),
):
    """``sdf_may_reach`` at level 0 (may a sample be negative) at arbitrary points (1 or 0). Launch with dim = points."""
    tid = wp.tid()
    out[tid] = wp.where(sdf_may_reach(cull, offset, dims, origin, inv_h, points[tid], 0.0), 1, 0)


def launch_split(kernel, n: int, inputs: list, out, device: str, threads: int = 0) -> None:
    """Launch over nodes 0..n-1: on the CPU as one slab per host thread at once (``run_slabs``;
    ``threads`` 0: one per core this process may use), the slab's first node passed as the
    kernel's last input. Every node is computed alone, so the grid does not depend on it."""
    outputs = list(out) if isinstance(out, (list, tuple)) else [out]
    threads = (threads or host_cores()) if wp.get_device(device).is_cpu else 1
    run_slabs(kernel, device, n, threads,
              lambda a, b: wp.launch(kernel, dim=int(b - a), inputs=[*inputs, int(a)], outputs=outputs, device=device))


@wp.kernel
def signed_distance_kernel(
    # Model:
    mesh: wp.uint64,
    max_dist: float,
    # Data in:
    points: wp.array(dtype=wp.vec3),
    # Data out:
    sdf_out: wp.array(dtype=float),
):
    """``exact_sdf`` of each point (as the grid's nodes, ``sdf_dense_kernel``). Launch with dim = points."""
    tid = wp.tid()
    sdf_out[tid] = exact_sdf(mesh, points[tid], max_dist)


def signed_distances(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *, device: str) -> np.ndarray:
    """(N,) exact signed distance [unit] of each point to the mesh, negative inside, by its
    generalised winding number (robust to small holes; ray-parity tests without embree are
    10-100x slower). The reference a grid's interpolation error is measured against."""
    pts = np.asarray(points, np.float32)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.float32)
    mesh = wp.Mesh(
        points=wp.array(np.asarray(vertices, np.float32), dtype=wp.vec3, device=device),
        indices=wp.array(np.asarray(faces, np.int32).ravel(), dtype=wp.int32, device=device),
        support_winding_number=True,
    )
    lo = np.minimum(pts.min(axis=0), np.min(vertices, axis=0))
    hi = np.maximum(pts.max(axis=0), np.max(vertices, axis=0))
    out = wp.empty(len(pts), dtype=float, device=device)
    wp.launch(signed_distance_kernel, dim=len(pts),
              inputs=[mesh.id, float(2.0 * np.linalg.norm(hi - lo)) + 1.0, wp.array(pts, dtype=wp.vec3, device=device)],
              outputs=[out], device=device)
    return out.numpy()


def points_inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *, device: str) -> np.ndarray:
    """(N,) bool: which points lie inside the mesh (``signed_distances`` < 0)."""
    return signed_distances(vertices, faces, points, device=device) < 0.0


def cull_grid(values: np.ndarray) -> np.ndarray:
    """The cull grid of an SDF grid, read by ``sdf_may_reach``.

    Args:
        values: (nx, ny, nz) float SDF grid [unit], nx, ny, nz >= 2.
    Returns:
        (bx, by, bz) float32, bx = ceil((nx - 1) / CULL_BLOCK): the least value over each block of
        CULL_BLOCK^3 cells, the nodes on the block's upper faces included, so that it bounds every
        trilinear sample in the block from below [unit].
    """
    block = int(CULL_BLOCK)
    out = np.asarray(values, np.float32)
    for axis in range(3):
        n = out.shape[axis]
        nblock = (n - 2) // block + 1
        pad = [(0, 0)] * 3
        pad[axis] = (0, nblock * block + 1 - n)  # nodes past the grid, never read by a sample
        a = np.moveaxis(np.pad(out, pad, constant_values=np.inf), axis, 0)
        inner = a[: nblock * block].reshape(nblock, block, *a.shape[1:]).min(axis=1)
        upper = a[block::block]  # node (b + 1) * block closes block b
        out = np.moveaxis(np.minimum(inner, upper), 0, axis)
    return np.ascontiguousarray(out)


def _grid_dims(lo: np.ndarray, hi: np.ndarray, h: np.ndarray) -> np.ndarray:
    return (np.ceil((hi - lo) / h - 1e-9).astype(np.int64) + 1).astype(np.int32)


def build_sdf(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    h: np.ndarray,
    dims: np.ndarray,
    *,
    coarse_factor: int,
    band_cells: float,
    device: str,
    threads: int = 0,
) -> np.ndarray:
    """Dense signed-distance grid of a triangle mesh, negative inside.

    A coarse grid (cells ``coarse_factor`` times larger) is computed exactly, with the winding-
    number sign. Each fine node takes the interpolated coarse value, or, where that lies within
    ``band_cells`` coarse diagonals of the surface, its exact unsigned distance. Its sign is the
    winding number's within one fine cell diagonal of the surface. Farther band nodes take the
    sign of their neighbours: a node farther than a cell from the surface has the sign of each
    grid neighbour (the edge between them cannot cross the surface), so every connected region
    of such nodes is signed from a neighbour whose sign is known. Pseudo-normal signs are not
    used: Warp's are wrong next to some CAD faces (points 0.25 unit outside read as inside).

    Args:
        vertices: (V, 3) float [unit]. faces: (F, 3) int.
        origin: (3,) position of node (0, 0, 0) [unit]. h: (3,) cell size per axis [unit].
        dims: (3,) node counts.
        threads: host threads of a CPU build (0: every core this process may use).
    Returns:
        (dims[0], dims[1], dims[2]) float32 array [unit].
    """
    mesh = wp.Mesh(
        points=wp.array(np.asarray(vertices, np.float32), dtype=wp.vec3, device=device),
        indices=wp.array(np.asarray(faces, np.int32).ravel(), dtype=wp.int32, device=device),
        support_winding_number=True,
    )
    origin = np.asarray(origin, np.float64)
    h = np.asarray(h, np.float64)
    dims = np.asarray(dims, np.int32)
    hc = h * coarse_factor
    hi = origin + (dims - 1) * h
    cdims = _grid_dims(origin, hi, hc)
    coarse_diag = float(np.linalg.norm(hc))
    max_dist = float(np.linalg.norm(hi - origin)) + coarse_diag
    coarse = wp.empty(int(np.prod(cdims)), dtype=float, device=device)
    launch_split(sdf_dense_kernel, coarse.shape[0], [mesh.id, wp.vec3(*origin), wp.vec3(*hc), wp.vec3i(*cdims),
                                                      max_dist], coarse, device, threads)
    n = int(np.prod(dims))
    fine = wp.empty(n, dtype=float, device=device)
    sign = wp.empty(n, dtype=wp.int8, device=device)
    launch_split(sdf_refine_kernel, n, [
        mesh.id, coarse, wp.vec3i(*cdims), wp.vec3(*origin), wp.vec3(*(1.0 / hc)),
        wp.vec3(*origin), wp.vec3(*h), wp.vec3i(*dims), band_cells * coarse_diag, coarse_diag,
        float(np.linalg.norm(h)),
    ], (fine, sign), device, threads)
    shape = tuple(int(d) for d in dims)
    return _resolve_signs(fine.numpy().reshape(shape), sign.numpy().reshape(shape))


def _resolve_signs(values: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Give every node of unknown sign (0) the sign of a 6-neighbour of its connected region."""
    from scipy import ndimage

    unknown = sign == 0
    if not unknown.any():
        return values
    labels, count = ndimage.label(unknown)
    region_sign = np.zeros(count + 1, np.int8)
    for axis in range(3):
        for shift in (1, -1):
            neighbour = np.roll(sign, shift, axis=axis)
            valid = np.ones_like(unknown)
            edge = [slice(None)] * 3
            edge[axis] = 0 if shift == 1 else -1
            valid[tuple(edge)] = False  # np.roll wraps around: drop the wrapped layer
            hit = unknown & valid & (neighbour != 0)
            region_sign[labels[hit]] = neighbour[hit]
    out = values.copy()
    out[unknown] *= np.where(region_sign[labels[unknown]] < 0, -1.0, 1.0)
    return out


def build_sdf_exact(vertices, faces, origin, h, dims, *, device: str, threads: int = 0) -> np.ndarray:
    """Every node queried exactly (the reference the banded build is tested against); ``threads``
    as in ``build_sdf``."""
    mesh = wp.Mesh(
        points=wp.array(np.asarray(vertices, np.float32), dtype=wp.vec3, device=device),
        indices=wp.array(np.asarray(faces, np.int32).ravel(), dtype=wp.int32, device=device),
        support_winding_number=True,
    )
    dims = np.asarray(dims, np.int32)
    out = wp.empty(int(np.prod(dims)), dtype=float, device=device)
    extent = float(np.linalg.norm((dims - 1) * np.asarray(h)))
    launch_split(sdf_dense_kernel, out.shape[0], [mesh.id, wp.vec3(*origin), wp.vec3(*h), wp.vec3i(*dims),
                                                   2.0 * extent], out, device, threads)
    return out.numpy().reshape(tuple(int(d) for d in dims))


def _launch_at_points(kernel, data: np.ndarray, dims, origin, h, points: np.ndarray, dtype, device: str) -> np.ndarray:
    """One thread per point of a kernel taking (data, offset 0, dims, origin, inv_h, points) -> out."""
    pts = wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device=device)
    out = wp.empty(pts.shape[0], dtype=dtype, device=device)
    wp.launch(
        kernel,
        dim=pts.shape[0],
        inputs=[
            wp.array(np.ascontiguousarray(data, np.float32).ravel(), dtype=float, device=device), 0,
            wp.vec3i(*dims), wp.vec3(*np.asarray(origin, np.float32)), wp.vec3(*(1.0 / np.asarray(h, np.float64))),
            pts,
        ],
        outputs=[out],
        device=device,
    )
    return out.numpy()


def sample_sdf(grid: np.ndarray, origin, h, points: np.ndarray, *, device: str) -> np.ndarray:
    """Sample one grid at points: (N, 4) of (value, gradient) [unit, -]."""
    return _launch_at_points(sdf_sample_kernel, grid, grid.shape, origin, h, points, wp.vec4, device)


def may_penetrate(grid: np.ndarray, origin, h, points: np.ndarray, *, device: str) -> np.ndarray:
    """The contact kernels' cull at points: (N,) bool, False where a sample of ``grid`` cannot be
    negative (``sdf_may_reach`` at 0 on ``cull_grid(grid)``)."""
    return _launch_at_points(sdf_may_penetrate_kernel, cull_grid(grid), grid.shape, origin, h, points, wp.int32,
                             device).astype(bool)
