"""Per-part signed-distance grids with a content-addressed cache (paper, Appendix A).

The cell size is min(max_cell, L_i / cells_per_extent) along each axis i of the part, the grid
covers the part's bounding box plus a margin, and the grid is cached under the user cache
directory keyed by a hash of the mesh and every parameter, never in the input folder. The cache
keeps to a size limit (``CacheConfig``), dropping the least recently used grids first.
"""

from __future__ import annotations

import hashlib
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asmwarp.assembly import InputError
from asmwarp.config import CacheConfig, SdfConfig
from asmwarp.io import TEMP_SUFFIX, atomic_write_bytes
from asmwarp.kernels.sdf import build_sdf, sample_sdf, signed_distances

CACHE_FORMAT = 2
"""Bumped whenever the grid layout or the build changes, to invalidate old cache entries."""
CACHE_ENV = "ASMWARP_CACHE_DIR"
"""Environment variable that overrides the cache folder."""
CACHE_LIMIT_ENV = "ASMWARP_CACHE_MAX_BYTES"
"""Environment variable that overrides ``CacheConfig.max_bytes``."""
CACHE_SUFFIX = ".npz"
"""File suffix of a cache entry (a write in progress is a hidden file ending in ``TEMP_SUFFIX``)."""


@dataclass(frozen=True)
class SdfGrid:
    """A dense grid, x-major, negative inside."""

    values: np.ndarray
    """(nx, ny, nz) float32 signed distance [unit]."""
    origin: np.ndarray
    """(3,) position of node (0, 0, 0) [unit]."""
    h: np.ndarray
    """(3,) cell size per axis [unit]."""

    @property
    def dims(self) -> np.ndarray:
        return np.array(self.values.shape, dtype=np.int32)

    @property
    def upper(self) -> np.ndarray:
        """(3,) position of the last node [unit]."""
        return self.origin + (self.dims - 1) * self.h


def cache_dir() -> Path:
    """The SDF cache folder: $ASMWARP_CACHE_DIR, else $XDG_CACHE_HOME/asmwarp, else ~/.cache/asmwarp."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "asmwarp" / "sdf"


def cache_limit(config: CacheConfig = CacheConfig()) -> int:
    """The cache's size limit [bytes]: $ASMWARP_CACHE_MAX_BYTES, else ``config.max_bytes``;
    0 means none. Raises InputError for a value that is not a whole number of bytes."""
    env = os.environ.get(CACHE_LIMIT_ENV)
    if env is None:
        return int(config.max_bytes)
    if not env.strip().isdigit():
        raise InputError(f"${CACHE_LIMIT_ENV}", f"must be a whole number of bytes (0: no limit), not {env!r}")
    return int(env)


def cache_entries(folder: Path | None = None) -> list[tuple[Path, int, float]]:
    """(path, size [bytes], last use [s since the epoch]) of every grid in the cache folder,
    most recently used first. A read touches its entry, so last use is the file's mtime."""
    folder = cache_dir() if folder is None else Path(folder)
    entries = []
    try:
        with os.scandir(folder) as it:
            for e in it:
                if e.name.endswith(CACHE_SUFFIX) and e.is_file():
                    try:
                        st = e.stat()
                    except FileNotFoundError:  # removed by another process meanwhile
                        continue
                    entries.append((Path(e.path), st.st_size, st.st_mtime))
    except FileNotFoundError:
        return []
    entries.sort(key=lambda t: (t[2], t[0].name), reverse=True)
    return entries


def abandoned_writes(folder: Path | None = None, config: CacheConfig = CacheConfig()) -> list[tuple[Path, int]]:
    """(path, size [bytes]) of every temporary file of a cache write (``atomic_write_bytes``)
    untouched for ``config.abandoned_write_s``: what a process killed midway left behind. A
    write in progress is younger, so it is never listed."""
    folder = cache_dir() if folder is None else Path(folder)
    oldest = time.time() - config.abandoned_write_s
    found = []
    for path in folder.glob(f".*{CACHE_SUFFIX}.*{TEMP_SUFFIX}"):
        try:
            st = path.stat()
        except FileNotFoundError:  # renamed into place or removed meanwhile
            continue
        if st.st_mtime < oldest:
            found.append((path, st.st_size))
    return found


def prune_cache(max_bytes: int, folder: Path | None = None, keep: Path | None = None) -> tuple[int, int]:
    """Remove the least recently used grids until the rest take at most ``max_bytes``
    (0: no limit), and every abandoned write; ``keep`` (the entry just written) always stays.
    Returns (files, bytes) removed. Safe beside other processes: an entry already gone is
    skipped, and one being read stays readable to that reader."""
    drop = abandoned_writes(folder)
    if max_bytes > 0:
        total = 0
        for path, size, _ in cache_entries(folder):
            if total + size <= max_bytes or path == keep:
                total += size
            else:
                drop.append((path, size))
    return _remove(drop)


def clear_cache(folder: Path | None = None) -> tuple[int, int]:
    """Remove every grid of the cache folder and every abandoned write (not a write in
    progress). Returns (files, bytes)."""
    return _remove([(path, size) for path, size, _ in cache_entries(folder)] + abandoned_writes(folder))


def _remove(entries: list[tuple[Path, int]]) -> tuple[int, int]:
    removed = freed = 0
    for path, size in entries:
        try:
            path.unlink()
        except FileNotFoundError:  # another process removed it first
            continue
        removed += 1
        freed += size
    return removed, freed


def grid_layout(lo: np.ndarray, hi: np.ndarray, config: SdfConfig,
                refine: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin, cell size and node counts for a part with bounds lo..hi [unit], with the paper's
    cells halved ``refine`` times, each axis down to ``config.min_cell`` (``refined_part_sdf``)."""
    extent = np.maximum(hi - lo, np.finfo(np.float32).eps)
    h = np.minimum(config.max_cell, extent / config.cells_per_extent)
    if refine:  # halved, but no axis below min_cell unless the paper's cell already is
        h = np.maximum(h / 2.0**refine, np.minimum(h, config.min_cell))
    origin = lo - config.margin
    dims = np.ceil((hi + config.margin - origin) / h - 1e-9).astype(np.int32) + 1
    return origin.astype(np.float64), h.astype(np.float64), dims


def mesh_key(vertices: np.ndarray, faces: np.ndarray, config: SdfConfig, refine: int = 0) -> str:
    """Content hash of a mesh, the SDF parameters and the refinement level."""
    digest = hashlib.sha256()
    digest.update(f"asmwarp-sdf/{CACHE_FORMAT}/{config!r}/{refine}".encode())
    digest.update(np.ascontiguousarray(vertices, np.float64).tobytes())
    digest.update(np.ascontiguousarray(faces, np.int64).tobytes())
    return digest.hexdigest()


def part_sdf(vertices: np.ndarray, faces: np.ndarray, config: SdfConfig, *, device: str,
             use_cache: bool = True, threads: int = 0, refine: int = 0) -> tuple[SdfGrid, bool]:
    """The SDF grid of one mesh, from the cache when present.

    Args:
        vertices: (V, 3) [unit]. faces: (F, 3) int.
        config: grid parameters. device: Warp device for the build.
        use_cache: read and write the cache.
        threads: host threads of a CPU build (0: every core this process may use).
        refine: how many times the paper's cells are halved (``grid_layout``).
    Returns:
        (grid, cache_hit).
    """

    vertices = np.asarray(vertices, np.float64)
    key = mesh_key(vertices, faces, config, refine)
    path = cache_dir() / f"{key}{CACHE_SUFFIX}"
    limit = cache_limit() if use_cache else 0  # a bad limit stops the run before any build
    if use_cache and path.exists():
        try:
            with np.load(path) as z:
                grid = SdfGrid(values=z["values"], origin=z["origin"], h=z["h"])
            if grid.values.ndim == 3 and grid.origin.shape == (3,) and grid.h.shape == (3,):
                try:
                    os.utime(path)  # last use, for the size limit's eviction order
                except OSError:
                    pass  # a read-only cache still serves
                return grid, True
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # a damaged entry is rebuilt and replaced below
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    origin, h, dims = grid_layout(lo, hi, config, refine)
    values = build_sdf(vertices, faces, origin, h, dims, coarse_factor=config.coarse_factor,
                       band_cells=config.band_cells, device=device, threads=threads)
    grid = SdfGrid(values=values.astype(np.float32), origin=origin, h=h)
    if use_cache:
        import io

        buf = io.BytesIO()
        np.savez(buf, values=grid.values, origin=grid.origin, h=grid.h)
        atomic_write_bytes(path, buf.getvalue())
        prune_cache(limit, path.parent, keep=path)
    return grid, False


@dataclass(frozen=True)
class GridFit:
    """How well a part's grid reproduces exact distances where other parts' contacts read it."""

    refine: int
    """Times the paper's cells were halved [-]."""
    error: float
    """How much closer than they are the grid reads the sampled contact points (``grid_error``)
    [unit]; 0 where no other part's contact point comes near."""
    samples: int
    """Contact points the error was measured at."""


def grid_error(grid: SdfGrid, vertices: np.ndarray, faces: np.ndarray, queries: np.ndarray,
               config: SdfConfig, *, device: str) -> tuple[float, int]:
    """How much closer to its part (or deeper in it) ``grid`` reads the ``queries`` (N, 3) [unit]
    within ``config.error_band`` of it than they are: the ``config.error_quantile`` of exact -
    trilinear signed distance, at least 0, over at most ``config.error_samples`` of them (an even
    stride, so a build is deterministic). That error invents contact the geometry does not have,
    in a concave thread root for example, and holds a part the geometry lets move; the opposite
    one, a convex corner rounded off (the trilinear value never underestimates a convex
    distance), is ``SimConfig.contact_skin``'s. Returns (error [unit], points measured)."""

    q = np.asarray(queries, np.float64)
    q = q[np.all((q > grid.origin) & (q < grid.upper), axis=1)]
    approx = sample_sdf(grid.values, grid.origin, grid.h, q, device=device)[:, 0] if len(q) else np.zeros(0)
    near = np.abs(approx) < config.error_band
    if not near.any():
        return 0.0, 0
    stride = -(-int(near.sum()) // config.error_samples)
    q, approx = q[near][::stride], approx[near][::stride]
    exact = signed_distances(vertices, faces, q, device=device)
    return max(float(np.quantile(exact - approx, config.error_quantile)), 0.0), len(q)


def refined_part_sdf(vertices: np.ndarray, faces: np.ndarray, queries: np.ndarray, config: SdfConfig, *,
                     device: str, use_cache: bool = True,
                     threads: int = 0) -> tuple[SdfGrid, bool, GridFit]:
    """The part's grid at the paper's cells, halved while its error at the other parts' contact
    points ``queries`` (``grid_error``) exceeds ``config.max_error``, while halving still
    shrinks a cell (``config.min_cell``) and the grid stays within ``config.max_nodes``. A
    deviation from the paper, whose cells are min(0.05, L / 20) for every part: a screw's thread
    is a few such cells deep, and there the trilinear grid misplaces the flanks by more than the
    contact's allowance, which locks a screw the exact geometry lets turn (README, "Grids
    refined where they read contacts too close"). Returns (grid, cache hit, fit)."""
    vertices = np.asarray(vertices, np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    refine = 0
    grid, hit = part_sdf(vertices, faces, config, device=device, use_cache=use_cache, threads=threads)
    error, samples = grid_error(grid, vertices, faces, queries, config, device=device)
    while error > config.max_error:
        _, h, dims = grid_layout(lo, hi, config, refine + 1)
        if np.array_equal(h, grid.h) or int(np.prod(dims.astype(np.int64))) > config.max_nodes:
            break
        refine += 1
        grid, hit = part_sdf(vertices, faces, config, device=device, use_cache=use_cache, threads=threads,
                             refine=refine)
        error, samples = grid_error(grid, vertices, faces, queries, config, device=device)
    return grid, hit, GridFit(refine, error, samples)
