#!/usr/bin/env bash
# Install everything the tests need, then run lint, types and the whole test suite.
# This is the README's test command; .ci/run runs it verbatim.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check -e '.[test]'
echo "== ruff"
ruff check backend tests
ruff format --check backend tests
echo "== mypy (strict, backend/)"
mypy
echo "== pytest"
python3 -m pytest
