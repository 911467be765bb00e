# Shared set-up for scripts/*.sh (sourced by bash, not run): a project venv with the ROS 2 Jazzy wheels
# and this package installed, and the ROS environment every process here must run with.
# Re-running on a ready machine only reinstalls the package itself (a few seconds).
set -eu
ROOT=$(CDPATH= cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${DOV_ALIGN_VENV:-$ROOT/.venv}
PY=${PYTHON:-python3}
# DOV_ALIGN_ENV_READY=1: the environment is already bootstrapped (e.g. a script started by the test
# suite): take the venv as it is.
if [ "${DOV_ALIGN_ENV_READY:-0}" != 1 ]; then
  if [ ! -x "$VENV/bin/python" ]; then
    echo "[env] creating $VENV" >&2
    "$PY" -m venv "$VENV"
  fi
  # Dependencies: reinstalled only when setup.py or constraints.txt change.
  stamp="$VENV/.dov_align_deps"
  want=$(cat "$ROOT/setup.py" "$ROOT/constraints.txt" | sha256sum | cut -c1-16)
  if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    echo "[env] installing dependencies into $VENV" >&2
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip setuptools wheel
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check -c "$ROOT/constraints.txt" \
      "$ROOT[ros,test,dask]"
    echo "$want" > "$stamp"
  fi
  # The ros2 CLI and launch (not on PyPI) from ../shared/ros2cli when it is beside the repository:
  # its install.sh keeps a stamp in the venv (.ros2cli_installed) and returns at once when it is there.
  ROS2CLI="$ROOT/../shared/ros2cli"
  if [ -x "$ROS2CLI/install.sh" ] && [ "${DOV_ALIGN_NO_ROS2CLI:-0}" != 1 ]; then
    "$ROS2CLI/install.sh" "$VENV"
  fi
  # The package itself, every time (non-editable: data_files such as the ament marker need a real install);
  # setuptools' build/ would keep modules deleted or moved since the last install, so it goes first.
  rm -rf "$ROOT/build"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
    --force-reinstall "$ROOT" >/dev/null
fi
export VIRTUAL_ENV="$VENV"
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# NETWORK RULE: discovery stays on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
