#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite. Exit 5 (no tests collected) counts as failure.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
set +e
python -m pytest -q --timeout=900 "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
    echo "pytest collected no tests: failing" >&2
    exit 1
fi
exit "$status"
