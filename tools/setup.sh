#!/usr/bin/env bash
# Create or reuse the project-local virtual environment from environment.txt and install ymlab into it.
# Usage: tools/setup.sh [python] [venv-dir]
set -euo pipefail
PYTHON="${1:-python3}"
VENV="${2:-.venv}"
cd "$(dirname "$0")/.."
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -r environment.txt
"$VENV/bin/python" -m pip install --quiet --no-deps -e .
"$VENV/bin/python" -m ymlab.vulkan setup
"$VENV/bin/python" -c "import ymlab, torch, torchvision, sapien, wildmeshing; print('ymlab environment ready:', 'torch', torch.__version__, '| sapien', sapien.__version__)"
