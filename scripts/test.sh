#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite on the real data in ../shared/datasets
# (or $TRAJPREP_DATA).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
VENV=${TRAJPREP_VENV:-.venv}
exec "$VENV/bin/python" -m pytest -q "$@"
