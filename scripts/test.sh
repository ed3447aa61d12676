#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite on the real data in ../shared/datasets
# (or $TRAJPREP_DATA).
set -euo pipefail
cd "$(dirname "$0")/.."
# --tf4: the second environment (transformers 4.57.x) the trainer-path tests also run in;
# TRAJPREP_NO_TF4=1 skips building it (those tests then skip, except under CI where they fail).
if [ "${TRAJPREP_NO_TF4:-0}" = 1 ]; then bash scripts/setup.sh; else bash scripts/setup.sh --tf4; fi
VENV=${TRAJPREP_VENV:-.venv}
# Two pytest workers (pytest-xdist), one test file each at a time (--dist loadfile: a module's
# fixtures — a served model, a Dask cluster, exported files — are built once): most tests wait on a
# subprocess, a server or the disk part of the time, so two at once take ~7.5 min here instead of
# ~14. TRAJPREP_TEST_WORKERS=0 runs them in this one process.
exec "$VENV/bin/python" -m pytest -q -n "${TRAJPREP_TEST_WORKERS:-2}" --dist loadfile "$@"
