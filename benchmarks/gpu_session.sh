#!/usr/bin/env bash
# Every GPU measurement of benchmarks/RESULTS.md, for one warm device machine, in stages:
#   OUT=DIR bash benchmarks/gpu_session.sh [STAGE ...]     (repository root, after benchmarks/device_pack.sh's
#   two calls, which install asmwarp and all its dependencies into /tmp/site and its precompiled
#   CUDA kernels into /tmp/wc: run with WARP_CACHE_PATH=/tmp/wc)
# Stages (default: all but brief, which stands in for tests and sim, in this order):
#   tests       the CUDA tests
#   brief       for a session with 5-6 device minutes left: sim's CUDA sweep, its one-thread CPU
#               baseline at 12 and 96 worlds, and the CUDA tests of test_physics and test_interlock
#               (the coupled two-body kernel; less the three-part test, a whole interlocking search
#               that does not fit its 50 s), in that order, within 205 s of time limits
#   sim         bench_sim on CUDA (float32 grids, then float16) and on the host's CPU (one thread, then every core)
#   lanes       bench_sim on CUDA at 96, 1024 and 8192 worlds with 32-256 threads per world (a
#               new block size compiles the rollout module again, so this stage is slow to start;
#               more than 256 do not launch: MAX_LANES in kernels/rollout.py), then with the
#               kernel built for 1, 2 and 3 resident blocks per SM (SimConfig.cuda_blocks_per_sm) and
#               the build picked per launch (0, the default), at 96-8192 worlds
#   plan        bench_plan plan times on both
#   scaling     bench_scaling: step time against contact points and parts, CUDA and CPU in one run
#   throughput  bench_throughput over 100 generated two-part assemblies: 16 CPU processes (one plan
#               per core: the per-assembly CPU baseline), 8 plans at once on the GPU, one at a time
#   cpu1        the same assemblies one at a time on the CPU: on one core, and with each plan's
#               worlds shared out over all 16 cores (SimConfig.cpu_threads). The GPU fills the SDF
#               cache first (a pass of cache hits after throughput): on 2026-12-21 a run that
#               skipped it built every grid inside the one-core plans and ran out of its 560 s
#   worlds      bench_sequence's peg boards of 20 and 50 parts, prog-queue, at world caps 1024 (the GPU default), 12 and 96
#   dataset     bench_throughput over DS_DATASET: 16 CPU processes, then asmwarp bench's batched executor
#               on the GPU (one shared batch, 15 worker processes) with a warm and a cold SDF cache
#   rotational  asmwarp bench --rotation over ROT_DATASET (or ROT_COUNT generated rotational items), ROT_TIME s a
#               path, ROT_WORKERS processes on the host's CPU cores; the report (results.csv, table2.csv) comes back
#   gravity     the CUDA tests of test_stability, and bench_gravity's batched stand timing on CUDA (GR_TIMING)
#   gravityset  bench_gravity over GR_COUNT generated multi-part items (those named GR_ONLY) on the host's CPU,
#               GR_JOBS at once on one core each (one thread a stand is the CPU's form), GR_LIMIT s
# THROUGHPUT_CONFIGS overrides the throughput stage's configs (bench_throughput's syntax; for
# example cpu:16,cuda:8,cuda:8@float16 adds 8 plans at once on half-precision grids).
# TP_DATASET=DIR makes throughput and cpu1 plan that folder of assemblies instead of generating 100
# two-part ones on the device (about a minute): pack it here with
# `mkdir -p .tp && tar czf .tp/two-part.tgz -C DATASET two-part` (17 MB for seed 0; add .tp to
# .git/info/exclude), carry .tp in the call that runs those stages and `tar xzf .tp/two-part.tgz -C /tmp`
# (it does not fit beside the last .devpkN).
# Each stage has its own time limit, so a slow one cannot starve the rest.
set -uo pipefail
OUT=${OUT:-bench_out}
mkdir -p "$OUT"
R=$PWD
TP=/tmp/asmwarp_throughput  # the generated dataset and logs, kept while the machine is warm
export PYTHONUNBUFFERED=1
stages=${*:-"tests sim lanes plan scaling throughput cpu1 worlds"}
tp_input="--generate 100 --seed 0"
[ -n "${TP_DATASET:-}" ] && tp_input="--dataset $TP_DATASET"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv | tee -a "$OUT/gpu.txt"
# sim_cuda LIMIT: the CUDA sweep; its log keeps Warp's "Module ... (cached|compiled)" lines, which
# tell whether the precompiled kernels of /tmp/wc were loaded
sim_cuda() {
  timeout "$1" python3 benchmarks/bench_sim.py --device cuda --worlds 12,96,1024,8192 --skip-sdf \
      --grid-precision float32,float16 --out "$OUT/bench_sim_cuda.json" 2>&1 | tee "$OUT/bench_sim_cuda.log" | grep -v "^Module"
}
# sim_cpu LIMIT NAME [ARGS]: the same kernel on this host's CPU at 12 and 96 worlds
sim_cpu() {
  local limit=$1 name=$2
  shift 2
  timeout "$limit" python3 benchmarks/bench_sim.py --device cpu --worlds 12,96 --skip-sdf "$@" \
      --out "$OUT/$name.json" 2>&1 | grep -v "^Module" | tee "$OUT/$name.log"
}
# cuda_tests LIMIT FILTER FILE...: the CUDA tests, from /tmp so the source folder does not shadow
# the installed package, in one process (-o addopts="": the pack carries no pytest-xdist, and one
# GPU is shared by every test anyway)
cuda_tests() {
  local limit=$1 filter=$2
  shift 2
  (cd /tmp && timeout "$limit" python3 -m pytest -q -p no:cacheprovider -o addopts="" "${@/#/$R/tests/}" -k "$filter") 2>&1 | tail -25 \
      | tee "$OUT/pytest_cuda.log"
}
for stage in $stages; do
  case $stage in
    tests)
      cuda_tests 300 "${TEST_FILTER:-cuda}" test_physics.py test_sdf.py test_plan.py test_interlock.py ;;
    brief)
      sim_cuda 110
      sim_cpu 45 bench_sim_cpu --cpu-threads 1
      cuda_tests 50 "cuda and not three_part" test_physics.py test_interlock.py ;;
    sim)
      sim_cuda 150
      sim_cpu 60 bench_sim_cpu --cpu-threads 1
      sim_cpu 60 bench_sim_cpu_all ;;
    lanes)
      timeout 240 python3 benchmarks/bench_sim.py --device cuda --worlds 96,1024,8192 --lanes 32,64,128,256 \
          --skip-sdf --out "$OUT/bench_sim_lanes.json" 2>&1 | grep -v "^Module" \
          | grep -E "(step_s_median|contact_evals_per_s|lanes|error|FAIL)" | tee "$OUT/bench_sim_lanes.log"
      timeout 150 python3 benchmarks/bench_sim.py --device cuda --worlds 96,264,396,1024,8192 --blocks-per-sm 0,1,2,3 \
          --skip-sdf --out "$OUT/bench_sim_blocks.json" 2>&1 | grep -v "^Module" \
          | grep -E "(step_s_median|contact_evals_per_s|untagged|blocks_per_sm|max_excess|error|FAIL)" | tee "$OUT/bench_sim_blocks.log" ;;
    plan)
      timeout 90 python3 benchmarks/bench_plan.py --device cuda --no-data --caches warm \
          --out "$OUT/bench_plan_cuda.json" 2>&1 | grep -v "^Module" | tail -30 | tee "$OUT/bench_plan_cuda.log"
      timeout 90 python3 benchmarks/bench_plan.py --device cpu --no-data --caches warm \
          --out "$OUT/bench_plan_cpu.json" 2>&1 | grep -v "^Module" | tail -30 | tee "$OUT/bench_plan_cpu.log" ;;
    scaling)
      timeout 400 python3 benchmarks/bench_scaling.py --device cuda --out "$OUT/bench_scaling_cuda.json" 2>&1 \
          | grep -v "^Module" | tee "$OUT/bench_scaling_cuda.log" ;;
    throughput)
      (cd benchmarks && timeout 560 python3 bench_throughput.py $tp_input --work "$TP" \
          --configs "${THROUGHPUT_CONFIGS:-cpu:16,cuda:8,cuda:1}" --out "$OUT/bench_throughput.json") 2>&1 | grep -v "^Module" \
          | tee "$OUT/bench_throughput.log" ;;
    cpu1)
      (cd benchmarks && timeout 560 python3 bench_throughput.py $tp_input --work "$TP" --prime-device cuda \
          --configs cpu:1x1,cpu:1x16 --out "$OUT/bench_throughput_cpu1.json") 2>&1 | grep -v "^Module" \
          | tee "$OUT/bench_throughput_cpu1.log" ;;
    worlds)
      (cd benchmarks && timeout 400 python3 bench_sequence.py --device cuda --sizes 20,50 --planners prog-queue \
          --no-data --world-caps 1024,12,96 --out "$OUT/bench_sequence_worlds.json") 2>&1 | grep -v "^Module" \
          | tail -12 | tee "$OUT/bench_sequence_worlds.log" ;;
    rotational)
      # ROT_DATASET (default: a rotational set of ROT_COUNT generated here) planned with BFS and
      # torques on this host's CPU cores, ROT_TIME seconds a path; the logs stay in /tmp (a
      # re-run on the warm machine resumes them) and the report comes back
      rot=${ROT_DATASET:-/tmp/asmwarp_rotgen}
      if [ -z "${ROT_DATASET:-}" ] && [ ! -d "$rot/rotational" ]; then
        asmwarp dataset generate "$rot" --kind rotational --count "${ROT_COUNT:-50}" --seed 0 2>&1 | tail -2
      fi
      # ROT_SET: one planner override (asmwarp bench --set), for a variant run; ROT_TAG names its logs
      name=rotational_$(basename "$rot")${ROT_TAG:+_$ROT_TAG}
      logs=/tmp/asmwarp_rot_logs_$(basename "$rot")_${ROT_TIME:-300}${ROT_TAG:+_$ROT_TAG}
      timeout "${ROT_LIMIT:-560}" asmwarp bench "$rot" --planner bfs --rotation --max-time "${ROT_TIME:-300}" --seeds 0 \
          --log-dir "$logs" --workers "${ROT_WORKERS:-14}" --no-progress --allow-open --device cpu \
          ${ROT_SET:+--set "$ROT_SET"} 2>&1 | grep -v "^Module" | tail -5 | tee "$OUT/$name.log"
      asmwarp report "$logs" --out "$OUT/$name" 2>&1 | tail -3 ;;
    gravity)
      cuda_tests 240 cuda test_stability.py
      (cd benchmarks && timeout 120 python3 bench_gravity.py --device cuda --timing "${GR_TIMING:-builtin:pinned_plate}" \
          --out "$OUT/gravity_timing_cuda") 2>&1 | grep -v "^Module" | tail -3 ;;
    gravityset)
      gen=/tmp/asmwarp_gravity_gen
      [ -d "$gen/multi-part" ] || asmwarp dataset generate "$gen" --kind multi-part --count "${GR_COUNT:-30}" --seed 0 2>&1 | tail -1
      (cd benchmarks && timeout "${GR_LIMIT:-400}" python3 bench_gravity.py --device cpu --dataset "$gen" --jobs "${GR_JOBS:-16}" ${GR_ONLY:+--only "$GR_ONLY"} \
          --cpu-threads 1 --path-time 60 --sequence-time 1800 --out "$OUT/gravity") 2>&1 | grep -v "^Module" | tail -40 ;;
    dataset)
      # a dataset through asmwarp bench whole: 16 CPU processes against the batched executor (every
      # two-part search in one shared batch on the GPU, 15 worker processes beside it), warm SDF
      # cache and cold; DS_DATASET (default: .tp/data.tar.xz unpacked into /tmp/tpdata, the 100
      # generated two-part assemblies and ../shared/data's AutoMate, packed as RESULTS.md says)
      ds=${DS_DATASET:-/tmp/tpdata}
      [ -d "$ds" ] || python3 -c 'import sys, tarfile; tarfile.open(sys.argv[1], "r:xz").extractall("/tmp", filter="data")' \
          "$R/.tp/data.tar.xz"
      (cd benchmarks && timeout "${DS_LIMIT:-560}" python3 bench_throughput.py --dataset "$ds" --allow-open \
          --max-time "${DS_TIME:-60}" --work /tmp/asmwarp_ds \
          --configs "${DS_CONFIGS:-cpu:16,cuda:15/batched,cuda:15/batched!cold}" --out "$OUT/bench_dataset.json") \
          2>&1 | grep -v "^Module" | tee "$OUT/bench_dataset.log" ;;
    *) echo "unknown stage $stage" >&2 ;;
  esac
done
