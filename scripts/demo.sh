#!/usr/bin/env bash
# The README's main command: bring the venv up to date (scripts/bootstrap.sh), then bring up the demo scenario
# (scenarios/demo.yaml: engine plant + stoichiometric injector under a scripted throttle/load profile).
# Extra arguments go to `afr-bench up`, e.g. `bash scripts/demo.sh --duration 20`. Ctrl-C stops every node.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${AFR_HIL_VENV:-$ROOT/.venv}"
bash "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
exec "$VENV/bin/afr-bench" up "${AFR_HIL_SCENARIO:-scenarios/demo.yaml}" "$@"
