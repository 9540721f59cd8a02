#!/usr/bin/env bash
# The parameter files of a real FR3 + RealSense run, from a scenario file: python -m
# clhbvs_ros.configure (one scenario configures every node) with franka_ros2's and
# realsense2_camera's topic names (relative: a namespace moves them) and the bridge's
# franka_ros2 profile. The package's config/fr3/ is what this writes by default (a test
# checks it); for your arm, copy config/scenarios/fr3.yaml, enter your hand-eye calibration,
# tag and reference poses, teach the references (docs/real_robot.md) and run
#   bash scripts/configure_fr3.sh my_fr3.yaml my_references/ my_params/
#   bash scripts/run_robot.sh --params my_params/ --dry-run
# Usage: bash scripts/configure_fr3.sh [SCENARIO] [REFERENCES_DIR] [OUT_DIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[[ "${1:-}" == -h || "${1:-}" == --help ]] && { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0; }
SCENARIO="${1:-$ROOT/config/scenarios/fr3.yaml}"
REFS="${2:-$ROOT/config/fr3}"
OUT="${3:-$ROOT/config/fr3}"
bash "$ROOT/scripts/setup_env.sh" --quiet
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
SETS=(
  --set controller_node.joint_states_topic=franka/joint_states   # the 1 kHz broadcaster
  --set controller_node.commands_topic=effort_controller/commands
  --set controller_node.camera_info_topic=camera/camera/color/camera_info
  --set controller_node.transform_topic=homography/transform
  --set controller_node.points_topic=homography/points
  --set controller_node.reference_topic=clhbvs/reference
  --set controller_node.switch_ramp_s=0.5                        # keeps the tag in view
  --set controller_node.robot_silence_s=0.1                      # a silent robot: stop
  --set controller_node.robot_frozen_s=0.2                       # a stopped robot: stop
  --set controller_node.auto_arm=false                           # armed by run_robot.sh
  --set feature_node.image_topic=camera/camera/color/image_raw
  --set feature_node.camera_info_topic=camera/camera/color/camera_info
  --set feature_node.features_topic=features/corners
  --set feature_node.detection_window=true                       # 0.7x the detection time
  --set homography_node.features_topic=features/corners
  --set homography_node.camera_info_topic=camera/camera/color/camera_info
  --set homography_node.transform_topic=homography/transform
  --set homography_node.points_topic=homography/points
  --set homography_node.normal_topic=homography/normal
  --set homography_node.reference_topic=clhbvs/reference
  --set homography_node.joint_states_topic=joint_states          # 30 Hz: enough for the prior
  --set teach_reference.features_topic=features/corners
  --set teach_reference.camera_info_topic=camera/camera/color/camera_info
  --set teach_reference.joint_states_topic=joint_states          # 30 Hz is enough, still arm
  --set sim_bridge.profile=franka_ros2
)
if [[ "$(realpath "$REFS")" == "$(realpath "$ROOT/config/fr3")" ]]; then
  # the package's own files: names that resolve in an installed share/clhbvs_ros/config
  names=$(python - "$SCENARIO" <<'PY'
import sys
from clhbvs_ros.core.scenario import load_scenario
seq = list(dict.fromkeys(load_scenario(sys.argv[1]).sequence))
print("[" + ", ".join(f"fr3/reference_pose_{n[len('pose'):]}.yaml" for n in seq) + "]")
PY
)
  SETS+=(--set "controller_node.reference_files=$names" --set "homography_node.reference_files=$names"
         --set "sim_bridge.scenario=''")
fi
python -m clhbvs_ros.configure "$SCENARIO" --references "$REFS" --out "$OUT" "${SETS[@]}"
# the package's files name the scenario relative to the repository
[[ "$(realpath "$OUT")" == "$(realpath "$ROOT/config/fr3")" ]] && \
  sed -i "2s|# $(realpath "$ROOT")/|# |" "$OUT"/{controller_node,feature_node,homography_node,sim_bridge,teach_reference}.yaml
true
