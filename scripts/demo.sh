#!/usr/bin/env bash
# The README's main command: bring the venv up to date (scripts/bootstrap.sh), then run the closed-loop demo
# (`afr-bench demo`, scenarios/demo_cycle.yaml). Extra arguments go to `afr-bench demo` (e.g. --out DIR).
# Ctrl-C stops every node.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${AFR_HIL_VENV:-$ROOT/.venv}"
bash "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
# The closed-loop demo: ECE-15 with the vehicle, plant, PID (active) + ecu and NN (standby) controllers, catalyst
# and recorder as separate processes, live swaps PID -> ecu -> NN, the bag in bags/demo_cycle and the report in out/demo/.
# AFR_HIL_SCENARIO=scenarios/demo.yaml runs the plain `afr-bench up` scenario instead (extra args go to `up`).
if [ -n "${AFR_HIL_SCENARIO:-}" ]; then
  exec "$VENV/bin/afr-bench" up "$AFR_HIL_SCENARIO" "$@"
fi
exec "$VENV/bin/afr-bench" demo "$@"
