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
# --tf4: also a small second environment with transformers 4.57.x for the trainer-path tests
# (tests/test_trainer.py): its own transformers, tokenizers, huggingface-hub and datasets, everything
# else (torch, numpy, trajprep itself) seen through the main venv's site-packages.
setup_tf4() {
  local TF4=${TRAJPREP_TF4_VENV:-.venv-tf4}
  if [ -x "$TF4/bin/python" ] && "$TF4/bin/python" -c "import transformers, datasets, torch, trajprep; assert transformers.__version__.startswith('4.57.')" 2>/dev/null; then
    return 0
  fi
  rm -rf "$TF4"
  "$VENV/bin/python" -m venv "$TF4"
  local base own
  base=$("$VENV/bin/python" -c "import site; print(site.getsitepackages()[0])")
  own=$("$TF4/bin/python" -c "import site; print(site.getsitepackages()[0])")
  echo "import site; site.addsitedir('$base')" > "$own/zz_trajprep_base.pth"
  "$TF4/bin/python" -m pip install -q "transformers==4.57.6" "datasets>=3,<4.1" 2>&1 | grep -v -e "is ignored" -e "dependency resolver" -e "requires" -e "incompatible" || true
  "$TF4/bin/python" -c "import transformers, datasets, torch, trajprep; assert transformers.__version__.startswith('4.57.')"
}
WANT_TF4=0
[ "${1:-}" = "--tf4" ] && WANT_TF4=1
if [ -x "$VENV/bin/python" ] && [ "$(cat "$STAMP" 2>/dev/null)" = "$want" ] \
   && "$VENV/bin/python" -c "import trajprep, torch, pytest" 2>/dev/null; then
  compile_sources
  [ "$WANT_TF4" = 1 ] && setup_tf4
  exit 0
fi
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
# A bare `torch` in a fresh venv pulls a ~5 GB CUDA build; the pinned CPU wheel comes first.
"$VENV/bin/python" -m pip install -q "torch==2.13.0" 2>&1 | grep -v "is ignored" || true
"$VENV/bin/python" -m pip install -q -e ".[test]" 2>&1 | grep -v "is ignored" || true
"$VENV/bin/python" -c "import trajprep, torch, pytest, llvmlite"
compile_sources
echo "$want" > "$STAMP"
[ "$WANT_TF4" = 1 ] && setup_tf4
exit 0
