#!/usr/bin/env bash
# Set up what is missing, then run the whole test suite (linting included) with pytest.
# Extra arguments go to pytest, e.g.  scripts/test.sh -k babble -x
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$REPO/scripts/setup.sh"
set +u
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh"
set -u
cd "$REPO"
exec python -m pytest "$@"
