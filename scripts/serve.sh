#!/usr/bin/env bash
# Set up (idempotent) and open the studio on point-mass with the infinity target: http://127.0.0.1:8080
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec smm-studio serve "$@"
