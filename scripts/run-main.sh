#!/usr/bin/env bash
# README command 1: set up, build, and run the main job: the 10 m quadrotor task, solved and
# written to out/quadrotor_horizontal_10m.json with a summary on the terminal.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/scripts/setup.sh"
export CYCLONEDDS_URI="file://$here/deploy/cyclonedds-loopback.xml"
build="${QTRAJ_BUILD_DIR:-$here/build}"
mkdir -p "$here/out"
"$build/client/qtraj" solve "$here/examples/paper/quadrotor_horizontal_10m.json" \
  -o "$here/out/quadrotor_horizontal_10m.json"
