#!/usr/bin/env bash
# The simulated CL-HBVS demo through ROS 2: sim_bridge (MuJoCo Panda), feature_node,
# homography_node, controller_node and the recorder, each its own process, on a scenario's
# schedule (the paper's: {0}->{1}->{2}->{3}->{2}, 25 s each). Lockstep by default
# (deterministic, as fast as the machine allows); --realtime paces to the wall clock.
# Every node's parameters come from one scenario file (python -m clhbvs_ros.configure).
# Bootstraps a fresh machine.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() {
  cat <<'EOF'
Usage: bash scripts/demo_sim.sh [--scenario FILE] [--controller cl|ad] [--duration S]
                                [--out DIR] [--realtime] [--network] [--plant ideal|realistic]
                                [--learning-law L] [--gains FILE] [--occlude ID:T0:DURATION ...]
                                [--camera ideal|realistic]
  --scenario FILE   a scenario YAML (config/scenarios/*.yaml): its references are taught in
                    simulation into DIR/references, the nodes' parameter files written from
                    it into DIR/params, its schedule run. Default: the paper's scenario with
                    the package's taught references.
  --controller C    cl (CL-HBVS, the scenario's kappa) or ad (Ad-HBVS, kappa = 0); default cl
  --duration S      sim seconds (default: the scenario's whole schedule, 100 s for the paper)
  --out DIR         run folder (default results/demo_<controller>, or
                    results/<scenario name>_<controller> with --scenario)
  --realtime        pace to the wall clock (default: lockstep)
  --plant NAME      the bridge's plant (the scenario's plant: section, docs/scenarios.md):
                    ideal (the paper's, default) or realistic (rotor inertia, Gaz friction,
                    encoder noise, camera latency 60 +- 10 ms); in lockstep the controller
                    applies each frame at capture + latency + jitter (deterministic); with
                    realistic the controller compensates the friction (Gaz model)
  --robot fr3       the FR3 under franka_ros2: exactly the parameter files of a real FR3 +
                    RealSense run (config/fr3/, scenario config/scenarios/fr3.yaml), against
                    the bridge's franka_ros2 profile (default: panda, the paper's set-up)
  --learning-law L  paper (eq. 30, default) or ie_hold (docs/design.md)
  --first-run       with --robot fr3: run_robot.sh's sequence against the bridge (the
                    controller starts disarmed, effort_controller inactive; guard_node
                    watches; activate, arm, and at --duration the Ctrl-C: disarm,
                    deactivate, the robot holds); writes DIR/safety.json from what the
                    bridge applied (python -m clhbvs_ros.safety)
  --torque-scale S  with --first-run: the controller's torque_scale (default 0.3)
  --kill-controller-at S   with --first-run: SIGKILL controller_node at sim time S (the
                    guard must deactivate effort_controller)
  --gains FILE      gains.yaml of python -m clhbvs_ros.tune: the controller runs these gains
                    and switch ramp instead of the scenario's (docs/tuning.md)
  --occlude ID:T0:D hide tag ID (a tag id, or Q_TAG: the tag that holds Q) from sim time T0
                    for D seconds in the bridge's images (repeatable; on top of the
                    scenario's occlusions: section, docs/scenarios.md#occlusions)
  --camera NAME     the bridge's camera model (core.camera_model, docs/scenarios.md): ideal
                    (the paper's pinhole) or realistic (Brown-Conrady distortion published in
                    CameraInfo D and undistorted by feature_node, sensor noise, 10 ms motion
                    blur), or one of the scenario's camera.models; default: its camera.model
  --network         let other machines reach the nodes (ROS_AUTOMATIC_DISCOVERY_RANGE=
                    SUBNET); default LOCALHOST, on a private ROS_DOMAIN_ID (docs/security.md)
Leaves DIR with bag/, fig5.png, run.csv, table.md (Table II analog from the run's own
ground truth), params/, logs/ (and references/ with --scenario).
EOF
}
die() { echo "demo_sim: error: $*" >&2; exit 2; }
SCENARIO=""; CONTROLLER=cl; DURATION=""; OUT=""; MODE=lockstep; ROBOT=panda; GRAPH=local
PLANT=ideal
LAW=paper
FIRST_RUN=0; TORQUE_SCALE=0.3; KILL_AT=""
GAINS=""
OCCLUDE=()
CAMERA=""
# Options: one case each; a new option sets a variable here and is used below.
while [[ $# -gt 0 ]]; do
  case "$1" in
    --scenario) SCENARIO="${2:-}"; [[ -n "$SCENARIO" ]] || die "--scenario needs a file"
      shift 2 ;;
    --controller) CONTROLLER="${2:-}"; shift 2 ;;
    --duration) DURATION="${2:-}"; shift 2 ;;
    --out) OUT="${2:-}"; shift 2 ;;
    --realtime) MODE=realtime; shift ;;
    --robot) ROBOT="${2:-}"; shift 2 ;;
    --network) GRAPH=network; shift ;;
    --plant) PLANT="${2:-}"; [[ -n "$PLANT" ]] || die "--plant needs a name"; shift 2 ;;
    --learning-law) LAW="${2:-}"; shift 2 ;;
    --first-run) FIRST_RUN=1; shift ;;
    --torque-scale) TORQUE_SCALE="${2:-}"; shift 2 ;;
    --kill-controller-at) KILL_AT="${2:-}"; shift 2 ;;
    --gains) GAINS="${2:-}"; [[ -n "$GAINS" ]] || die "--gains needs a file"; shift 2 ;;
    --occlude) [[ "${2:-}" =~ ^[A-Za-z0-9_]+:[0-9.]+:[0-9.]+$ ]] ||
        die "--occlude must be ID:T0:DURATION (e.g. Q_TAG:8:2), got '${2:-}'"
      OCCLUDE+=("'$2'"); shift 2 ;;
    --camera) CAMERA="${2:-}"; [[ -n "$CAMERA" ]] || die "--camera needs a name"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown option '$1' (see --help)" ;;
  esac
done
case "$CONTROLLER" in cl|ad) ;; *) die "--controller must be cl or ad, got '$CONTROLLER'" ;; esac
case "$LAW" in paper|ie_hold) ;; *) die "--learning-law must be paper or ie_hold, got '$LAW'" ;; esac
if [[ -n "$DURATION" ]]; then
  [[ "$DURATION" =~ ^[0-9]+([.][0-9]+)?$ ]] && [[ ! "$DURATION" =~ ^0*([.]0*)?$ ]] ||
    die "--duration must be a positive number of seconds, got '$DURATION'"
fi
case "$ROBOT" in panda|fr3) ;; *) die "--robot must be panda or fr3, got '$ROBOT'" ;; esac
if [[ $FIRST_RUN == 1 ]]; then
  [[ $ROBOT == fr3 ]] || die "--first-run needs --robot fr3 (the franka_ros2 profile)"
  [[ "$TORQUE_SCALE" =~ ^[0-9]*[.]?[0-9]+$ ]] && python3 -c "import sys; s = float(sys.argv[1]); sys.exit(not 0 < s <= 1)" "$TORQUE_SCALE" ||
    die "--torque-scale must be in (0, 1], got '$TORQUE_SCALE'"
  [[ -z "$KILL_AT" || "$KILL_AT" =~ ^[0-9]+([.][0-9]+)?$ ]] ||
    die "--kill-controller-at must be a sim time in seconds, got '$KILL_AT'"
else
  [[ -z "$KILL_AT" ]] || die "--kill-controller-at needs --first-run"
fi
[[ $ROBOT == fr3 && -n "$SCENARIO" ]] && die "--robot fr3 runs config/fr3/ (scenario \
config/scenarios/fr3.yaml); for another FR3 scene write its files with scripts/configure_fr3.sh"
if [[ -n "$GAINS" ]]; then
  [[ -f "$GAINS" ]] || die "--gains: no such file '$GAINS'"
  GAINS="$(realpath "$GAINS")"
  [[ $ROBOT == fr3 ]] && die "--gains: --robot fr3 runs the shipped config/fr3/ files"
fi
if [[ -n "$SCENARIO" ]]; then
  [[ -f "$SCENARIO" ]] || die "--scenario: no such file '$SCENARIO'"
  SCENARIO="$(realpath "$SCENARIO")"
fi
bash "$ROOT/scripts/setup_env.sh"
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/lib.sh"
CFG="$ROOT/install/clhbvs_ros/share/clhbvs_ros/config"
TEACH=1
if [[ -z "$SCENARIO" ]]; then SCENARIO="$CFG/scenarios/paper.yaml"; TEACH=0; fi
[[ $ROBOT == fr3 ]] && SCENARIO="$CFG/scenarios/fr3.yaml"
# one validated read of the scenario: name and schedule length
info=$(python -c "
import sys
from clhbvs_ros.core.scenario import load_scenario, ScenarioError
try:
    s = load_scenario(sys.argv[1])
    p = s.plant(sys.argv[2])
    c = s.camera(sys.argv[3] or None)
except ScenarioError as exc:
    sys.exit(f'demo_sim: error: {exc}')
print(s.name, s.switch_period_s * len(s.sequence),
      p.camera_latency_s + p.camera_latency_jitter_s, c.name,
      str(p.compensations()['friction_compensation']).lower())" "$SCENARIO" "$PLANT" "$CAMERA") || exit 2
read -r NAME SCHEDULE_S PLANT_LATENCY_S CAMERA PLANT_FRICTION_COMP <<<"$info"
DURATION="${DURATION:-$SCHEDULE_S}"
if [[ -z "$OUT" ]]; then
  if [[ $TEACH == 1 || $ROBOT == fr3 ]]; then OUT="$ROOT/results/${NAME}_$CONTROLLER"; else OUT="$ROOT/results/demo_$CONTROLLER"; fi
fi
mkdir -p "$OUT/logs"; OUT="$(realpath "$OUT")"
rm -rf "$OUT/bag" "$OUT/safety.json" "$OUT/sequence.jsonl" "$OUT/applied.npz"
trap stop_nodes EXIT
trap 'echo; echo "demo_sim: interrupted, stopping"; exit 130' INT TERM
ros_graph_defaults "$GRAPH"
# -- references and parameter files, all from the one scenario file -----------------------
REFS="$CFG"
if [[ $TEACH == 1 ]]; then
  REFS="$OUT/references"
  bash "$ROOT/scripts/teach_references.sh" --scenario "$SCENARIO" --out "$REFS"
fi
PARAMS="$OUT/params"
if [[ $ROBOT == fr3 ]]; then
  PARAMS="$CFG/fr3"      # the real robot's files, as shipped (written by scripts/configure_fr3.sh)
else
  GAINS_ARGS=(); [[ -n "$GAINS" ]] && GAINS_ARGS=(--gains "$GAINS")
  python -m clhbvs_ros.configure "$SCENARIO" --references "$REFS" --out "$PARAMS" \
    "${GAINS_ARGS[@]}" >/dev/null
fi
# the switch ramp: the demo's 0.5 s, or the tuned gains' own
RAMP=0.5
if [[ -n "$GAINS" ]]; then
  RAMP=$(python -c "
import sys
from clhbvs_ros.configure import read_gains, ConfigureError
try:
    print(float(read_gains(sys.argv[1]).get('switch_ramp_s', 0.5)))
except ConfigureError as exc:
    sys.exit(f'demo_sim: error: {exc}')" "$GAINS") || exit 2
fi
# -- run-mode settings on top of the parameter files ---------------------------------------
KAPPA=(); [[ $CONTROLLER == ad ]] && KAPPA=(-p kappa:=0.0)
# a plant with friction (the realistic one: Gaz 2019): the controller compensates it with
# that model (friction_compensation, docs/design.md), as it would on a real Panda/FR3 -
# what the plant calls for, core.plant.Plant.compensations (latency compensation stays on:
# through ROS every frame arrives after its capture)
FRICTION=(); [[ $PLANT_FRICTION_COMP == true ]] && FRICTION=(-p friction_compensation:=true)
DELAY=0.01; [[ $MODE == realtime ]] && DELAY=0.0
# lockstep: the joint-state stream pauses while the bridge waits (renders, the controller's
# vision wait) - not a silent robot; the bridge itself waits up to 10 s for a command
SILENCE=(); [[ $MODE == lockstep ]] && SILENCE=(-p robot_silence_s:=10.0)
# lockstep with a camera latency: each frame is applied at capture + the latency's maximum
# (+ 2 ms: the frame is published at the first step after it is due), so the run stays
# deterministic; realtime: as it comes
if [[ $MODE == lockstep ]] && python -c "import sys; sys.exit(not float('$PLANT_LATENCY_S') > 0)"; then
  DELAY=$(python -c "print(round(float('$PLANT_LATENCY_S') + 0.002, 6))")
fi
# realtime: commands arrive a few ms late (two processes on shared cores); the paper's plant
# has no motor inertia, and its K_d damping on the 0.0067 kg m^2 wrist is unstable with >= 2 ms
# of command delay (measured). A real Panda's rotor inertia (0.1 kg m^2, MuJoCo Menagerie's
# value) makes it stable up to at least 8 ms; lockstep keeps the paper's plant.
# lockstep waits are free (sim time stands still): the controller waits up to 30 s for a
# frame's measurement, the bridge up to 60 s for a command, so that every joint state is
# answered by the controller whatever the load (a wall-clock timeout that fires decides the
# run: beside three busy loops on 2 cores a frame's trip through a cold pipeline took
# seconds; the bridge's 1 s timeout once fired on the very first frame)
# the pipeline needs only grey and nothing records images: the bridge renders mono8 (the
# grey feature_node would compute from rgb8, cv2's BT.601: the same corners, a third of the
# bytes); --robot fr3 keeps the RealSense's rgb8
ENCODING=(-p image_encoding:=mono8); [[ $ROBOT == fr3 ]] && ENCODING=()
# realtime: feature_node detects in a window around the last tag (0.7x the detection time,
# corners within 3e-4 px of the whole image's); lockstep searches every whole frame, so that
# its table stays the paper reproduction's to the digit (also with --robot fr3, whose
# parameter files, made for the real camera, have the window on)
WINDOW=(-p detection_window:=false); [[ $MODE == realtime ]] && WINDOW=(-p detection_window:=true)
ARMATURE="[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"
[[ $MODE == realtime ]] && ARMATURE="[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]"
TOPICS="['/joint_states','/effort_controller/commands','/camera/color/camera_info','/features/corners','/homography/transform','/homography/points','/homography/used_points','/clhbvs/e_v','/clhbvs/e_omega','/clhbvs/x_hat','/clhbvs/calibration_health','/clhbvs/scalars','/clhbvs/reference','/clhbvs/scene/corners','/clhbvs/scene/plane_normal','/clhbvs/scene/plane_offset','/clhbvs/markers','/ground_truth/camera_pose','/ground_truth/tag_corners','/ground_truth/scenario','/clock']"
OCCLUSIONS=()
if [[ ${#OCCLUDE[@]} -gt 0 ]]; then
  OCCLUSIONS=(-p "occlusions:=[$(IFS=,; echo "${OCCLUDE[*]}")]")
fi
RECORDER_ARGS=()
if [[ $ROBOT == fr3 ]]; then   # franka_ros2's and realsense2_camera's names (config/fr3/recorder.yaml)
  RECORDER_ARGS=(--params-file "$PARAMS/recorder.yaml")
  TOPICS="['/franka/joint_states','/joint_states','/effort_controller/commands','/camera/camera/color/camera_info','/features/corners','/homography/transform','/homography/points','/homography/used_points','/clhbvs/e_v','/clhbvs/e_omega','/clhbvs/x_hat','/clhbvs/calibration_health','/clhbvs/scalars','/clhbvs/reference','/clhbvs/scene/corners','/clhbvs/scene/plane_normal','/clhbvs/scene/plane_offset','/clhbvs/markers','/ground_truth/camera_pose','/ground_truth/tag_corners','/ground_truth/scenario','/clock']"
fi
# --robot fr3: the effort controller is inactive at start (the bridge's franka_ros2
# profile); --first-run runs run_robot.sh's sequence (clhbvs_ros.nodes.sequencer), else the
# controller arms itself and effort_controller is active from the start
ARMING=(); BRIDGE_FR3=(); RECORD_STOP=""
if [[ $ROBOT == fr3 && $FIRST_RUN == 1 ]]; then
  ARMING=(-p auto_arm:=false -p "torque_scale:=$TORQUE_SCALE")
  BRIDGE_FR3=(-p "applied_log:=$OUT/applied.npz")
  TOPICS="${TOPICS%]},'/controller_node/state','/clhbvs/run_state','/guard/state']"
  RECORD_STOP=$(python -c "print(float('$DURATION') + 1.5)")   # 1 s after the stop, and more
elif [[ $ROBOT == fr3 ]]; then
  ARMING=(-p auto_arm:=true); BRIDGE_FR3=(-p effort_controller_active:=true)
fi
start=$(date +%s.%N)
echo "demo_sim: $CONTROLLER-HBVS on $ROBOT ($PLANT plant, $CAMERA camera), scenario $NAME, $DURATION s sim, $MODE, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery $ROS_AUTOMATIC_DISCOVERY_RANGE -> $OUT"
start_node "$OUT/logs/feature_node.log" feature_node --ros-args --params-file "$PARAMS/feature_node.yaml" \
  "${WINDOW[@]}"
start_node "$OUT/logs/homography_node.log" homography_node --ros-args --params-file "$PARAMS/homography_node.yaml"
start_node "$OUT/logs/controller_node.log" controller_node --ros-args --params-file "$PARAMS/controller_node.yaml" \
  "${KAPPA[@]}" "${SILENCE[@]}" "${FRICTION[@]}" -p "vision_delay_s:=$DELAY" -p "switch_ramp_s:=$RAMP" \
  -p "learning_law:=$LAW" -p publish_markers:=true \
  -p vision_wait_timeout_s:=30.0 "${ARMING[@]}"
CONTROLLER_PID="${CLHBVS_PIDS[-1]}"
if [[ $FIRST_RUN == 1 ]]; then
  # robot time in lockstep (sim time stands still while the bridge waits), wall in realtime
  GUARD_TIME=robot; [[ $MODE == realtime ]] && GUARD_TIME=wall
  start_node "$OUT/logs/guard.log" guard --ros-args -p "time_source:=$GUARD_TIME"
  echo "demo_sim: first run: torque_scale $TORQUE_SCALE, guard on $GUARD_TIME time${KILL_AT:+, SIGKILL of controller_node at $KILL_AT s}"
fi
# lockstep waits this long for a command before it steps on without one (in real time on
# the franka_ros2 profile, as franka_hardware does): long enough that no load decides a run,
# short where the demo kills the controller on purpose (the guard then acts on robot time)
LOCKSTEP_TIMEOUT=60.0; [[ -n "$KILL_AT" ]] && LOCKSTEP_TIMEOUT=10.0
start_node "$OUT/logs/sim_bridge.log" sim_bridge --ros-args --params-file "$PARAMS/sim_bridge.yaml" \
  -p "mode:=$MODE" -p wait_for_subscribers:=2 -p wait_in_realtime:=true "${ENCODING[@]}" \
  -p "joint_armature:=$ARMATURE" -p "lockstep_timeout_s:=$LOCKSTEP_TIMEOUT" -p "plant:=$PLANT" \
  -p "wait_for_publishers:=['/homography/points','/features/corners','/clhbvs/scalars']" \
  -p "camera_model:=$CAMERA" "${BRIDGE_FR3[@]}" "${OCCLUSIONS[@]}"
SEQ_PID=""
if [[ $FIRST_RUN == 1 ]]; then
  KILL=(); [[ -n "$KILL_AT" ]] && KILL=(--kill-controller-at "$KILL_AT" --controller-pid "$CONTROLLER_PID")
  python -m clhbvs_ros.nodes.sequencer --wait 600 --events "$OUT/sequence.jsonl" \
    --stop-at-sim-time "$DURATION" "${KILL[@]}" >"$OUT/logs/sequence.log" 2>&1 &
  SEQ_PID=$!
fi
STOP=$(python -c "print(float('${RECORD_STOP:-$DURATION}'))")
node_cmd recorder
if ! "${CLHBVS_CMD[@]}" --ros-args "${RECORDER_ARGS[@]}" -p "output:=$OUT/bag" -p "topics:=$TOPICS" \
    -p "stop_at_sim_time_s:=$STOP" 2>"$OUT/logs/recorder.log" | tee "$OUT/logs/recorder_progress.log" \
    | while IFS= read -r line; do if [[ -t 1 ]]; then printf '\r%s' "$line"; else echo "$line"; fi; done; then
  echo; tail -n 5 "$OUT/logs/recorder.log" >&2
  echo "demo_sim: error: the recorder failed (logs in $OUT/logs)" >&2
  exit 1
fi
echo
SEQ_CODE=0
if [[ -n "$SEQ_PID" ]]; then
  for _ in $(seq 1 100); do kill -0 "$SEQ_PID" 2>/dev/null || break; sleep 0.1; done
  kill -INT "$SEQ_PID" 2>/dev/null || true
  wait "$SEQ_PID" || SEQ_CODE=$?
  cat "$OUT/logs/sequence.log"
fi
stop_nodes
if [[ $FIRST_RUN == 1 ]]; then
  grep -h "guard:" "$OUT/logs/guard.log" | tail -n 3 || true
  expected=0; [[ -n "$KILL_AT" ]] && expected=3          # 3: the guard tripped
  [[ $SEQ_CODE == "$expected" ]] || echo "demo_sim: error: the sequence exited $SEQ_CODE (expected $expected; logs in $OUT/logs)" >&2
  python -m clhbvs_ros.safety --applied "$OUT/applied.npz" --events "$OUT/sequence.jsonl" \
    --bag "$OUT/bag" --out "$OUT/safety.json"
fi
wall=$(python -c "import time, sys; print(f'{time.time() - float(sys.argv[1]):.1f}')" "$start")
label=$([[ $CONTROLLER == cl ]] && echo CL-HBVS || echo Ad-HBVS)
python -m clhbvs_ros.bag_plot "$OUT/bag" --labels "$label" --png "$OUT/fig5.png" \
  --csv "$OUT/run.csv" --table "$OUT/table.md"
rtf=$(python -c "print(f'{float(\"$DURATION\") / float(\"$wall\"):.2f}')")
echo "demo_sim: wall time $wall s for $DURATION s of sim time (real-time factor $rtf)"
SAFETY=""; [[ $FIRST_RUN == 1 ]] && SAFETY=" $OUT/safety.json"
echo "results: $OUT/fig5.png $OUT/run.csv $OUT/table.md $OUT/bag$SAFETY"
[[ $FIRST_RUN == 1 && $SEQ_CODE != "$expected" ]] && exit 1
true
