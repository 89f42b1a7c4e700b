"""Host threads for CPU launches.

A Warp CPU launch runs on one thread and releases the GIL, so a launch's range split into
contiguous slabs, each launched on its own, runs on several cores at once from a thread pool.
The kernel must not use tile operations: Warp reaches a CPU tile's storage through one static
pointer, which concurrent tiled launches overwrite (a segfault).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

_POOL: list = [None, 0]
"""[ThreadPoolExecutor or None, its size]: the process's launch threads, made on first use."""


def host_cores() -> int:
    """Cores this process may run on: its CPU affinity, which a batch scheduler or a container
    may narrow, or the machine's count where the platform has no affinity call."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def _pool(threads: int) -> ThreadPoolExecutor:
    if _POOL[1] < threads:
        if _POOL[0] is not None:
            _POOL[0].shutdown(wait=True)
        _POOL[:] = [ThreadPoolExecutor(max_workers=threads, thread_name_prefix="asmwarp-launch"), threads]
    return _POOL[0]


def run_slabs(kernel, device, n: int, threads: int, launch: Callable[[int, int], None]) -> None:
    """Call ``launch(a, b)`` for at most ``threads`` contiguous slabs covering ``0 .. n-1``, all
    at once, and return when every one is done (re-raising the first error).

    ``kernel``'s module is loaded on ``device`` first, on this thread, so the slabs never race
    to compile it. One slab (``threads`` <= 1 or ``n`` <= 1) runs on this thread, with no pool.
    """
    import warp as wp

    slabs = max(1, min(int(threads), int(n)))
    if slabs == 1:
        launch(0, int(n))
        return
    wp.load_module(kernel.module, device=device)
    cuts = [n * k // slabs for k in range(slabs + 1)]
    pool = _pool(slabs)
    for job in [pool.submit(launch, a, b) for a, b in zip(cuts[:-1], cuts[1:])]:
        job.result()


__all__ = ["host_cores", "run_slabs"]
