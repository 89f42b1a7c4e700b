#!/usr/bin/env bash
# Session 7: is test_a_rejected_candidate_sends_the_search_on[cuda:0] failing before the struct
# kernels too? The old tree (.devold, f063d15 with its tests) and this tree, the one test each.
set -uo pipefail
R=$PWD
export PYTHONPATH=/tmp/site WARP_CACHE_PATH=/tmp/wc PATH=/tmp/site/bin:$PATH PYTHONUNBUFFERED=1
echo "== old tree"
(cd /tmp && PYTHONPATH=$R/.devold:/tmp/site timeout 200 python3 -m pytest -q -p no:cacheprovider -o addopts="" \
    "$R/.devold/tests/test_plan.py" -k "rejected_candidate_sends and cuda" 2>&1 | tail -8) | tee "$OUT/old.log"
echo "== this tree"
(cd /tmp && timeout 200 python3 -m pytest -q -p no:cacheprovider -o addopts="" "$R/tests/test_plan.py" \
    -k "rejected_candidate_sends and cuda" 2>&1 | tail -8) | tee "$OUT/new.log"
