#!/usr/bin/env bash
# Regenerates docs/results.md and docs/results/*.png: solves every examples/paper/*.json with
# `qtraj solve`, runs the MPC experiments through a local qtraj-server (loopback DDS, domain 218),
# plots each result with `qtraj plot` and writes the page beside the paper's figures.
# Examples that fail get a row that says so. Options go to scripts/make_results.py
# (--only NAME, --timeout S, --dpi N, --domain D,
# --full-colour to keep the figures unpaletted). Builds qtraj and the server first.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${QTRAJ_BUILD_DIR:-$here/build}"
if [ ! -f "$build/CMakeCache.txt" ]; then
  "$here/scripts/setup.sh"
else
  cmake --build "$build" -j"$(nproc)" --target qtraj qtraj-server qtraj-worker >/dev/null
fi
export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$here/deploy/cyclonedds-loopback.xml}"
python=python3
# Debian's python3 has python3-matplotlib; another python3 first on PATH (pyenv, venv) may not.
python3 -c "import matplotlib" 2>/dev/null || { [ -x /usr/bin/python3 ] && python=/usr/bin/python3; }
exec "$python" "$here/scripts/make_results.py" --repo "$here" --build "$build" "$@"
