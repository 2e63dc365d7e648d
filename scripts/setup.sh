#!/usr/bin/env bash
# Install forceu-twin into a virtual environment (default .venv) from the project's own files.
# torch is pinned and installed first: an unpinned torch pulls a multi-GB CUDA build (docs/design.md, "Installing").
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${FORCEU_VENV:-.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q "torch==2.13.0"
"$VENV/bin/python" -m pip install -q -e ".[test]"
# openpi-client declares numpy<2 but works with numpy 2.x: its real client is a test peer
# (docs/design.md, "The openpi websocket protocol")
"$VENV/bin/python" -m pip install -q --no-deps "openpi-client==0.1.2"
echo "forceu-twin installed in $VENV"
