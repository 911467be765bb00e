#!/usr/bin/env bash
# The main demo: the paper's Table 1 continuous-rotation run (config/sim_table1.yaml, 360 s) live on
# ROS 2, faster than real time. Three processes: imu_sim_node (the simulator), alignment_node (the
# alignment, parameters from config/alignment.yaml) and a monitor printing the phase as it goes and, at
# the end, attitude, misalignment and DOV (both estimators) with 1-sigma beside the simulated truth.
# Both nodes are stopped with SIGINT at the end. Exit status 0 when everything worked.
#
# Usage: scripts/demo.sh [--speed N] [--sim-config FILE] [--params-file FILE] [--check-arcsec X]
# Environment: ROS_DOMAIN_ID (picked in 96-101 if unset), ROS_AUTOMATIC_DISCOVERY_RANGE (default LOCALHOST),
# DEMO_LOG_DIR (node logs; default a temporary directory, kept when something failed),
# DOV_ALIGN_ENV_READY=1 (skip the venv bootstrap of scripts/env.sh: the environment is ready).
# shellcheck source=env.sh
. "$(dirname -- "$0")/env.sh"   # venv + package install, PATH, AMENT_PREFIX_PATH, LOCALHOST discovery
set -o pipefail

SPEED=8
SIM_CONFIG="$ROOT/config/sim_table1.yaml"
PARAMS_FILE="$ROOT/config/alignment.yaml"
CHECK_ARCSEC=1.5
while [ $# -gt 0 ]; do
  case "$1" in
    --speed) SPEED=$2; shift 2 ;;
    --sim-config) SIM_CONFIG=$2; shift 2 ;;
    --params-file) PARAMS_FILE=$2; shift 2 ;;
    --check-arcsec) CHECK_ARCSEC=$2; shift 2 ;;
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "demo: unknown argument: $1 (see --help)" >&2; exit 2 ;;
  esac
done
# A private domain within Linux's 0-101, outside the test suite's blocks (0-95, test/harness.py).
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ($$ % 6) + 96 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export PYTHONUNBUFFERED=1

# The executables: `ros2 run` when the ROS CLI exists, else <prefix>/lib/dov_align_ros/ (ament index).
# Each node runs in a session (process group) of its own, led by $! (setsid without a fork, as the
# background subshell is no group leader): `ros2 run` starts the node as its child and does not pass
# SIGINT on, so SIGINT goes to the whole group.
if command -v ros2 >/dev/null 2>&1; then
  run_exe() { exec setsid ros2 run dov_align_ros "$@"; }  # exec: $! is the group SIGINT goes to
  where="ros2 run dov_align_ros"
else
  LIBDIR="$("$VENV/bin/python" -c 'from ament_index_python.packages import get_package_prefix as p
print(p("dov_align_ros"))')/lib/dov_align_ros"
  for exe in imu_sim_node alignment_node; do
    [ -x "$LIBDIR/$exe" ] || { echo "demo: $LIBDIR/$exe is missing: the package is not installed" >&2; exit 1; }
  done
  run_exe() { exe=$1; shift; exec setsid "$LIBDIR/$exe" "$@"; }
  where="$LIBDIR"
fi

DURATION=$("$VENV/bin/python" -c 'import sys; from imu_sim_ros.config import load_sim_config
print(load_sim_config(sys.argv[1]).time.duration_s)' "$SIM_CONFIG")
TIMEOUT=$("$VENV/bin/python" -c "print(int($DURATION / $SPEED + 90))")
LOG_DIR=${DEMO_LOG_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/dov_align_demo.XXXXXX")}
mkdir -p "$LOG_DIR"
echo "[demo] $SIM_CONFIG: ${DURATION} s at speed x$SPEED; ROS_DOMAIN_ID=$ROS_DOMAIN_ID," \
  "discovery $ROS_AUTOMATIC_DISCOVERY_RANGE; executables from $where; logs in $LOG_DIR"

SIM_PID=""; NODE_PID=""; MON_PID=""
failed=0
stop_pid() {  # SIGINT, wait up to 10 s, then SIGKILL: only the processes this script started
  # $3 = group: $1 leads a process group of its own (run_exe); signal and watch the whole group.
  local pid=$1 name=$2 rc target
  [ -n "$pid" ] || return 0
  target=$pid; [ "${3:-}" = group ] && target=-$pid
  if kill -0 -- "$target" 2>/dev/null; then
    kill -INT -- "$target" 2>/dev/null || true
    for _ in $(seq 100); do kill -0 -- "$target" 2>/dev/null || break; sleep 0.1; done
    if kill -0 -- "$target" 2>/dev/null; then
      echo "[demo] $name did not stop on SIGINT: killing it" >&2
      kill -KILL -- "$target" 2>/dev/null || true
    fi
  fi
  rc=0; wait "$pid" 2>/dev/null || rc=$?
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 130 ]; then
    echo "[demo] $name exited with status $rc (log: $LOG_DIR/$name.log)" >&2
    failed=1
  fi
}
cleanup() {
  trap - EXIT INT TERM
  stop_pid "$MON_PID" monitor
  stop_pid "$SIM_PID" imu_sim_node group
  stop_pid "$NODE_PID" alignment_node group
  if [ "$failed" -ne 0 ]; then
    for f in alignment_node imu_sim_node; do
      [ -s "$LOG_DIR/$f.log" ] && { echo "--- $f (last lines)"; tail -n 20 "$LOG_DIR/$f.log"; } >&2
    done
  elif [ -z "${DEMO_LOG_DIR:-}" ]; then
    rm -rf "$LOG_DIR"
  fi
  exit "$failed"
}
trap cleanup EXIT
trap 'failed=1; exit' INT TERM

# 1. the monitor (third process), so that it sees the run from its start
"$VENV/bin/python" -m dov_align_ros.ros.monitor --sim-config "$SIM_CONFIG" --timeout "$TIMEOUT" \
  --check-arcsec "$CHECK_ARCSEC" &
MON_PID=$!
# 2. the alignment node
run_exe alignment_node --ros-args --params-file "$PARAMS_FILE" >"$LOG_DIR/alignment_node.log" 2>&1 &
NODE_PID=$!
# 3. the simulator: its timeline starts once the alignment node listens, it exits when done
run_exe imu_sim_node --ros-args -p config_file:="$SIM_CONFIG" -p speed_factor:="$SPEED" \
  -p exit_when_done:=true -p wait_for_subscribers:=1 >"$LOG_DIR/imu_sim_node.log" 2>&1 &
SIM_PID=$!

mon_rc=0; wait "$MON_PID" || mon_rc=$?
MON_PID=""
if [ "$mon_rc" -ne 0 ]; then
  echo "[demo] monitor failed (status $mon_rc)" >&2
  failed=1
fi
sim_rc=0; wait "$SIM_PID" || sim_rc=$?
SIM_PID=""
if [ "$sim_rc" -ne 0 ]; then
  echo "[demo] imu_sim_node exited with status $sim_rc" >&2
  failed=1
fi
echo "[demo] stopping alignment_node (SIGINT)"
exit "$failed"
