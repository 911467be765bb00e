#!/usr/bin/env bash
# Runs the test suite (ruff, mypy, pytest) on this machine; bootstraps .venv on a fresh one.
# Usage: scripts/test.sh [--quick] [pytest args...]
#   --quick   the daily subset: no test that starts ROS processes, none marked slow (Monte Carlo,
#             real-time runs, over ~2 s of CPU): pytest -m "not ros and not slow". CI runs everything.
# ROS domains: the tests' ROS processes run in a block of domain ids (one per module that starts ROS)
# that starts at DOV_ALIGN_TEST_DOMAIN_BASE, one of harness.SAFE_BASES (pytest
# prints them; runs on different bases never share a domain); unset, the tests take the first
# block no other test run on this machine holds (test/harness.py).
. "$(dirname -- "$0")/env.sh"
QUICK=()
if [ "${1:-}" = --quick ]; then
  QUICK=(-m "not ros and not slow")
  shift
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
cd "$ROOT"
echo "[test] ruff" >&2
"$VENV/bin/ruff" check src test bench examples
echo "[test] mypy (the modules listed in pyproject.toml [tool.mypy])" >&2
"$VENV/bin/mypy"
echo "[test] pytest (discovery $ROS_AUTOMATIC_DISCOVERY_RANGE${QUICK:+, --quick})" >&2
exec "$VENV/bin/python" -m pytest "${QUICK[@]}" "$@"
