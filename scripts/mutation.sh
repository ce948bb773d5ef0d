#!/bin/sh
# Mutation testing in the background, niced and bounded: scripts/mutation.sh [MODULE...]
# (default: every module).  Per-module budget: MUTATION_BUDGET seconds (default 600);
# the whole run stops after MUTATION_TOTAL seconds (default 5400).  Progress and the
# summary go to $KBT_MUTATION_DIR/log (default /tmp/kbt-mutation/log), one JSON line per
# module to .../results.jsonl.  Prints the background job's pid.
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
dir=${KBT_MUTATION_DIR:-/tmp/kbt-mutation}
mkdir -p "$dir"
if [ $# -eq 0 ]; then set -- --all; fi
nohup nice -n 19 timeout "${MUTATION_TOTAL:-5400}" python "$here/scripts/mutation.py" "$@" \
    --budget "${MUTATION_BUDGET:-600}" --dir "$dir" --json "$dir/results.jsonl" >>"$dir/log" 2>&1 &
echo "mutation testing in the background: pid $!, log $dir/log"
