#!/usr/bin/env bash
# Create .venv (once) with the CPU build of torch pinned first, then trajprep and its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${TRAJPREP_VENV:-.venv}
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import trajprep, torch, pytest" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  # A bare `torch` in a fresh venv pulls a ~5 GB CUDA build; the pinned CPU wheel comes first.
  "$VENV/bin/python" -m pip install -q "torch==2.13.0" 2>&1 | grep -v "is ignored" || true
  "$VENV/bin/python" -m pip install -q -e ".[test]" 2>&1 | grep -v "is ignored" || true
  "$VENV/bin/python" -c "import trajprep, torch, pytest" 
fi
