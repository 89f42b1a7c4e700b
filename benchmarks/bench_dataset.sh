#!/usr/bin/env bash
# The dataset benchmark of benchmarks/README.md ("Dataset benchmark"): a generated dataset, every
# planner over it, and the paper's tables. Usage:
#   bash benchmarks/bench_dataset.sh OUT [PLANNERS]
# OUT gets dataset/, logs/ and report/. Re-running resumes: finished tasks are skipped.
# Budgets are reduced from the paper's (300 s two-part, 600 s rotational, 7200 s per sequence) so
# that the whole run fits a 2-core CPU; set TWO_PART, ROTATIONAL, SEQUENCE and PATH_TIME [s] to change them.
# Two phases, so that a run cut short still has whole tables: every planner over the two-part and
# rotational sets (Table 2) first, then every planner over the multi-part set (Tables 3 and 4),
# where Ours also runs as Full BFS (--seq-planner queue). With DATA=FOLDER (e.g. ../shared/data),
# a third phase runs every planner over that folder of real assemblies (--allow-open, the same
# budgets) into OUT/logs-data and OUT/report-data. PHASES picks phases (default "table2 multi data").
set -euo pipefail
OUT=${1:?usage: bench_dataset.sh OUT [PLANNERS]}
PLANNERS=${2:-"bfs bk-rrt rrt rrt-connect birrt trrt matevec-trrt"}
WORKERS=${WORKERS:-2}
TWO_PART=${TWO_PART:-30} ROTATIONAL=${ROTATIONAL:-60} SEQUENCE=${SEQUENCE:-300} PATH_TIME=${PATH_TIME:-30}
SEED=${SEED:-0}
DATA=${DATA:-}
PHASES=${PHASES:-"table2 multi data"}
generate() {  # generate KIND COUNT, unless an earlier run did
  [ -d "$OUT/dataset/$1" ] || asmwarp dataset generate "$OUT/dataset" --kind "$1" --count "$2" --seed "$SEED"
}
generate two-part "${COUNT_TWO_PART:-100}"
generate rotational "${COUNT_ROTATIONAL:-50}"
generate multi-part "${COUNT_MULTI_PART:-50}"
bench() {  # bench FOLDER PLANNER [extra args]; LOGS (default OUT/logs) gets the plans
  asmwarp bench "$1" --planner "$2" "${@:3}" --log-dir "${LOGS:-$OUT/logs}" --workers "$WORKERS" --seeds 0 \
      --two-part-time "$TWO_PART" --rotational-time "$ROTATIONAL" --sequence-time "$SEQUENCE" \
      --path-time "$PATH_TIME" --no-progress
}
phase() { [[ " $PHASES " == *" $1 "* ]]; }
if phase table2; then
  for planner in $PLANNERS; do
    bench "$OUT/dataset/two-part" "$planner"
    bench "$OUT/dataset/rotational" "$planner"
  done
fi
if phase multi; then
  for planner in $PLANNERS; do
    bench "$OUT/dataset/multi-part" "$planner"
    if [ "$planner" = bfs ]; then bench "$OUT/dataset/multi-part" bfs --seq-planner queue; fi
  done
fi
asmwarp report "$OUT/logs" --out "$OUT/report"
if phase data && [ -n "$DATA" ]; then
  for planner in $PLANNERS; do LOGS="$OUT/logs-data" bench "$DATA" "$planner" --allow-open; done
  asmwarp report "$OUT/logs-data" --out "$OUT/report-data"
fi
