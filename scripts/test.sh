#!/usr/bin/env bash
# The README's test command: set-up (idempotent) then the whole test suite, rendering tests included.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
export LP_NUM_THREADS="${LP_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
.venv/bin/ruff check vista_mani tests benchmarks
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
