#!/usr/bin/env bash
# Install everything the tests need, then run lint, types and the whole test suite.
# This is the README's test command; .ci/run runs it verbatim.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check -e '.[test]'
# the browser tests drive Debian's Chromium through Playwright (`playwright install` cannot
# download browsers here); install it on a fresh machine (we run as root)
if [ ! -x /usr/bin/chromium ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q && apt-get install -y -q chromium
fi
# the relay tests (tests/browser/test_relay_video.py, bench video's relay case) run a real
# coturn on 127.0.0.1
if [ ! -x /usr/bin/turnserver ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q && apt-get install -y -q coturn
fi
# video through Janus (tests/integration/test_janus_video.py) runs Debian's Janus on loopback
# and compiles a 15-line LD_PRELOAD shim with cc (bench/janus_proc.py: Janus skips loopback)
if [ ! -x /usr/bin/janus ] || ! command -v cc >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q && apt-get install -y -q janus gcc libc6-dev
fi
echo "== ruff"
ruff check backend tests
ruff format --check backend tests
echo "== mypy (strict, backend/)"
mypy
echo "== pytest"
python3 -m pytest
