"""Fill a Warp kernel cache with every asmwarp CUDA kernel, on a machine with no GPU.

Usage:
    WARP_CACHE_PATH=DIR python benchmarks/precompile_cuda.py [--arch 90]

A GPU machine that later runs the same source with ``WARP_CACHE_PATH=DIR`` (a copy of it) loads
the kernels instead of compiling them, as long as its Warp is the same version. Both forms a
launch may look for are written: CUBIN for ``--arch`` (what Warp loads when the driver is older
than its CUDA toolkit) and PTX for min(arch, Warp's default PTX arch) (when it is not). The device
session (`benchmarks/device_pack.sh`) carries the cache this writes, so the device's minutes go
to measuring rather than compiling.
"""

from __future__ import annotations

import argparse
import sys
import time

import warp as wp

from asmwarp.simulation import compile_cuda

WARP_DEFAULT_PTX_ARCH = 75
"""The PTX target Warp 1.20 uses when ``warp.config.ptx_target_arch`` is unset (its runtime's
``default_ptx_arch``, not public API); a different one only costs a compile on the GPU."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90, help="CUDA architecture (default 90: H100, H200)")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    if args.arch not in wp.get_cuda_supported_archs():
        print(f"this Warp build's NVRTC does not target sm_{args.arch}", file=sys.stderr)
        return 2
    ptx_arch = min(args.arch, wp.config.ptx_target_arch or WARP_DEFAULT_PTX_ARCH)
    t0 = time.perf_counter()
    names = compile_cuda(args.arch, use_ptx=False)
    compile_cuda(ptx_arch, use_ptx=True)
    print(f"{len(names)} modules, CUBIN sm_{args.arch} and PTX sm_{ptx_arch}, in {wp.config.kernel_cache_dir} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
