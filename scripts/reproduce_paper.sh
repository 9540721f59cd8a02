#!/usr/bin/env bash
# The paper's simulation study (Fig. 5) offline: CL-HBVS and Ad-HBVS on the MuJoCo Panda,
# schedule {0}->{1}->{2}->{3}->{2}, 100 s, 30 Hz camera. Bootstraps a fresh machine first.
# Usage: bash scripts/reproduce_paper.sh [OUT_DIR] [extra simulate arguments]
# Leaves OUT_DIR (default results/paper) with metrics.json and fig5.png.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:-$ROOT/results/paper}"
shift || true
bash "$ROOT/scripts/setup_env.sh"
# shellcheck disable=SC1091
source "$ROOT/.venv/env.sh"
mkdir -p "$OUT"
python -m clhbvs_ros.simulate --scenario "$ROOT/config/scenarios/paper.yaml" \
  --controller both --duration 100 --metrics "$OUT/metrics.json" --plot "$OUT/fig5.png" "$@"
echo "results: $OUT/metrics.json  $OUT/fig5.png"
