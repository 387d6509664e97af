#!/usr/bin/env bash
# Create or reuse the project-local virtual environment from environment.txt and install ymlab into it.
# Usage: tools/setup.sh [python] [venv-dir]
# environment.txt pins every package, so it is installed with --no-deps: nothing outside the list comes in
# (triton, torch's compiler, is left out on purpose). No pip cache is written: the environment is about
# 5.6 GB (torch's CUDA build and its libraries) and a second copy of the wheels would double that.
set -euo pipefail
PYTHON="${1:-python3}"
VENV="${2:-.venv}"
NEED_GB=7
cd "$(dirname "$0")/.."
if [ ! -f "$VENV/.ymlab-installed" ]; then
    parent="$(dirname "$(realpath -m "$VENV")")"
    while [ ! -d "$parent" ]; do parent="$(dirname "$parent")"; done  # the nearest folder that exists
    free_kb="$(df -Pk "$parent" 2>/dev/null | awk 'NR==2 {print $4}' || true)"
    if [ -n "$free_kb" ] && [ "$free_kb" -lt $((NEED_GB * 1024 * 1024)) ]; then
        echo "ymlab setup: warning: $((free_kb / 1024)) MB free under $parent; the environment needs about ${NEED_GB} GB" \
             "(torch's CUDA build). The install below may stop with 'No space left on device'." >&2
    fi
fi
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --no-cache-dir)
"${PIP[@]}" install --quiet --upgrade pip
"${PIP[@]}" install --quiet --no-deps -r environment.txt
"${PIP[@]}" install --quiet --no-deps -e .
"$VENV/bin/python" -m ymlab.vulkan setup
"$VENV/bin/python" -c "import ymlab, torch, torchvision, sapien, wildmeshing; print('ymlab environment ready:', 'torch', torch.__version__, '| sapien', sapien.__version__)"
