#!/usr/bin/env bash
# Create .venv (once) with the CPU build of torch pinned first, then trajprep and its test extras.
# Re-installs when pyproject.toml changed since the last set-up (a stamp file in the venv).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${TRAJPREP_VENV:-.venv}
STAMP="$VENV/.trajprep-pyproject.sha256"
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
# An editable install leaves the sources uncompiled (and PYTHONDONTWRITEBYTECODE, where set, keeps
# Python from caching them): compile them as a wheel install would, or every command pays ~0.1 s.
compile_sources() { "$VENV/bin/python" -m compileall -q trajprep labels captions >/dev/null; }
if [ -x "$VENV/bin/python" ] && [ "$(cat "$STAMP" 2>/dev/null)" = "$want" ] \
   && "$VENV/bin/python" -c "import trajprep, torch, pytest" 2>/dev/null; then
  compile_sources
  exit 0
fi
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
# A bare `torch` in a fresh venv pulls a ~5 GB CUDA build; the pinned CPU wheel comes first.
"$VENV/bin/python" -m pip install -q "torch==2.13.0" 2>&1 | grep -v "is ignored" || true
"$VENV/bin/python" -m pip install -q -e ".[test]" 2>&1 | grep -v "is ignored" || true
"$VENV/bin/python" -c "import trajprep, torch, pytest, llvmlite"
compile_sources
echo "$want" > "$STAMP"
