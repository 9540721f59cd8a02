# Shared helpers of the demo scripts (sourced). Starts nodes in the background, stops them
# all on exit (trap), and cleans the Fast DDS shared-memory files they leave behind.
CLHBVS_PIDS=()
CLHBVS_LIB="${CLHBVS_ROOT}/install/clhbvs_ros/lib/clhbvs_ros"

# start_node LOGFILE EXECUTABLE [ARGS...]: run a node in its own process group
start_node() {
  local log="$1"; shift
  local exe="$1"; shift
  setsid "$CLHBVS_LIB/$exe" "$@" >"$log" 2>&1 &
  CLHBVS_PIDS+=("$!")
}

stop_nodes() {
  local pid
  for pid in "${CLHBVS_PIDS[@]}"; do kill -INT -- "-$pid" 2>/dev/null || kill -INT "$pid" 2>/dev/null || true; done
  for _ in $(seq 1 50); do
    local alive=0
    for pid in "${CLHBVS_PIDS[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
    [[ $alive == 0 ]] && break
    sleep 0.1
  done
  for pid in "${CLHBVS_PIDS[@]}"; do kill -KILL -- "-$pid" 2>/dev/null || true; done
  CLHBVS_PIDS=()
  clean_shm
}

# Fast DDS shared-memory files that no running process uses (others are left alone)
clean_shm() {
  python3 "$CLHBVS_ROOT/scripts/clean_shm.py" 2>/dev/null || true
}
