#!/usr/bin/env bash
# The dataset benchmark of benchmarks/README.md ("Dataset benchmark"): a generated dataset, every
# planner over it, and the paper's tables. Usage:
#   bash benchmarks/bench_dataset.sh OUT [PLANNERS]
# OUT gets dataset/, logs/ and report/. Re-running resumes: finished tasks are skipped.
# Budgets are reduced from the paper's (300 s two-part, 600 s rotational, 7200 s per sequence) so
# that the whole run fits a 2-core CPU; set TWO_PART, ROTATIONAL, SEQUENCE and PATH_TIME [s] to change them.
set -euo pipefail
OUT=${1:?usage: bench_dataset.sh OUT [PLANNERS]}
PLANNERS=${2:-"bfs bk-rrt rrt rrt-connect birrt trrt matevec-trrt"}
WORKERS=${WORKERS:-2}
TWO_PART=${TWO_PART:-30} ROTATIONAL=${ROTATIONAL:-60} SEQUENCE=${SEQUENCE:-300} PATH_TIME=${PATH_TIME:-30}
SEED=${SEED:-0}
asmwarp dataset generate "$OUT/dataset" --kind two-part --count "${COUNT_TWO_PART:-100}" --seed "$SEED"
asmwarp dataset generate "$OUT/dataset" --kind rotational --count "${COUNT_ROTATIONAL:-50}" --seed "$SEED"
asmwarp dataset generate "$OUT/dataset" --kind multi-part --count "${COUNT_MULTI_PART:-50}" --seed "$SEED"
for planner in $PLANNERS; do
  asmwarp bench "$OUT/dataset" --planner "$planner" --log-dir "$OUT/logs" --workers "$WORKERS" --seeds 0 \
      --two-part-time "$TWO_PART" --rotational-time "$ROTATIONAL" --sequence-time "$SEQUENCE" \
      --path-time "$PATH_TIME" --no-progress
done
asmwarp report "$OUT/logs" --out "$OUT/report"
