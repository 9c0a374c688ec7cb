#!/usr/bin/env bash
# Fast DDS 2.9 <-> qtraj-server (Cyclone DDS) over loopback (issue 11 item 6). One server on
# domain QTRAJ_TEST_DOMAIN_BASE + 80; then, on the same task:
#   qtraj plan                 the Cyclone client library
#   qtraj-fastdds-client       Fast DDS, PlanReply_ reader with Fast DDS's default history memory
#                              (PREALLOCATED_WITH_REALLOC) and default resource limits
#   qtraj-fastdds-client       Fast DDS, deploy/fastdds-profile.xml as it is (DYNAMIC_REUSABLE),
#                              plus two requests the server must refuse (not JSON; over 4 MiB),
#                              then the server is stopped (SIGTERM) and its dispose must reach it
# and asserts: a protocol-2 heartbeat was read (server_key = FNV-1a 64 of server_id, and Fast
# DDS's instance handle), the three trajectories have the same status and iterations and the same
# nodes (relative 1e-12; printed when bit-identical), both refusals are INVALID_REQUEST (the
# oversized one "task_json: ..."), the dispose arrives as
# NOT_ALIVE_DISPOSED on the heartbeat's instance, and a PlanReply_ reader with default resource
# limits, after one reply, stays under 50 MB (heap in use and RSS). Prints the figures.
#
#   fastdds_interop_test.sh SOURCE_DIR QTRAJ_FASTDDS_CLIENT QTRAJ QTRAJ_SERVER QTRAJ_WORKER
set -euo pipefail
src="$1" fd_client="$2" qtraj="$3" server_bin="$4" worker_bin="$5"
domain=$(( ${QTRAJ_TEST_DOMAIN_BASE:-140} + 80 ))
task="$src/examples/paper/quadrotor_horizontal_10m.json"
profile="$src/deploy/fastdds-profile.xml"
compare="$src/tests/interop/fastdds/compare_trajectories.py"
limit_mb=50
# Loopback only, both vendors: Cyclone's loopback configuration, Fast DDS's profile (no builtin
# transports, so no shared memory; UDPv4 on 127.0.0.1, no multicast) also for a default participant.
export CYCLONEDDS_URI="file://$src/deploy/cyclonedds-loopback.xml"
export FASTRTPS_DEFAULT_PROFILES_FILE="$profile"

work="$(mktemp -d /tmp/qtraj-fastdds-test.XXXXXX)"
server_pid="" client_pid=""
stop() {  # stop PID: SIGTERM, then SIGKILL after 5 s
  local pid="$1"
  [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 0
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || return 0; sleep 0.1; done
  kill -KILL "$pid" 2>/dev/null || true
}
cleanup() {
  stop "$client_pid"
  stop "$server_pid"
  [ -n "${QTRAJ_KEEP_TEST_DIR:-}" ] || rm -rf "$work"
}
trap cleanup EXIT INT TERM
fail() {
  echo "FAIL: $*" >&2
  for f in "$work"/*.out; do [ -f "$f" ] && sed "s:^:  $(basename "$f" .out)\: :" "$f" >&2; done
  [ -f "$work/server.log" ] && tail -n 30 "$work/server.log" | sed 's/^/  server: /' >&2
  exit 1
}
# Under scripts/run-sanitized-tests.sh: Fast DDS 2.9 deletes the StatisticsReaderImpl of each
# DataReader through a base class of another size (ASan new-delete-type-mismatch, the whole stack
# inside libfastrtps, at participant teardown). An upstream defect, not qtraj's: that one check is
# off for the Fast DDS client only; every other check, and every check of the server, stays on.
fd_env=()
[ -n "${ASAN_OPTIONS:-}" ] && fd_env=(env "ASAN_OPTIONS=$ASAN_OPTIONS:new_delete_type_mismatch=0")
start=$(date +%s.%N)

"$server_bin" --domain "$domain" --id fastdds-interop --workers 1 --worker-path "$worker_bin" \
  --heartbeat 0.25 >"$work/server.log" 2>&1 &
server_pid=$!

timeout 60 "$qtraj" plan "$task" -o "$work/cyclone.json" --domain "$domain" --no-progress \
  >"$work/qtraj-plan.out" 2>&1 || fail "qtraj plan failed"
sed 's/^/  qtraj plan: /' "$work/qtraj-plan.out"

timeout 60 "${fd_env[@]}" "$fd_client" --profile "$profile" --domain "$domain" --task "$task" \
  -o "$work/fastdds-preallocated.json" --reply-memory preallocated \
  >"$work/fastdds-preallocated.out" 2>&1 || fail "the Fast DDS client (preallocated history memory) failed"
sed 's/^/  fastdds (preallocated): /' "$work/fastdds-preallocated.out"

"${fd_env[@]}" "$fd_client" --profile "$profile" --domain "$domain" --task "$task" -o "$work/fastdds.json" \
  --bad-requests --wait-dispose 15 --timeout 30 >"$work/fastdds.out" 2>&1 &
client_pid=$!
for _ in $(seq 600); do  # until it waits for the dispose (or exits)
  grep -q "^waiting for dispose" "$work/fastdds.out" && break
  kill -0 "$client_pid" 2>/dev/null || break
  sleep 0.1
done
grep -q "^waiting for dispose" "$work/fastdds.out" || fail "the Fast DDS client did not get to the dispose"
kill -TERM "$server_pid"
rc=0
wait "$client_pid" || rc=$?
client_pid=""
sed 's/^/  fastdds (profile): /' "$work/fastdds.out"
[ "$rc" = 0 ] || fail "the Fast DDS client (profile) exited $rc"
server_rc=0
wait "$server_pid" || server_rc=$?
server_pid=""
[ "$server_rc" = 0 ] || fail "qtraj-server exited $server_rc after SIGTERM"

for out in fastdds-preallocated fastdds; do
  grep -q "^heartbeat .*protocol_version 2" "$work/$out.out" || fail "$out: no protocol-2 heartbeat read"
done
grep -q "^instance    NOT_ALIVE_DISPOSED .* the server's instance" "$work/fastdds.out" ||
  fail "the server's dispose did not reach Fast DDS"
[ "$(grep -c '^refused .*status INVALID_REQUEST' "$work/fastdds.out")" = 2 ] || fail "the two bad requests were not both refused"

python3 "$compare" --self-test "$work/cyclone.json" || fail "the comparison cannot tell trajectories apart"
for f in fastdds-preallocated fastdds; do
  cmp_rc=0
  python3 "$compare" "$work/cyclone.json" "$work/$f.json" >"$work/compare.txt" || cmp_rc=$?
  sed "s/^/  qtraj plan vs $f: /" "$work/compare.txt"
  [ "$cmp_rc" = 0 ] || fail "the trajectory through Fast DDS ($f) differs from qtraj plan's"
done

# The memory figures: "figure ... RSS +A MB at creation, +B MB after one reply; heap in use +C MB
# at creation, +D MB after one reply".
echo "figures (PlanReply_ reader, default resource limits; limit $limit_mb MB):"
for out in fastdds-preallocated fastdds; do
  line="$(grep '^figure ' "$work/$out.out")" || fail "$out: no memory figure"
  read -r rss_reply heap_reply < <(sed 's/.*RSS +[0-9.-]* MB at creation, +\([0-9.-]*\) MB after one reply; heap in use +[0-9.-]* MB at creation, +\([0-9.-]*\) MB.*/\1 \2/' <<<"$line")
  echo "  $out: ${line#*memory: }"
  awk -v a="$rss_reply" -v b="$heap_reply" -v l="$limit_mb" 'BEGIN { exit !(a < l && b < l) }' ||
    fail "$out: a PlanReply_ reader costs RSS +$rss_reply MB / heap +$heap_reply MB, over $limit_mb MB"
done
grep -h "^reply \|^refused " "$work/fastdds-preallocated.out" "$work/fastdds.out" | sed 's/^/  /'
awk -v s="$start" -v e="$(date +%s.%N)" 'BEGIN { printf "PASS (%.1f s)\n", e - s }'
