#!/usr/bin/env bash
# colcon build check: builds pam_control in a temporary ROS 2 workspace with colcon from PyPI and
# checks that the ament index marker and every executable are installed, and that each installed
# executable starts from the built workspace (--help) and exits cleanly.
# Usage: .ci/colcon_check.sh [distro]     (default kilted)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
distro="${1:-${PAM_ROS_DISTRO:-kilted}}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( RANDOM % 50 + 50 ))}"

python="${PAM_PYTHON:-python3}"
minor="$("$python" -c 'import sys; print(sys.version_info[1])')"
ws="$(mktemp -d /tmp/pam-colcon-ws.XXXXXX)"
trap 'rm -rf "$ws"' EXIT

echo "colcon check: workspace $ws, ROS 2 $distro, $("$python" --version)"
"$python" -m venv "$ws/venv"
"$ws/venv/bin/pip" install -q --disable-pip-version-check --no-deps \
  -r "$repo/requirements/${distro}-py3${minor}.txt" 2>/dev/null
"$ws/venv/bin/pip" install -q --disable-pip-version-check -r "$repo/requirements/colcon.txt" \
  2>/dev/null

# The package as a fresh clone has it: tracked files only.
mkdir -p "$ws/src/pam_control"
git -C "$repo" ls-files -z | (cd "$repo" && xargs -0 tar -cf - --) | tar -xf - -C "$ws/src/pam_control"

cd "$ws"
unset PYTHONPATH AMENT_PREFIX_PATH COLCON_PREFIX_PATH
"$ws/venv/bin/colcon" build --base-paths src >"$ws/build.log" 2>&1 \
  || { tail -n 60 "$ws/build.log"; echo "colcon check: FAILED (colcon build)"; exit 1; }

fail=0
marker="install/pam_control/share/ament_index/resource_index/packages/pam_control"
[ -f "$marker" ] && echo "ok: ament index marker $marker" || { echo "MISSING: $marker"; fail=1; }
for f in package.xml config config/fastdds_udp_ingress.xml msg_docs; do
  [ -e "install/pam_control/share/pam_control/$f" ] && echo "ok: share/pam_control/$f" \
    || { echo "MISSING: share/pam_control/$f"; fail=1; }
done

executables=$("$ws/venv/bin/python" - "$repo/setup.py" <<'PY'
import ast, sys
tree = ast.parse(open(sys.argv[1]).read())
for node in ast.walk(tree):
    if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
        print(" ".join(ast.literal_eval(node.value)))
PY
)
[ -n "$executables" ] || { echo "no EXECUTABLES found in setup.py"; exit 1; }

set +u
# shellcheck disable=SC1091
source install/local_setup.bash
set -u
cd /tmp
for exe in $executables; do
  path="$ws/install/pam_control/lib/pam_control/$exe"
  if [ ! -x "$path" ]; then echo "MISSING: lib/pam_control/$exe"; fail=1; continue; fi
  if out=$(timeout 60 "$path" --help 2>&1); then
    echo "ok: lib/pam_control/$exe --help ($(printf '%s' "$out" | head -n1 | cut -c1-70))"
  else
    echo "FAILED: lib/pam_control/$exe --help (exit $?)"; printf '%s\n' "$out" | tail -n 15; fail=1
  fi
done
# Each node starts from the built workspace (its installed config and the ament index), runs
# for a few seconds and exits cleanly on SIGINT; bringup and experiments run a short job.
for exe in valve_driver angle_sensor reference_generator afsmc_controller fake_hardware; do
  path="$ws/install/pam_control/lib/pam_control/$exe"
  [ -x "$path" ] || continue
  log="$ws/$exe.log"
  setsid "$path" --ros-args -r __ns:=/colcon_check >"$log" 2>&1 &
  pid=$!
  sleep 3
  if ! kill -0 "$pid" 2>/dev/null; then
    wait "$pid"; echo "FAILED: $exe exited early (code $?)"; tail -n 15 "$log"; fail=1; continue
  fi
  kill -INT "$pid"
  code=0
  for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$pid" 2>/dev/null; then
    kill -KILL -- "-$pid" 2>/dev/null; echo "FAILED: $exe did not stop on SIGINT"; fail=1; continue
  fi
  wait "$pid" || code=$?
  if [ "$code" = 0 ]; then echo "ok: $exe started, ran 3 s and exited cleanly on SIGINT"
  else echo "FAILED: $exe exit code $code after SIGINT"; tail -n 15 "$log"; fail=1; fi
done
if out=$(timeout 120 "$ws/install/pam_control/lib/pam_control/bringup" --duration 3 --out "$ws/out" \
    --quiet 2>&1) && printf '%s' "$out" | grep -q "^summary" && [ -f "$ws/out/plot.png" ]; then
  echo "ok: bringup ran the graph from the installed workspace ($(printf '%s' "$out" | grep RMSE | xargs))"
else
  echo "FAILED: bringup from the installed workspace"; printf '%s\n' "$out" | tail -n 20; fail=1
fi
if out=$(timeout 120 "$ws/install/pam_control/lib/pam_control/experiments" --quick \
    --scenarios sine-0.5 --controllers smc 2>&1); then
  echo "ok: experiments --quick from the installed workspace"
else
  echo "FAILED: experiments from the installed workspace"; printf '%s\n' "$out" | tail -n 20; fail=1
fi
[ "$fail" = 0 ] && echo "colcon check: passed ($distro)" || echo "colcon check: FAILED ($distro)"
exit "$fail"
