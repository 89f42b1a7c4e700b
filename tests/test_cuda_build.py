"""Every kernel compiles for a Hopper GPU, also on a machine without one.

CI has no GPU, and the CPU runs the one-lane (thread) form of the rollout kernels, so the tiled
form's code (its tile reductions, sized by the block at compile time) would otherwise first compile
on a GPU machine. Warp's NVRTC compiles CUDA modules ahead of time without a driver
(``wp.compile_aot_module``). Each module is compiled at the block size the driver launches it at.
Shared memory is not checked here: tiles take it when launched, and the CUDA tests check that.
"""

from __future__ import annotations

import pytest
import warp as wp

from asmwarp.kernels.rollout import ROLLOUT_KERNELS
from asmwarp.kernels.types import GRID_DTYPES
from asmwarp.simulation import compile_cuda, cuda_modules

ARCH = 90
"""sm_90: the H100 and H200 of the device machines."""


def test_every_kernel_compiles_for_sm90(tmp_path):
    if ARCH not in wp.get_cuda_supported_archs():
        pytest.skip(f"this Warp build has no NVRTC that targets sm_{ARCH}")
    # the eight rollout variants (bodies x tiled x grid type), two of the pose test and of the
    # pair penetration, and the SDF and render modules
    assert len(cuda_modules()) >= len(ROLLOUT_KERNELS) + 2 * len(GRID_DTYPES) + 2
    for name in compile_cuda(ARCH, use_ptx=False, module_dir=tmp_path):
        assert list((tmp_path / name).glob(f"*.sm{ARCH}.cubin")) or list((tmp_path / name).glob(f"*.sm{ARCH}.ptx")), name
