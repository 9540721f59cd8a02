#!/usr/bin/env bash
# Teach by showing, in simulation: for every reference joint configuration of the scenario,
# start the bridge holding the arm there, detect the tag (feature_node) and let
# teach_reference average 30 frames into config/reference_pose_<k>.yaml.
# Usage: bash scripts/teach_references.sh [SCENARIO] [OUT_DIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENARIO="${1:-$ROOT/config/scenarios/paper.yaml}"
OUT="${2:-$ROOT/config}"
bash "$ROOT/scripts/setup_env.sh" --quiet
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/lib.sh"
trap stop_nodes EXIT INT TERM
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
LOGS="$(mktemp -d)"
poses=$(python -c "import sys, yaml; print(' '.join(yaml.safe_load(open(sys.argv[1]))['scenario']['references']))" "$SCENARIO")
side=$(python -c "import sys, yaml; print(yaml.safe_load(open(sys.argv[1]))['scenario']['tag']['side_m'])" "$SCENARIO")
for pose in $poses; do
  k="${pose//[!0-9]/}"
  start_node "$LOGS/bridge_$pose.log" sim_bridge --ros-args -p "scenario:=$SCENARIO" \
    -p mode:=realtime -p "initial_pose:=$pose"
  start_node "$LOGS/features_$pose.log" feature_node
  if ! "$CLHBVS_LIB/teach_reference" --ros-args -p "output:=$OUT/reference_pose_$k.yaml" \
        -p "name:=$pose" -p "tag_side_m:=$side" > "$LOGS/teach_$pose.log" 2>&1; then
    cat "$LOGS"/*"_$pose.log" >&2
    echo "teach_references: teaching $pose failed (logs above)" >&2
    exit 1
  fi
  grep -o "wrote .*" "$LOGS/teach_$pose.log"
  stop_nodes
done
