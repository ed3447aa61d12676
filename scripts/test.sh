#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite on the real data in ../shared/datasets
# (or $TRAJPREP_DATA).
set -euo pipefail
cd "$(dirname "$0")/.."
# --tf4: the second environment (transformers 4.57.x) the trainer-path tests also run in;
# TRAJPREP_NO_TF4=1 skips building it (those tests then skip, except under CI where they fail).
if [ "${TRAJPREP_NO_TF4:-0}" = 1 ]; then bash scripts/setup.sh; else bash scripts/setup.sh --tf4; fi
VENV=${TRAJPREP_VENV:-.venv}
exec "$VENV/bin/python" -m pytest -q "$@"
