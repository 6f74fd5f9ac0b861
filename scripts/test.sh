#!/usr/bin/env bash
# Run the test suite (linting included) with pytest.
#
#   scripts/test.sh [PYTEST_ARGS...]           the whole suite; sets up what is missing first
#                                              (scripts/setup.sh); what .ci/run runs
#   scripts/test.sh --quick [PYTEST_ARGS...]   the pure tests only, in under a minute on 2 cores:
#                                              no ROS nodes, DDS, node processes or Ray, nothing
#                                              slow; the learner's golden test always in
#
# --quick selects by marker (pyproject.toml): it leaves out the tests marked ros, processes,
# slow or faults and keeps the one marked golden, so a new test without a marker is in it.
# It runs scripts/setup.sh only when the workspace was never built: after a change to a
# message, service or action, run scripts/setup.sh (or the whole suite) once.
#
# Extra arguments go to pytest, e.g.  scripts/test.sh -k babble -x
#                                     scripts/test.sh --quick --durations=10
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
QUICK_MARKERS="not (ros or processes or slow or faults) or golden"
quick=0
if [ "${1:-}" = "--quick" ]; then
  quick=1
  shift
fi
if [ "$quick" = 0 ] || [ ! -x "$REPO/.venv/bin/python" ] || [ ! -f "$REPO/install/setup.bash" ]; then
  "$REPO/scripts/setup.sh"
fi
set +u
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"
set -u
cd "$REPO"
if [ "$quick" = 1 ]; then
  exec python -m pytest -m "$QUICK_MARKERS" "$@"
fi
exec python -m pytest "$@"
