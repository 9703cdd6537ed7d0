#!/usr/bin/env bash
# N consecutive full `./run.sh test` runs with a CPU hog pinned to one of the two cores.
#
#   tools/hog_suite.sh [N] [log dir]      (default 20 runs, logs in out/hog_suite/)
#
# The hog is `taskset -c 1 python3 -c 'while True: pass'` (without taskset: unpinned); with
# HOG=burst it is two `tools/burst_load.py` processes instead (each about half a core, in
# bursts of 5-50 ms: a shared machine's other work, unpinned). Every
# run's exit code, duration and pytest result line go to <log dir>/summary.txt; the full output
# of run i to <log dir>/run_i.txt, the rows of a failed stall test to <log dir>/evidence_i/. Runs continue after a failure; the exit code is the number
# of failed runs (0: all passed).
set -uo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
n="${1:-20}"
log="${2:-$here/out/hog_suite}"
mkdir -p "$log"
: > "$log/summary.txt"
if [ "${HOG:-}" = burst ]; then
  python3 "$here/tools/burst_load.py" 1 & b1=$!
  python3 "$here/tools/burst_load.py" 2 & b2=$!
  hog="$b1 $b2"
  hog_cmd="python3 tools/burst_load.py 1 & python3 tools/burst_load.py 2"
elif command -v taskset >/dev/null; then
  taskset -c 1 python3 -c 'while True: pass' & hog=$!
  hog_cmd="taskset -c 1 python3 -c 'while True: pass'"
else
  python3 -c 'while True: pass' & hog=$!
  hog_cmd="python3 -c 'while True: pass'"
fi
# shellcheck disable=SC2086  # $hog: one pid, or two
trap 'kill $hog 2>/dev/null' EXIT
echo "hog: $hog_cmd (pid $hog); $n runs of ./run.sh test in $here; $(date -u +%FT%TZ)" \
  | tee -a "$log/summary.txt"
failed=0
for i in $(seq 1 "$n"); do
  start=$(date +%s)
  (cd "$here" && PAM_TEST_EVIDENCE_DIR="$log/evidence_$i" ./run.sh test) > "$log/run_$i.txt" 2>&1
  rc=$?
  [ "$rc" -eq 0 ] || failed=$((failed + 1))
  result="$(grep -E '^=+ .*(passed|failed|error).* in ' "$log/run_$i.txt" | tail -n1)"
  echo "run $i: rc=$rc $(( $(date +%s) - start )) s  $result" | tee -a "$log/summary.txt"
done
echo "$((n - failed))/$n runs passed; $(date -u +%FT%TZ)" | tee -a "$log/summary.txt"
exit "$failed"
