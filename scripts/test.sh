#!/usr/bin/env bash
# Run the whole test suite; bootstraps a fresh machine first (scripts/setup_env.sh).
# Usage: bash scripts/test.sh [pytest arguments]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup_env.sh"
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
# A private DDS domain per run, so that tests never talk to other ROS 2 processes.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST      # nor with other machines
cd "$ROOT"
# One test worker per core, at most 4 (pytest-xdist), each on a ROS domain of its own
# (test/conftest.py); a file's tests stay on one worker, so that its module fixtures run
# once, and the files start in the order test/conftest.py gives them (the longest first).
# CLHBVS_TEST_WORKERS=0 runs every test in this one process.
WORKERS="${CLHBVS_TEST_WORKERS:-$(( $(nproc) < 4 ? $(nproc) : 4 ))}"
XDIST=()
[[ "$WORKERS" == 0 ]] || XDIST=(-n "$WORKERS" --dist loadfile --no-loadscope-reorder)
# pytest exits 5 when it collects nothing: that is a failure here too.
exec python -m pytest -q -p no:cacheprovider "${XDIST[@]}" "$@" test
