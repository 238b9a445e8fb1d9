#!/usr/bin/env bash
# The test command: set up with the test, dashboard and cluster extras (and Debian's chromium
# for the real-browser test, postgresql for the cluster tests' database), then run pytest:
# the fast suite by default; pass pytest arguments, e.g. `-m slow`, to choose others.
set -euo pipefail
cd "$(dirname "$0")/.."
REPRDICE_EXTRAS=${REPRDICE_EXTRAS:-dev,app,cluster} REPRDICE_APT="${REPRDICE_APT:-chromium postgresql}" bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
# One torch thread: two threads collapse when another process holds the other core.
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
exec .venv/bin/python -m pytest -q "$@"
