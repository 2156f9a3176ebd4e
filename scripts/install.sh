#!/usr/bin/env bash
# Install smm-studio and its dev tools into the current Python. torch goes first and pinned to the CPU build:
# any looser requirement would pull a multi-GB CUDA wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q --disable-pip-version-check "torch==2.13.0"
python -m pip install -q --disable-pip-version-check -e ".[dev,sweep,docs,export]"
# Build the C++ SAC kernels now (once per machine; ~10-30 s) rather than in the first training process. Without a
# C++ compiler this warns and training uses the slower torch path.
python -c "from smm_studio.fmax.kernels import kernels_available; kernels_available()"
