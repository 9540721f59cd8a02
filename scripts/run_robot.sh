#!/usr/bin/env bash
# CL-HBVS on a real Franka Research 3: starts feature_node, homography_node, controller_node
# (disarmed: zero torque), guard_node and the recorder (each its own process, no launch
# file) with the parameter files of --params, against a running franka_ros2 (Jazzy) and
# realsense2_camera (4.5x), then runs the arming sequence (clhbvs_ros.nodes.sequencer):
# waits until servoing could start, activates effort_controller, arms the controller. Ctrl-C
# disarms (the torque ramps to zero), deactivates effort_controller (the robot holds
# position) and stops the nodes. Every transition: one line, and clhbvs/run_state and
# controller_node/state in the bag. Prints the upstream commands to run first.
#
# Usage: bash scripts/run_robot.sh --params DIR [--torque-scale S] [--dry-run] [--network]
#          [--robot fr3|panda] [--namespace NS] [--robot-ip IP] [--controller cl|ad]
#          [--out DIR] [--wait S]
#   --robot       fr3 (franka_ros2 on Jazzy, default) or panda (a Panda/FER under the community
#                 driver multipanda_ros2 on Humble; --params written from a Panda scenario;
#                 docs/real_robot.md, "A Panda"): which upstream commands are printed
#   --dry-run     the controller computes its torques and publishes them on
#                 clhbvs/dry_run/commands, not on effort_controller/commands: the robot is
#                 not commanded (do this first on a real arm and look at the torques)
#   --network     open ROS 2 discovery to the subnet (franka_ros2 or the camera on another
#                 host); default ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
#   --namespace   franka.launch.py's namespace:=NS (every topic under /NS)
#   --params DIR  the nodes' parameter files, written by scripts/configure_fr3.sh from your
#                 scenario file and references taught on your robot (required; refused:
#                 files not written by configure, references taught in simulation);
#                 --dry-run alone may use the package's config/fr3/
#   --torque-scale S  the controller's torque_scale in (0, 1]: tau_max and the law's output
#                 scaled (default 0.3 for a first run; printed at start)
#   --wait S      how long to wait for franka_ros2 and the camera before giving up (20 s)
# Leaves DIR (default results/robot_<date>) with bag/, logs/ and sequence.jsonl.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DRY=0; NETWORK=0; NS=""; PARAMS=""; ROBOT_IP="<ROBOT_IP>"; CONTROLLER=cl; OUT=""; WAIT=20
TORQUE_SCALE=0.3; ROBOT=fr3
usage() { sed -n '2,33p' "$0" | sed 's/^# \{0,1\}//'; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --dry-run) DRY=1; shift ;;
    --network) NETWORK=1; shift ;;
    --namespace) NS="${2:-}"; shift 2 ;;
    --params) PARAMS="${2:-}"; shift 2 ;;
    --robot-ip) ROBOT_IP="${2:-}"; shift 2 ;;
    --controller) CONTROLLER="${2:-}"; shift 2 ;;
    --out) OUT="${2:-}"; shift 2 ;;
    --wait) WAIT="${2:-}"; shift 2 ;;
    --torque-scale) TORQUE_SCALE="${2:-}"; shift 2 ;;
    --robot) ROBOT="${2:-}"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "run_robot: error: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$CONTROLLER" in cl) KAPPA=() ;; ad) KAPPA=(-p kappa:=0.0) ;;
  *) echo "run_robot: error: --controller must be cl or ad, got '$CONTROLLER'" >&2; exit 2 ;; esac
[[ -z "$NS" || "$NS" =~ ^[A-Za-z][A-Za-z0-9_]*$ ]] || {
  echo "run_robot: error: --namespace must be a ROS name (letters, digits, _), got '$NS'" >&2; exit 2; }
[[ "$WAIT" =~ ^[0-9]+([.][0-9]+)?$ ]] || {
  echo "run_robot: error: --wait must be a number of seconds, got '$WAIT'" >&2; exit 2; }
case "$ROBOT" in fr3|panda) ;; *) echo "run_robot: error: --robot must be fr3 or panda, got '$ROBOT'" >&2; exit 2 ;; esac
[[ $ROBOT == panda && -n "$NS" ]] && { echo "run_robot: error: --namespace: multipanda_ros2's franka.launch.py has no namespace argument" >&2; exit 2; }
[[ "$TORQUE_SCALE" =~ ^[0-9]*[.]?[0-9]+$ ]] && awk -v s="$TORQUE_SCALE" 'BEGIN { exit !(s > 0 && s <= 1) }' ||
  { echo "run_robot: error: --torque-scale must be in (0, 1], got '$TORQUE_SCALE'" >&2; exit 2; }
if [[ -z "$PARAMS" && $DRY == 0 ]]; then
  echo "run_robot: error: --params is required on a robot: the folder scripts/configure_fr3.sh wrote from your scenario and the references taught on your robot (the package's config/fr3/ has the paper's hand-eye and references taught in simulation)" >&2
  exit 2
fi
OUT="${OUT:-$ROOT/results/robot_$(date -u +%Y%m%d_%H%M%S)}"
bash "$ROOT/scripts/setup_env.sh" --quiet
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/lib.sh"
if [[ $NETWORK == 1 ]]; then
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
else
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
fi
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
CFG="$ROOT/install/clhbvs_ros/share/clhbvs_ros/config/fr3"
PARAMS="${PARAMS:-$CFG}"
for f in controller_node feature_node homography_node; do
  [[ -f "$PARAMS/$f.yaml" ]] || { echo "run_robot: error: --params $PARAMS has no $f.yaml (write it with scripts/configure_fr3.sh)" >&2; exit 2; }
done
if [[ $DRY == 0 ]]; then   # written by configure, references taught on the robot
  python -m clhbvs_ros.robot_params "$PARAMS" "$CFG/.." || exit 2
fi
P="${NS:+/$NS}"                                   # topic prefix
NSARGS=(); [[ -n "$NS" ]] && NSARGS=(-r "__ns:=/$NS")
CMD_TOPIC=effort_controller/commands; DRYARGS=()
# dry run: the torques are not applied, so a still arm is no stopped robot (robot_frozen_s off)
# (and it arms itself: nothing reaches the robot)
[[ $DRY == 1 ]] && { CMD_TOPIC=clhbvs/dry_run/commands; DRYARGS=(-p robot_frozen_s:=0.0); }

if [[ $ROBOT == panda ]]; then
cat <<EOT
run_robot: Panda (multipanda_ros2) + RealSense, $CONTROLLER-HBVS$([[ $DRY == 1 ]] && echo ", DRY RUN (torques on $P/$CMD_TOPIC, the robot is not commanded)")
Run first, in other shells with the same ROS_DOMAIN_ID=$ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE
(with effort_controller of $CFG/../panda/multipanda_controllers.yaml added to multipanda's franka_bringup/config/controllers.yaml):
  1. ros2 launch franka_bringup franka.launch.py robot_ip:=$ROBOT_IP
  2. ros2 launch realsense2_camera rs_launch.py rgb_camera.color_profile:=640x480x30 enable_depth:=false
EOT
else
cat <<EOT
run_robot: FR3 + RealSense, $CONTROLLER-HBVS$([[ $DRY == 1 ]] && echo ", DRY RUN (torques on $P/$CMD_TOPIC, the robot is not commanded)")
Run first, in other shells with the same ROS_DOMAIN_ID=$ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE:
  1. ros2 launch franka_bringup franka.launch.py robot_type:=fr3 robot_ip:=$ROBOT_IP controllers_yaml:=$CFG/franka_ros2_controllers.yaml${NS:+ namespace:=$NS}
  2. ros2 launch realsense2_camera rs_launch.py rgb_camera.color_profile:=640x480x30 enable_depth:=false${NS:+ camera_namespace:=$NS/camera}
EOT
fi
if [[ $DRY == 0 ]]; then
  echo "This script activates effort_controller itself once servoing could start (it must be loaded, inactive: franka.launch.py with the controllers_yaml above), arms the controller with torque_scale $TORQUE_SCALE, and on Ctrl-C disarms and deactivates it (the robot holds position). Keep the user stop in reach."
fi

# -- franka_ros2 and the camera must be up ---------------------------------------------
python - "$WAIT" "$P/franka/joint_states" "$P/camera/camera/color/image_raw" \
    "$P/camera/camera/color/camera_info" <<'PY' || exit 1
import sys, time
import rclpy
wait = float(sys.argv[1])
topics = sys.argv[2:]
rclpy.init()
node = rclpy.create_node("run_robot_check")
end = time.monotonic() + wait
missing = topics
while time.monotonic() < end:
    missing = [t for t in topics if node.count_publishers(t) == 0]
    if not missing:
        break
    rclpy.spin_once(node, timeout_sec=0.2)
if missing:
    print(f"run_robot: error: no publisher on {', '.join(missing)} after {wait:g} s: start "
          f"franka.launch.py and rs_launch.py first (same ROS_DOMAIN_ID, discovery range and "
          f"namespace)", file=sys.stderr)
    sys.exit(1)
print(f"run_robot: found {', '.join(topics)}")
PY

mkdir -p "$OUT/logs" "$OUT/params"
# the run's parameter files, kept with its bag; keyed /**/<node> so that they also apply to
# the nodes in a namespace (a plain <node>: key matches the node outside any namespace only)
for f in controller_node feature_node homography_node; do
  sed "s|^$f:\$|/**/$f:|" "$PARAMS/$f.yaml" > "$OUT/params/$f.yaml"
done
sed 's|^recorder:$|/**/recorder:|' "$CFG/recorder.yaml" > "$OUT/params/recorder.yaml"
trap stop_nodes EXIT
trap 'echo; echo "run_robot: stopping"; exit 0' INT TERM
TOPICS="['$P/franka/joint_states','$P/joint_states','$P/$CMD_TOPIC','$P/camera/camera/color/camera_info','$P/features/corners','$P/homography/transform','$P/homography/points','$P/clhbvs/e_v','$P/clhbvs/e_omega','$P/clhbvs/x_hat','$P/clhbvs/scalars','$P/clhbvs/reference','$P/controller_node/state','$P/clhbvs/run_state','$P/guard/state']"
start_node "$OUT/logs/feature_node.log" feature_node --ros-args "${NSARGS[@]}" --params-file "$OUT/params/feature_node.yaml"
start_node "$OUT/logs/homography_node.log" homography_node --ros-args "${NSARGS[@]}" --params-file "$OUT/params/homography_node.yaml"
start_node "$OUT/logs/recorder.log" recorder --ros-args "${NSARGS[@]}" --params-file "$OUT/params/recorder.yaml" \
  -p "output:=$OUT/bag" -p "topics:=$TOPICS" -p "subscribe_last:=['']"
start_node "$OUT/logs/controller_node.log" controller_node --ros-args "${NSARGS[@]}" \
  --params-file "$OUT/params/controller_node.yaml" "${KAPPA[@]}" "${DRYARGS[@]}" -p "commands_topic:=$CMD_TOPIC" \
  -p "auto_arm:=$([[ $DRY == 1 ]] && echo true || echo false)" -p "torque_scale:=$TORQUE_SCALE"
echo "run_robot: torque_scale $TORQUE_SCALE (tau_max and the law's output scaled)"
if [[ $DRY == 0 ]]; then   # outside the controller's process: a dead controller -> hold
  start_node "$OUT/logs/guard.log" guard --ros-args "${NSARGS[@]}" -p time_source:=wall
fi
sleep 2
for pid in "${CLHBVS_PIDS[@]}"; do
  kill -0 "$pid" 2>/dev/null || { echo "run_robot: error: a node exited at start (logs in $OUT/logs):" >&2
    tail -n 3 "$OUT"/logs/*.log >&2; exit 1; }
done
if [[ $DRY == 0 ]]; then
  # the sequence in the foreground: Ctrl-C reaches it (the nodes have their own sessions),
  # it disarms and deactivates; then the EXIT trap stops the nodes
  trap '' INT
  code=0
  python -m clhbvs_ros.nodes.sequencer ${NS:+--namespace "$NS"} --wait 120 \
    --events "$OUT/sequence.jsonl" || code=$?
  echo "run_robot: stopping the nodes (sequence exit $code); recorded to $OUT/bag"
  exit "$code"
fi
echo "run_robot: servoing is ready (dry run); recording to $OUT/bag; Ctrl-C stops"
while true; do
  for pid in "${CLHBVS_PIDS[@]}"; do
    kill -0 "$pid" 2>/dev/null || { echo "run_robot: error: a node stopped (logs in $OUT/logs)" >&2
      tail -n 3 "$OUT"/logs/*.log >&2; exit 1; }
  done
  sleep 0.5
done
