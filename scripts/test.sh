#!/usr/bin/env bash
# Runs the whole test suite (and ruff) on this machine; bootstraps .venv on a fresh one.
# Usage: scripts/test.sh [pytest args...]
. "$(dirname -- "$0")/env.sh"
# A private DDS domain so parallel runs don't talk to each other (tests pick their own on top of this).
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ($$ % 100) + 100 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
cd "$ROOT"
echo "[test] ruff" >&2
"$VENV/bin/ruff" check src test bench examples
echo "[test] pytest (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery $ROS_AUTOMATIC_DISCOVERY_RANGE)" >&2
exec "$VENV/bin/python" -m pytest "$@"
