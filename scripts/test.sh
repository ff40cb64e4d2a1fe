#!/usr/bin/env bash
# The README's test command: bring the venv up to date (scripts/bootstrap.sh), then run the whole pytest suite
# (including slow and DDS tests; CI runs exactly this) on 2 pytest-xdist workers, a test module to a worker
# (--dist loadscope: a module's shared bench stays in one process; each DDS test holds its own ROS domain).
# AFR_HIL_TEST_WORKERS sets the number (0 = in this process). Extra arguments go to pytest, e.g.
#   bash scripts/test.sh -m "not slow"        bash scripts/test.sh test/infra -k echo
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${AFR_HIL_VENV:-$ROOT/.venv}"
bash "$ROOT/scripts/bootstrap.sh"

cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # tests never leave this host
export PYTHONUNBUFFERED=1
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE              # the venv's interpreter sets it together with LD_LIBRARY_PATH
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(test/)
set +e
workers="${AFR_HIL_TEST_WORKERS:-2}"
xdist=()
[ "$workers" = 0 ] || xdist=(-n "$workers" --dist loadscope)
"$VENV/bin/python" -m pytest -raR --durations=15 --timeout=900 ${xdist[@]+"${xdist[@]}"} "${args[@]}"
rc=$?
set -e
case $rc in
  0) echo "[test] all tests passed" ;;
  5) echo "[test] FAILED: pytest collected no tests (exit 5) — a test run that tests nothing is not a pass" >&2 ;;
  *) echo "[test] FAILED: pytest exit code $rc" >&2 ;;
esac
exit $rc
