#!/usr/bin/env bash
# Every GPU measurement of benchmarks/RESULTS.md in one command, for one warm device machine:
# the CUDA tests, the simulator on CUDA and on the host's CPU, and plan times on both.
# Usage (repository root, after the device README's install): OUT=DIR bash benchmarks/gpu_session.sh
# Each stage has its own time limit, so a slow one cannot starve the rest.
set -uo pipefail
OUT=${OUT:-bench_out}
mkdir -p "$OUT"
R=$PWD
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv | tee "$OUT/gpu.txt"
# from /tmp, so the source folder does not shadow the installed package
(cd /tmp && timeout 240 python3 -m pytest -q -p no:cacheprovider "$R/tests/test_physics.py" \
    "$R/tests/test_sdf.py" "$R/tests/test_plan.py" -k cuda) 2>&1 | tail -25 | tee "$OUT/pytest_cuda.log"
timeout 150 python3 benchmarks/bench_sim.py --device cuda --worlds 12,96,1024,8192 --skip-sdf \
    --out "$OUT/bench_sim_cuda.json" 2>&1 | grep -v "^Module" | tee "$OUT/bench_sim_cuda.log"
timeout 60 python3 benchmarks/bench_sim.py --device cpu --worlds 12,96 --skip-sdf \
    --out "$OUT/bench_sim_cpu.json" 2>&1 | grep -v "^Module" | tee "$OUT/bench_sim_cpu.log"
timeout 90 python3 benchmarks/bench_plan.py --device cuda --no-data --caches warm \
    --out "$OUT/bench_plan_cuda.json" 2>&1 | grep -v "^Module" | tail -30 | tee "$OUT/bench_plan_cuda.log"
timeout 90 python3 benchmarks/bench_plan.py --device cpu --no-data --caches warm \
    --out "$OUT/bench_plan_cpu.json" 2>&1 | grep -v "^Module" | tail -30 | tee "$OUT/bench_plan_cpu.log"
