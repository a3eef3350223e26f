#!/usr/bin/env bash
# The whole check: lint, types, then the test suite. Used by CI and the README.
set -euo pipefail
cd "$(dirname "$0")/.."
py=.venv/bin/python
"$py" -m ruff check huskyloc drivers tests tools
"$py" -m mypy
exec "$py" -m pytest "$@"
