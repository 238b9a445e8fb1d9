#!/usr/bin/env bash
# Refreshes the dependency locks from pyproject.toml (every extra), never by hand:
#   requirements/cpu.txt   the CPU build of torch (what scripts/setup.sh installs without a GPU)
#   requirements/cuda.txt  PyPI's CUDA build of torch (with nvidia-smi present)
# Both pin every transitive dependency for CPython 3.11 on x86_64 Linux. Run it after
# changing a dependency in pyproject.toml or to take newer releases, then run the tests
# (bash scripts/test.sh) and commit the locks with the change.
set -euo pipefail
cd "$(dirname "$0")/.."
TORCH_VERSION=2.13.0
UV_VERSION=0.13.15
TOOLS=${REPRDICE_LOCK_TOOLS:-.venv-tools}
PYTHON=${PYTHON:-python3}

if ! [ -x "$TOOLS/bin/uv" ] || [ "$("$TOOLS/bin/uv" --version | cut -d' ' -f2)" != "$UV_VERSION" ]; then
  "$PYTHON" -m venv "$TOOLS"
  "$TOOLS/bin/python" -m pip --disable-pip-version-check install -q "uv==$UV_VERSION" 2>/dev/null
fi
pins=$(mktemp -d)
trap 'rm -rf "$pins"' EXIT
echo "torch==$TORCH_VERSION+cpu" > "$pins/cpu.txt"
echo "torch==$TORCH_VERSION" > "$pins/cuda.txt"

# The CPU wheel of torch is not on PyPI: it comes from the directory pip finds wheels in
# (pip's find-links) where one is configured, else from PyTorch's CPU index.
find_links=$("$PYTHON" -m pip config get global.find-links 2>/dev/null || true)
if [ -n "$find_links" ]; then
  cpu_source=(--find-links "$find_links")
else
  cpu_source=(--extra-index-url https://download.pytorch.org/whl/cpu)
fi
compile() {  # compile LOCK PINS [SOURCE...]
  local lock=$1 pinned=$2; shift 2
  "$TOOLS/bin/uv" pip compile pyproject.toml --all-extras --python-version 3.11 \
    --python-platform x86_64-manylinux_2_28 --constraint "$pinned" --no-annotate \
    --no-emit-find-links --no-emit-index-url --custom-compile-command "bash scripts/lock.sh" \
    --quiet "$@" --output-file "$lock"
}
compile requirements/cpu.txt "$pins/cpu.txt" "${cpu_source[@]}"
compile requirements/cuda.txt "$pins/cuda.txt"
echo "lock: wrote requirements/cpu.txt ($(grep -c '==' requirements/cpu.txt) pins) and requirements/cuda.txt ($(grep -c '==' requirements/cuda.txt) pins)"
