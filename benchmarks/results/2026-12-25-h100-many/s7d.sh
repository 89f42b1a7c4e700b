#!/usr/bin/env bash
# Session 7: several assemblies in one launch (branch multi-assembly) on the GPU: bench_many, the
# contact rate with the per-world part range against main's kernels (.devold), the CUDA tests.
set -uo pipefail
R=$PWD
t0=$(date +%s)
export PYTHONPATH=/tmp/site WARP_CACHE_PATH=/tmp/wc PATH=/tmp/site/bin:$PATH PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
timeout 240 python3 benchmarks/bench_many.py --device cuda --count 24 --out "$OUT/bench_many_cuda.json" 2>&1 \
    | grep -v "^Module" | tail -14 | tee "$OUT/bench_many_cuda.log"
echo "bench_many done at $(( $(date +%s) - t0 )) s"
sim() {  # name dir pythonpath
  (cd "$R/$2" && PYTHONPATH=$3:/tmp/site timeout 120 python3 benchmarks/bench_sim.py --device cuda --worlds 96,1024,8192 \
      --skip-sdf --out /tmp/sim_$1.json 2>&1 | grep -E "contact_evals_per_s|max_excess|rror" > "$OUT/sim_$1.log")
  echo "$1 at $(( $(date +%s) - t0 )) s: $(grep contact_evals "$OUT/sim_$1.log" | awk '{print $2}' | tr '\n' ' ')"
}
sim range_1 . /tmp/site
sim main_1 .devold "$R/.devold"
left=$(( 570 - ($(date +%s) - t0) ))
(cd /tmp && timeout "$left" python3 -m pytest -q -p no:cacheprovider -o addopts="" "$R/tests/test_many_assemblies.py" \
    "$R/tests/test_physics.py" "$R/tests/test_interlock.py" "$R/tests/test_geometric.py" -k "cuda and not three_part") 2>&1 \
    | tail -12 | tee "$OUT/pytest_cuda.log"
echo "all done at $(( $(date +%s) - t0 )) s"
