#!/usr/bin/env bash
# Teach by showing, in simulation: for every reference joint configuration of a scenario,
# start the bridge holding the arm there, detect the scenario's tag (feature_node with its
# family and id) and let teach_reference average the corners into DIR/reference_<name>.yaml.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() {
  cat <<'EOF'
Usage: bash scripts/teach_references.sh [--scenario FILE] [--out DIR] [--frames N]
  --scenario FILE  scenario YAML (default config/scenarios/paper.yaml)
  --out DIR        where reference_<name>.yaml go (default results/references/<scenario name>;
                   never the package's config/)
  --frames N       images averaged per reference (default 30)
Then: python -m clhbvs_ros.configure FILE --references DIR --out PARAMS_DIR writes the
nodes' parameter files (scripts/demo_sim.sh --scenario FILE does all of it).
EOF
}
SCENARIO="$ROOT/config/scenarios/paper.yaml"; OUT=""; FRAMES=30; POS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --scenario) SCENARIO="${2:?--scenario needs a file}"; shift 2 ;;
    --out) OUT="${2:?--out needs a directory}"; shift 2 ;;
    --frames) FRAMES="${2:?--frames needs a number}"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "teach_references: error: unknown option '$1' (see --help)" >&2; exit 2 ;;
    *) POS+=("$1"); shift ;;             # the positional form: [SCENARIO] [OUT_DIR]
  esac
done
[[ ${#POS[@]} -ge 1 ]] && SCENARIO="${POS[0]}"
[[ ${#POS[@]} -ge 2 ]] && OUT="${POS[1]}"
[[ "$FRAMES" =~ ^[1-9][0-9]*$ ]] || {
  echo "teach_references: error: --frames must be a positive integer, got '$FRAMES'" >&2; exit 2; }
bash "$ROOT/scripts/setup_env.sh" --quiet
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/lib.sh"
SCENARIO="$(realpath "$SCENARIO" 2>/dev/null || echo "$SCENARIO")"
# one validated read of the scenario: name, references, tag family/id/side, joint prefix
if ! info=$(python - "$SCENARIO" <<'EOF'
import sys
from clhbvs_ros.core.scenario import load_scenario, ScenarioError
from clhbvs_ros.configure import model_names
try:
    s = load_scenario(sys.argv[1])
except ScenarioError as exc:
    sys.exit(f"teach_references: error: {exc}")
print(s.name, s.tag_family, s.tag_id, repr(s.tag_side_m), model_names(s.model_path)[0])
print(" ".join(s.references))
b = s.board     # a board: every corner with its id, the normal from the board pose
print("" if b is None else f"board_tag_ids:={list(b.tag_ids)} board_points_m:="
      f"{[round(float(v), 9) for v in b.points_board().ravel()]}".replace(" ", ""))
EOF
); then exit 2; fi
read -r NAME FAMILY TAG_ID SIDE PREFIX <<<"$(head -n 1 <<<"$info")"
POSES="$(sed -n 2p <<<"$info")"
BOARD="$(sed -n 3p <<<"$info")"
FEATURE_BOARD=(); TEACH_BOARD=()
if [[ -n "$BOARD" ]]; then
  read -r B_IDS B_POINTS <<<"${BOARD/board_points_m/ board_points_m}"
  FEATURE_BOARD=(-p "$B_IDS"); TEACH_BOARD=(-p "$B_POINTS")
fi
OUT="${OUT:-$ROOT/results/references/$NAME}"
mkdir -p "$OUT"
OUT="$(realpath "$OUT")"
for cfg in "$ROOT/config" "$ROOT/install/clhbvs_ros/share/clhbvs_ros/config"; do
  if [[ -d "$cfg" && "$OUT" == "$(realpath "$cfg")" ]]; then
    echo "teach_references: error: --out $OUT is the package's config/ (its files are the" \
      "paper's references); teach into a run folder and pass it to clhbvs_ros.configure" >&2
    exit 2
  fi
done
trap stop_nodes EXIT
trap 'echo "teach_references: interrupted" >&2; exit 130' INT TERM
ros_graph_defaults local          # sim only: nothing to reach from other machines
LOGS="$OUT/logs"; mkdir -p "$LOGS"
echo "teach_references: scenario $NAME (tag $FAMILY id $TAG_ID, side $SIDE m) -> $OUT"
for pose in $POSES; do
  start_node "$LOGS/bridge_$pose.log" sim_bridge --ros-args -p "scenario:=$SCENARIO" \
    -p mode:=realtime -p "initial_pose:=$pose" -p "joint_prefix:=$PREFIX"
  start_node "$LOGS/features_$pose.log" feature_node --ros-args -p "tag_family:=$FAMILY" \
    -p "tag_id:=$TAG_ID" "${FEATURE_BOARD[@]}"
  if ! "$CLHBVS_LIB/teach_reference" --ros-args -p "output:=$OUT/reference_$pose.yaml" \
        -p "name:=$pose" -p "tag_side_m:=$SIDE" -p "frames:=$FRAMES" \
        -p "joint_prefix:=$PREFIX" "${TEACH_BOARD[@]}" > "$LOGS/teach_$pose.log" 2>&1; then
    tail -n 5 "$LOGS"/*"_$pose.log" >&2
    echo "teach_references: teaching $pose failed (logs in $LOGS)" >&2
    exit 1
  fi
  grep -o "wrote .*" "$LOGS/teach_$pose.log"
  stop_nodes
done
