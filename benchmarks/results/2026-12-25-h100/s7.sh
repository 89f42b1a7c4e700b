#!/usr/bin/env bash
# Session 7, call 2: install, then the kernels' CUDA rate before and after the struct change on
# this one GPU (alternated), then the CUDA tests.
set -uo pipefail
R=$PWD
t0=$(date +%s)
[ -d /tmp/site/asmwarp ] || { bash .devpk2/unpack.sh > /tmp/unpack.log 2>&1 || { tail -20 /tmp/unpack.log; exit 1; }; }
export PYTHONPATH=/tmp/site WARP_CACHE_PATH=/tmp/wc PATH=/tmp/site/bin:$PATH PYTHONUNBUFFERED=1
echo "installed in $(( $(date +%s) - t0 )) s"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv | tee "$OUT/gpu.txt"
git -C "$R" log -1 --format=%H >> "$OUT/gpu.txt" 2>/dev/null || true
after() {
  timeout "$2" python3 benchmarks/bench_sim.py --device cuda --worlds 12,96,1024,8192 --skip-sdf \
      --out "$3/sim_after_$1.json" 2>&1 | grep -E "^Module|contact_evals_per_s|max_excess|total_s|Error|error" > "$OUT/sim_after_$1.log"
}
before() {
  (cd .devold && PYTHONPATH=$PWD:/tmp/site timeout "$2" python3 benchmarks/bench_sim.py --device cuda --worlds 12,96,1024,8192 \
      --skip-sdf --out "$3/sim_before_$1.json" 2>&1 | grep -E "^Module|contact_evals_per_s|max_excess|total_s|Error|error" > "$OUT/sim_before_$1.log")
}
after 1 120 "$OUT"; echo "after 1 done at $(( $(date +%s) - t0 )) s"; grep -v ^Module "$OUT/sim_after_1.log"
before 1 200 "$OUT"; echo "before 1 done at $(( $(date +%s) - t0 )) s"; grep -v ^Module "$OUT/sim_before_1.log"
after 2 100 /tmp; echo "after 2 done at $(( $(date +%s) - t0 )) s"
before 2 100 /tmp; echo "before 2 done at $(( $(date +%s) - t0 )) s"
left=$(( 560 - ($(date +%s) - t0) ))
(cd /tmp && timeout "$left" python3 -m pytest -q -p no:cacheprovider -o addopts="" "$R/tests/test_physics.py" \
    "$R/tests/test_interlock.py" "$R/tests/test_geometric.py" "$R/tests/test_sdf.py" -k "cuda and not three_part") 2>&1 | tail -25 \
    | tee "$OUT/pytest_cuda.log"
echo "all done at $(( $(date +%s) - t0 )) s"
