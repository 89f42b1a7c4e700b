"""Every kernel compiles for a Hopper GPU, also on a machine without one.

CI has no GPU, and the CPU runs the one-lane (thread) form of the rollout kernels, so the tiled
form's code (its tile reductions, sized by the block at compile time) would otherwise first compile
on a GPU machine. Warp's NVRTC compiles CUDA modules ahead of time without a driver
(``wp.compile_aot_module``). Each module is compiled at the block size the driver launches it at.
Shared memory is not checked here: tiles take it when launched, and the CUDA tests check that.
"""

from __future__ import annotations

import importlib
import pkgutil

import pytest
import warp as wp

import asmwarp.kernels
from asmwarp.kernels.rollout import ROLLOUT_KERNELS
from asmwarp.kernels.types import GRID_DTYPES
from asmwarp.simulation import TILE_LANES_BODIES, TILE_LANES_CUDA

ARCH = 90
"""sm_90: the H100 and H200 of the device machines."""


def kernel_modules() -> dict[str, tuple[wp.context.Module, int]]:
    """Every Warp module of ``asmwarp.kernels``, by name, with the block size it is launched at:
    the tiled rollout kernels at their lane counts, every other kernel at Warp's default. A
    kernel is a module attribute, or a value of a module's dict of variants (one per grid
    storage type)."""
    modules = {}
    for info in pkgutil.iter_modules(asmwarp.kernels.__path__):
        source = importlib.import_module(f"asmwarp.kernels.{info.name}")
        for value in vars(source).values():
            for kernel in value.values() if isinstance(value, dict) else [value]:
                if isinstance(kernel, wp.Kernel):
                    modules[kernel.module.name] = (kernel.module, kernel.module.options["block_dim"])
    for (bodies, tiled, _grid), kernel in ROLLOUT_KERNELS.items():
        lanes = (TILE_LANES_CUDA if bodies == 1 else TILE_LANES_BODIES) if tiled else kernel.module.options["block_dim"]
        modules[kernel.module.name] = (kernel.module, lanes)
    return modules


def test_every_kernel_compiles_for_sm90(tmp_path):
    if ARCH not in wp.get_cuda_supported_archs():
        pytest.skip(f"this Warp build has no NVRTC that targets sm_{ARCH}")
    modules = kernel_modules()
    # the eight rollout variants (bodies x tiled x grid type), two of the pose test and of the
    # pair penetration, and the SDF and render modules
    assert len(modules) >= len(ROLLOUT_KERNELS) + 2 * len(GRID_DTYPES) + 2
    for name, (module, lanes) in modules.items():
        saved = module.options["block_dim"]
        module.options["block_dim"] = lanes
        try:
            wp.compile_aot_module(module, arch=ARCH, module_dir=tmp_path / name)
        finally:
            module.options["block_dim"] = saved
        assert list((tmp_path / name).glob(f"*.sm{ARCH}.cubin")) or list((tmp_path / name).glob(f"*.sm{ARCH}.ptx")), name
