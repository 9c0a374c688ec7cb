#!/usr/bin/env bash
# README command 2: set up, build, and pass the tests (DDS over loopback only).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/scripts/setup.sh"
export CYCLONEDDS_URI="file://$here/deploy/cyclonedds-loopback.xml"
cd "${QTRAJ_BUILD_DIR:-$here/build}"
ctest --output-on-failure -j2 --timeout 900
