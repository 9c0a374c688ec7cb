#!/usr/bin/env bash
# `cmake --install` into a temporary staging prefix yields a deployment that works by itself:
# the installed qtraj-server starts from the installed qtraj-server.conf (on a loopback domain:
# the installed cyclonedds-loopback.xml overrides the LAN one on the command line), spawns the
# installed qtraj-worker, logs the interface it bound; the installed `qtraj status` sees it, the
# installed `qtraj plan` plans tests/dds/tasks/quick.json through it, and SIGTERM stops it (exit 0).
# The installed files are checked too: every XML parses, the configuration and the systemd unit
# name only installed paths.
#
#   install_test.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src="$1"
build="$2"
domain="${QTRAJ_INSTALL_TEST_DOMAIN:-210}"
stage="$(mktemp -d /tmp/qtraj-install-test.XXXXXX)"
server_pid=""
cleanup() {
  [ -n "$server_pid" ] && kill -KILL "$server_pid" 2>/dev/null || true
  rm -rf "$stage"
}
trap cleanup EXIT INT TERM
fail() { echo "FAIL: $*" >&2; [ -f "$stage/server.log" ] && sed 's/^/  server: /' "$stage/server.log" >&2; exit 1; }

cmake --install "$build" --prefix "$stage" >"$stage/install.log" || { cat "$stage/install.log"; fail "cmake --install"; }
echo "installed into $stage ($(grep -c 'Installing:' "$stage/install.log") files)"

for f in bin/qtraj bin/qtraj-server bin/qtraj-worker; do
  [ -x "$stage/$f" ] || fail "$f not installed or not executable"
done
for f in share/qtraj/qtraj_plot.py share/qtraj/models/urdf/ur5.urdf etc/qtraj/qtraj-server.conf \
  etc/qtraj/qtraj.env etc/qtraj/cyclonedds-lan.xml etc/qtraj/cyclonedds-loopback.xml \
  etc/qtraj/fastdds-profile.xml etc/qtraj/security/cyclonedds-secure-server.xml \
  etc/qtraj/security/cyclonedds-secure-client.xml etc/qtraj/security/qtraj-pki.sh \
  lib/systemd/system/qtraj-server.service lib/sysusers.d/qtraj.conf share/doc/qtraj/deployment.md; do
  [ -f "$stage/$f" ] || fail "$f not installed"
done
[ -d "$stage/var/lib/qtraj/tasks" ] || fail "var/lib/qtraj/tasks (task-dir) not made"
for x in "$stage"/etc/qtraj/*.xml "$stage"/etc/qtraj/security/*.xml; do
  xmllint --noout "$x" || fail "$x is not well-formed XML"
done

conf="$stage/etc/qtraj/qtraj-server.conf"
unit="$stage/lib/systemd/system/qtraj-server.service"
cyclone="$(sed -n 's/^cyclonedds-config *= *//p' "$conf")"
[ "$cyclone" = "$stage/etc/qtraj/cyclonedds-lan.xml" ] || fail "qtraj-server.conf names cyclonedds-config $cyclone"
taskdir="$(sed -n 's/^task-dir *= *//p' "$conf")"
[ "$taskdir" = "$stage/var/lib/qtraj/tasks" ] || fail "qtraj-server.conf names task-dir $taskdir"
grep -qx "ExecStart=$stage/bin/qtraj-server --config $conf" "$unit" || fail "the unit's ExecStart: $(grep ExecStart "$unit")"
grep -qx "Environment=CYCLONEDDS_URI=file://$stage/etc/qtraj/cyclonedds-lan.xml" "$unit" || fail "the unit's CYCLONEDDS_URI"
for k in User=qtraj Restart=on-failure NoNewPrivileges=yes ProtectSystem=strict; do
  grep -qx "$k" "$unit" || fail "the unit lacks $k"
done
# Nothing installed points back into the source or build tree.
if grep -rlF -e "$src" -e "$build" "$stage/etc" "$stage/lib" >/dev/null; then
  fail "installed files name the source or build tree: $(grep -rlF -e "$src" -e "$build" "$stage/etc" "$stage/lib")"
fi
echo "installed files: binaries, configuration, unit, models present; paths consistent"

# The installed server from its installed configuration (loopback transport on the command line).
# CYCLONEDDS_URI names a file that does not exist: were --cyclonedds-config not applied, Cyclone
# would fail to start instead of falling back to its defaults (which leave loopback).
loop="$stage/etc/qtraj/cyclonedds-loopback.xml"
guard="file:///nonexistent/qtraj-install-test-uses-cyclonedds-config-only.xml"
cd "$stage"
env CYCLONEDDS_URI="$guard" "$stage/bin/qtraj-server" --config "$conf" --cyclonedds-config "$loop" \
  --domain "$domain" --workers 1 --id install-test >"$stage/server.log" 2>&1 &
server_pid=$!
out="$(env CYCLONEDDS_URI="$guard" "$stage/bin/qtraj" status --cyclonedds-config "$loop" --domain "$domain" --wait 20 --json)" ||
  fail "installed qtraj status found no server: $out"
python3 -c 'import json,sys; s=json.loads(sys.argv[1]); sys.exit(0 if any(x["server_id"]=="install-test" and x["pid"]==int(sys.argv[2]) for x in s) else 1)' \
  "$out" "$server_pid" || fail "qtraj status does not list the installed server: $out"
echo "qtraj status (installed): sees install-test, pid $server_pid"

worker="$(pgrep -P "$server_pid" | head -1)"
[ -n "$worker" ] || fail "the server has no worker process"
[ "$(readlink "/proc/$worker/exe")" = "$stage/bin/qtraj-worker" ] ||
  fail "the worker is $(readlink "/proc/$worker/exe"), not the installed one"
grep -q "dds selected interfaces: lo" "$stage/server.log" || fail "the server did not log the interface it bound"
grep -q "CYCLONEDDS_URI=file://$loop" "$stage/server.log" || fail "the server did not log its Cyclone configuration"

env CYCLONEDDS_URI="$guard" "$stage/bin/qtraj" plan "$src/tests/dds/tasks/quick.json" -o "$stage/quick.json" \
  --cyclonedds-config "$loop" --domain "$domain" --quiet >"$stage/plan.log" 2>&1 ||
  { cat "$stage/plan.log"; fail "installed qtraj plan"; }
python3 -c 'import json,sys; t=json.load(open(sys.argv[1])); sys.exit(0 if t["solver"]["status"] in ("OK","ACCEPTABLE") else 1)' "$stage/quick.json" ||
  fail "the plan's status is not OK"
echo "qtraj plan (installed): quick.json $(python3 -c 'import json,sys; t=json.load(open(sys.argv[1])); print(t["solver"]["status"])' "$stage/quick.json")"

kill -TERM "$server_pid"
rc=0
wait "$server_pid" || rc=$?
server_pid=""
[ "$rc" = 0 ] || fail "the server exited $rc after SIGTERM"
grep -q "received Terminated" "$stage/server.log" || fail "the server did not log SIGTERM"
echo "SIGTERM: the installed server drained and exited 0"
sed -n '/dds /p' "$stage/server.log"
echo PASS
