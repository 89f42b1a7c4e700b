#!/usr/bin/env bash
# Session 7, call 3: forceinline variant of the contact funcs (.devnew) against the installed tree
set -uo pipefail
t0=$(date +%s)
R=$PWD
[ -d /tmp/site/asmwarp ] || { mkdir -p /tmp/dw && cp .devpk1/* /tmp/dw/ 2>/dev/null; bash .devpk2/unpack.sh > /tmp/unpack.log 2>&1 || { tail -5 /tmp/unpack.log; exit 1; }; }
export PYTHONPATH=/tmp/site WARP_CACHE_PATH=/tmp/wc PATH=/tmp/site/bin:$PATH PYTHONUNBUFFERED=1
run() {  # name dir: that dir's asmwarp first on the path (/tmp/site: the installed tree)
  (cd "$R/$2" && PYTHONPATH=$3:/tmp/site timeout 150 python3 benchmarks/bench_sim.py --device cuda --worlds 12,96,1024,8192 \
      --skip-sdf --out "$OUT/sim_$1.json" 2>&1 | grep -E "contact_evals_per_s|max_excess|Error|error" > "$OUT/sim_$1.log")
  echo "$1 at $(( $(date +%s) - t0 )) s: $(grep contact_evals "$OUT/sim_$1.log" | awk '{print $2}' | tr '\n' ' ')"
}
run inline_1 .devnew "$R/.devnew"
run struct_1 . /tmp/site
run inline_2 .devnew "$R/.devnew"
run struct_2 . /tmp/site
