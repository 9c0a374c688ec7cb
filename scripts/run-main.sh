#!/usr/bin/env bash
# README command 1: set up, build, and run the main job: a local qtraj-server answers a planning
# request for the 10 m quadrotor task (qtraj plan), the trajectory is written to
# out/quadrotor_horizontal_10m.json and summarised, and the server is stopped (SIGTERM drains it).
# Without the DDS service (Cyclone not found at build time) the task is solved in-process.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/scripts/setup.sh"
export CYCLONEDDS_URI="file://$here/deploy/cyclonedds-loopback.xml"
build="${QTRAJ_BUILD_DIR:-$here/build}"
task="$here/examples/paper/quadrotor_horizontal_10m.json"
out="$here/out/quadrotor_horizontal_10m.json"
mkdir -p "$here/out"
if [ ! -x "$build/server/qtraj-server" ]; then
  echo "qtraj: the DDS service is not built; solving in-process"
  exec "$build/client/qtraj" solve "$task" -o "$out"
fi
domain="${QTRAJ_DOMAIN:-42}"
log="$here/out/qtraj-server.log"
"$build/server/qtraj-server" --domain "$domain" --workers 2 >"$log" 2>&1 &
server=$!
trap 'kill -TERM "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true' EXIT
echo "qtraj: server started on DDS domain $domain (pid $server, log $log)"
"$build/client/qtraj" plan "$task" -o "$out" --domain "$domain" --timeout 120 --no-progress
kill -TERM "$server"
wait "$server" || true
trap - EXIT
echo "qtraj: server stopped; its log:"
sed 's/^/  /' "$log"
