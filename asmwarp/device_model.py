"""The device ``Model`` of a scene's bodies (``device_model``), the point clusters it is built
on, and several scenes' models as one (``merge_models``), so that worlds of different assemblies
advance in one launch.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import warp as wp

from asmwarp.config import SimConfig
from asmwarp.kernels.contact import rest_depths
from asmwarp.kernels.sdf import cull_grid
from asmwarp.kernels.types import GRID_DTYPES, Model

POSE_ROUND_OFF = 1.0e-5
"""Added to every point's limit [unit] (``Model.contact_allowance``, the pose test's allowance):
a contact point re-posed in float32 (rotated about the centre of mass and moved back) lands
about 1e-6 from where the assembled state measured it, and must not find itself deeper than its
depth at rest."""


def device_model(bodies: list, sim: SimConfig, device: str) -> Model:
    """The device ``Model`` of the bodies: every grid in one array (as ``sim.grid_precision``
    stores it) with its cull grid, the contact points and their clusters, and room for the depths
    at rest. On the CPU a float32 model aliases the host grids, which become read-only views."""

    n = len(bodies)
    starts = np.zeros(n + 1, np.int32)
    starts[1:] = np.cumsum([len(b.points) for b in bodies])
    offsets = np.zeros(n, np.int32)
    sizes = [b.sdf.values.size for b in bodies]
    offsets[1:] = np.cumsum(sizes)[:-1]
    clusters = [cluster_bounds(b.points, sim.cluster_points) for b in bodies]
    cluster_starts = np.zeros(n + 1, np.int32)
    cluster_starts[1:] = np.cumsum([len(r) for _, r in clusters])
    cluster_points = np.concatenate([np.arange(starts[i], starts[i + 1], sim.cluster_points) for i in range(n)] + [starts[-1:]])
    grid = GRID_DTYPES[sim.grid_precision]
    nodes = np.concatenate([b.sdf.values.ravel() for b in bodies]).astype(wp.dtype_to_numpy(grid), copy=False)
    stored = [nodes[o:o + size].reshape(b.sdf.values.shape) for b, o, size in zip(bodies, offsets, sizes, strict=True)]
    # the cull grids bound the values as stored, so that a cull still never hides a contact
    culls = [cull_grid(g.astype(np.float32, copy=False)) for g in stored]
    on_cpu = wp.get_device(device).is_cpu
    if on_cpu and nodes.dtype == np.float32:
        # the CPU model aliases `nodes` (copy=False below), so each host grid becomes a read-only
        # view of it rather than a second copy of every grid
        for b, view in zip(bodies, stored, strict=True):
            view.flags.writeable = False
            b.sdf = replace(b.sdf, values=view)
    cull_offsets = np.zeros(n, np.int32)
    cull_offsets[1:] = np.cumsum([c.size for c in culls])[:-1]
    vec3 = lambda a: wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device=device)  # noqa: E731
    model = Model(
        nparts=n,
        sdf_data=wp.array(nodes, dtype=grid, device=device, copy=not on_cpu),
        sdf_offset=wp.array(offsets, dtype=int, device=device),
        sdf_dims=wp.array(np.array([b.sdf.dims for b in bodies], np.int32), dtype=wp.vec3i, device=device),
        sdf_origin=vec3([b.sdf.origin for b in bodies]),
        sdf_inv_h=vec3([1.0 / b.sdf.h for b in bodies]),
        sdf_cull=wp.array(np.concatenate([c.ravel() for c in culls]), dtype=float, device=device),
        sdf_cull_offset=wp.array(cull_offsets, dtype=int, device=device),
        box_lo=vec3([b.sdf.origin for b in bodies]),
        box_hi=vec3([b.sdf.upper for b in bodies]),
        point_pos=vec3(np.concatenate([b.points for b in bodies])),
        point_start=wp.array(starts, dtype=int, device=device),
        cluster_center=vec3(np.concatenate([c for c, _ in clusters])),
        cluster_radius=wp.array(np.concatenate([r for _, r in clusters]).astype(np.float32), dtype=float, device=device),
        cluster_start=wp.array(cluster_starts, dtype=int, device=device),
        cluster_point=wp.array(cluster_points.astype(np.int32), dtype=int, device=device),
        cluster_width=sim.cluster_points,
        point_rest_part=wp.zeros(int(starts[-1]), dtype=int, device=device),
        point_rest_depth=wp.zeros(int(starts[-1]), dtype=float, device=device),
        pair_rest=wp.zeros((n, n), dtype=float, device=device),
        pair_slack=wp.zeros((n, n), dtype=float, device=device),
        contact_skin=sim.contact_skin,
        contact_allowance=sim.dead_zone_fraction * sim.collision_margin + POSE_ROUND_OFF,
    )
    return model


def measure_rest(model: Model, point_part: np.ndarray, sim: SimConfig, *, widen: bool = True) -> np.ndarray:
    """Measure the assembled pose into ``model``: each point's depth at rest and each pair's
    (``rest_depths``), then, with ``widen``, each pair's slack (``overlap_slack``; without, none:
    a stand settles in place, and the widening is for parts that slide along an overlap).
    ``point_part``: (npoints,) the part owning each point. Returns the (nparts, nparts) overlap at
    rest [unit], symmetric: the deepest penetration of either part's points into the other's SDF
    surface."""
    n = model.nparts
    pen = wp.zeros((n, n), dtype=float, device=model.point_pos.device)
    rest_depths(model, wp.array(np.asarray(point_part, np.int32), dtype=int, device=pen.device), pen)
    one_sided = pen.numpy().astype(np.float64)
    overlap = np.maximum(one_sided, one_sided.T)
    if widen:
        model.pair_slack.assign(overlap_slack(overlap, sim).astype(np.float32))
    return overlap


def overlap_slack(overlap: np.ndarray, sim: SimConfig) -> np.ndarray:
    """(n, n) extra dead zone of each pair [unit] (``Model.pair_slack``) from its overlap at rest
    (n, n) [unit]. A pair that overlaps by more than the dead zone d (``sim.dead_zone_fraction``
    of the margin) is a CAD overlap, not a touch the grid reads as one: its dead zone becomes
    the overlap plus the contact skin (a point that was outside the overlap has that depth below
    the skin once it slides in as deep as the overlap), at most ``sim.overlap_dead_zone_fraction``
    of the margin; the slack is what that adds to d. Threads drawn into each other otherwise jam
    a screw at once: every point that turns into the overlapping flank is pushed back, though no
    point need go deeper than its own depth at rest plus the margin, the strict check's bound
    (README, "Overlap at rest")."""
    base = sim.dead_zone_fraction * sim.collision_margin
    cap = max(sim.overlap_dead_zone_fraction * sim.collision_margin, base)
    return np.where(overlap > base, np.clip(overlap + sim.contact_skin, base, cap) - base, 0.0)


def cluster_order(points: np.ndarray, size: int) -> np.ndarray:
    """Order of ``points`` (n, 3) that makes each run of ``size`` consecutive points (the last
    run may be shorter) a spatially compact cluster: split at the median of the longest extent,
    rounded to a multiple of ``size``, until a piece holds at most ``size`` points. Returns the
    permutation (n,)."""
    if size < 1:
        raise ValueError(f"cluster size must be at least 1, got {size}")
    order = np.arange(len(points))
    done = []
    todo = [order]
    while todo:
        idx = todo.pop()
        if len(idx) <= size:
            done.append(idx)
            continue
        p = points[idx]
        axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        idx = idx[np.argsort(p[:, axis], kind="stable")]
        cut = size * int(np.ceil(len(idx) / (2 * size)))
        todo += [idx[cut:], idx[:cut]]  # the lower half is popped first: it comes first
    return np.concatenate(done) if done else order


def cluster_bounds(points: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding ball of each run of ``size`` consecutive ``points`` (n, 3): centres (k, 3) at
    the runs' box centres and radii (k,) [unit], k = ceil(n / size)."""
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    starts = np.arange(0, len(points), size)
    centers = 0.5 * (np.minimum.reduceat(points, starts) + np.maximum.reduceat(points, starts))
    dist = np.linalg.norm(points - np.repeat(centers, size, axis=0)[:len(points)], axis=1)
    return centers, np.maximum.reduceat(dist, starts)


def _shifted_starts(arrays: list[np.ndarray], shifts: list[int]) -> np.ndarray:
    """One (total + 1,) start array from several (n_i + 1,) ones: array i shifted by
    ``shifts[i]``, the last entry of all but the final one dropped."""
    last = arrays[-1][-1:] + shifts[len(arrays) - 1]
    return np.concatenate([a[:-1] + o for a, o in zip(arrays, shifts)] + [last]).astype(np.int32)


def _appended(arrays: list, dtype) -> wp.array:
    """1-D device arrays one after another in a new array on the first one's device."""
    out = wp.empty(sum(a.shape[0] for a in arrays), dtype=dtype, device=arrays[0].device)
    at = 0
    for a in arrays:
        if a.shape[0]:
            wp.copy(out, a, dest_offset=at, count=a.shape[0])
        at += a.shape[0]
    return out


def merge_models(models: list[Model]) -> Model:
    """The models of several scenes as one: model i's part p is the merged model's part
    ``offsets[i] + p``, offsets the running sums of ``nparts``; its grids, points and clusters
    are appended, their indices shifted alike. The depths at rest are each model's own (a pair
    of parts of different models has none), and the models must agree on the cluster width, the
    contact skin and the allowance (they come from one ``SimConfig``). Returns a new model on the
    first model's device."""
    first = models[0]
    for m in models[1:]:
        same = (m.cluster_width, m.contact_skin, m.contact_allowance, m.sdf_data.dtype, m.sdf_data.device)
        if same != (first.cluster_width, first.contact_skin, first.contact_allowance, first.sdf_data.dtype,
                    first.sdf_data.device):
            raise ValueError("models merged into one launch must share their SimConfig and device")
    # the index arrays are shifted on the host; every other array is appended on the device, so
    # that merging the grids of a whole batch of scenes never copies them through the host
    get = {name: [getattr(m, name).numpy() for m in models] for name in (
        "sdf_offset", "sdf_cull_offset", "point_start", "cluster_start", "cluster_point", "point_rest_part",
        "pair_rest", "pair_slack")}
    size = lambda name: np.cumsum([0] + [getattr(m, name).shape[0] for m in models])  # noqa: E731
    parts, nodes, blocks = np.cumsum([0] + [m.nparts for m in models]), size("sdf_data"), size("sdf_cull")
    points, clusters = size("point_pos"), size("cluster_center")
    total = int(parts[-1])
    pair_rest, pair_slack = np.zeros((total, total), np.float32), np.zeros((total, total), np.float32)
    for k, (rest, slack) in enumerate(zip(get["pair_rest"], get["pair_slack"], strict=True)):
        pair_rest[parts[k]:parts[k + 1], parts[k]:parts[k + 1]] = rest
        pair_slack[parts[k]:parts[k + 1], parts[k]:parts[k + 1]] = slack
    rest_part = np.concatenate([np.where(a >= 0, a + parts[k], a) for k, a in enumerate(get["point_rest_part"])])
    device = first.sdf_data.device
    cat = lambda name, dtype: _appended([getattr(m, name) for m in models], dtype)  # noqa: E731
    shift = lambda name, by: wp.array(np.concatenate([a + by[k] for k, a in enumerate(get[name])]).astype(np.int32),  # noqa: E731
                                      dtype=int, device=device)
    return Model(
        nparts=total,
        sdf_data=cat("sdf_data", first.sdf_data.dtype), sdf_offset=shift("sdf_offset", nodes),
        sdf_dims=cat("sdf_dims", wp.vec3i), sdf_origin=cat("sdf_origin", wp.vec3), sdf_inv_h=cat("sdf_inv_h", wp.vec3),
        sdf_cull=cat("sdf_cull", float), sdf_cull_offset=shift("sdf_cull_offset", blocks),
        box_lo=cat("box_lo", wp.vec3), box_hi=cat("box_hi", wp.vec3), point_pos=cat("point_pos", wp.vec3),
        point_start=wp.array(_shifted_starts(get["point_start"], list(points)), dtype=int, device=device),
        cluster_center=cat("cluster_center", wp.vec3), cluster_radius=cat("cluster_radius", float),
        cluster_start=wp.array(_shifted_starts(get["cluster_start"], list(clusters)), dtype=int, device=device),
        cluster_point=wp.array(_shifted_starts(get["cluster_point"], list(points)), dtype=int, device=device),
        cluster_width=first.cluster_width,
        point_rest_part=wp.array(rest_part.astype(np.int32), dtype=int, device=device),
        point_rest_depth=cat("point_rest_depth", float),
        pair_rest=wp.array(pair_rest, dtype=float, device=device),
        pair_slack=wp.array(pair_slack, dtype=float, device=device),
        contact_skin=first.contact_skin, contact_allowance=first.contact_allowance,
    )
