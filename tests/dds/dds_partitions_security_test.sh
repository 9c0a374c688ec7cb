#!/usr/bin/env bash
# Per-fleet partitions under DDS Security over loopback (deploy/security/README.md, "Per fleet"):
# one qtraj-server serving fleet_a and fleet_b on one domain, granted both; vehicle-a1 granted
# fleet_a only, vehicle-b1 fleet_b only, legacy the default partition only (a grant without
# partitions). Bare DDS participants (dds_sniff) count what each can read of the server's replies,
# progress and heartbeats in a partition, and whether it may create a request writer there:
#   vehicle-a1 in fleet_a      readers and writer created, reads fleet_a's replies (control)
#   vehicle-b1 in fleet_b      created, reads its own reply only
#   vehicle-b1 in fleet_a      refused by access control: reads 0, cannot publish
#   vehicle-b1 in "*"          refused (a wildcard is not in its grant): reads 0
#   legacy in the default      created, reads 0 (the server publishes nothing there)
# `qtraj plan` as vehicle-a1 (fleet_a) and vehicle-b1 (fleet_b) are answered; vehicle-b1 asking in
# fleet_a fails at once, and the server must have received exactly the two fleets' requests.
# Prints the table.
#
#   dds_partitions_security_test.sh SOURCE_DIR QTRAJ QTRAJ_SERVER QTRAJ_WORKER DDS_SNIFF
set -euo pipefail
src="$1" qtraj="$2" server_bin="$3" worker_bin="$4" sniff="$5"
# Base + 90: at most 230, the largest domain id a governance document may name.
domain="${QTRAJ_PARTITIONS_TEST_DOMAIN:-$(( ${QTRAJ_TEST_DOMAIN_BASE:-140} + 90 ))}"
pki="$src/deploy/security/qtraj-pki.sh"
client_cfg="$src/deploy/security/cyclonedds-secure-client.xml"
server_cfg="$src/deploy/security/cyclonedds-secure-server.xml"
task="$src/tests/dds/tasks/quick.json"

work="$(mktemp -d /tmp/qtraj-partitions-test.XXXXXX)"
pids=()
cleanup() {
  local p
  for p in ${pids[@]+"${pids[@]}"}; do
    if kill -0 "$p" 2>/dev/null; then
      kill -TERM "$p" 2>/dev/null || true
      for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
      kill -KILL "$p" 2>/dev/null || true
    fi
  done
  [ -n "${QTRAJ_KEEP_TEST_DIR:-}" ] || rm -rf "$work"
}
trap cleanup EXIT INT TERM

fail() { echo "FAIL: $*" >&2; [ -f "$work/server.log" ] && sed 's/^/  server: /' "$work/server.log" >&2; exit 1; }

"$pki" init "$work/pki" >/dev/null
"$pki" server "$work/pki" server --domain "$domain" --partition fleet_a --partition fleet_b >/dev/null
"$pki" client "$work/pki" vehicle-a1 --domain "$domain" --partition fleet_a >/dev/null
"$pki" client "$work/pki" vehicle-b1 --domain "$domain" --partition fleet_b >/dev/null
"$pki" client "$work/pki" legacy --domain "$domain" >/dev/null
"$pki" show "$work/pki" | sed 's/^/  pki: /'

as() {  # as IDENTITY COMMAND...: run with that identity's secure client configuration
  local ident="$1"; shift
  env CYCLONEDDS_URI="file://$client_cfg" QTRAJ_PKI="$work/pki" QTRAJ_IDENTITY="$ident" "$@"
}

QTRAJ_PKI="$work/pki" CYCLONEDDS_URI="file://$server_cfg" \
  "$server_bin" --domain "$domain" --id secure-parts --workers 1 --worker-path "$worker_bin" \
  --heartbeat 0.25 --partitions fleet_a,fleet_b >"$work/server.log" 2>&1 &
pids+=($!)

# The sniffers: NAME IDENTITY PARTITION (the word "default": no partition QoS at all).
sniffers=("a1-in-a vehicle-a1 fleet_a" "b1-in-b vehicle-b1 fleet_b" "b1-in-a vehicle-b1 fleet_a"
  "b1-in-all vehicle-b1 *" "legacy legacy default")
for s in "${sniffers[@]}"; do
  read -r name ident part <<<"$s"
  partarg=(--partition "$part")
  [ "$part" = default ] && partarg=()
  as "$ident" "$sniff" --domain "$domain" "${partarg[@]}" --stop-file "$work/stop" --max-seconds 110 \
    >"$work/$name.sniff" 2>"$work/$name.sniff.err" &
  pids+=($!)
done

# The controls must have matched the server's reply writer before anything is planned.
for name in a1-in-a b1-in-b; do
  for _ in $(seq 300); do grep -q '^matched\|^readers=' "$work/$name.sniff" && break; sleep 0.1; done
  grep -q '^matched' "$work/$name.sniff" || fail "$name never matched the server's reply writer: $(cat "$work/$name.sniff.err")"
done

# plan NAME IDENTITY PARTITION: `qtraj plan`; one result line "servers answered rc".
plan() {
  local name="$1" ident="$2" part="$3" out="$work/$1" st=0 pr=0 servers answered=no
  as "$ident" timeout 30 "$qtraj" status --domain "$domain" --partition "$part" --wait 3 --json \
    >"$out.status" 2>"$out.status.err" || st=$?
  servers=$(grep -c '"server_id"' "$out.status" || true)
  as "$ident" timeout 60 "$qtraj" plan "$task" -o "$out.json" --domain "$domain" --partition "$part" \
    --no-progress >"$out.plan" 2>"$out.plan.err" || pr=$?
  [ "$pr" -eq 0 ] && [ -s "$out.json" ] && answered=yes
  echo "$servers $answered $pr" >"$out.result"
}
plan a1-plan-a vehicle-a1 fleet_a
plan b1-plan-b vehicle-b1 fleet_b
plan b1-plan-a vehicle-b1 fleet_a

# What the server received, read by vehicle-a1 after the attempts.
as vehicle-a1 timeout 30 "$qtraj" status --domain "$domain" --partition fleet_a --wait 3 --json \
  >"$work/after.status" 2>&1 || true
received=$(grep -o '"requests_received": *[0-9]*' "$work/after.status" | grep -o '[0-9]*$' || echo "?")
touch "$work/stop"
for i in $(seq 1 $(( ${#pids[@]} - 1 ))); do wait "${pids[$i]}" || true; done

field() { sed -n "s/.*$2=\([a-z0-9]*\).*/\1/p" "$work/$1.sniff" | tail -1; }
status=0
check() { [ "$2" = "$3" ] || { echo "FAIL: $1: $2, expected $3" >&2; status=1; }; }

printf '\n%-11s %-8s %-10s %-8s %-8s %-11s %-11s %-9s %-10s\n' identity grant partition readers writer \
  "heartbeats" "plan replies" "MPC/progr." "qtraj plan"
for s in "${sniffers[@]}"; do
  read -r name ident part <<<"$s"
  grant=$(sed -n '/<publish>/,/<\/publish>/s:.*<partition>\(.*\)</partition>.*:\1:p' \
    "$work/pki/identities/$ident/permissions.xml" | paste -sd, -)
  answer="-"
  case "$name" in
    a1-in-a) read -r _ answer _ <"$work/a1-plan-a.result" ;;
    b1-in-b) read -r _ answer _ <"$work/b1-plan-b.result" ;;
    b1-in-a) read -r _ answer _ <"$work/b1-plan-a.result" ;;
  esac
  printf '%-11s %-8s %-10s %-8s %-8s %-11s %-12s %-10s %-10s\n' "$ident" "${grant:-(default)}" "$part" \
    "$(field "$name" readers)" "$(field "$name" writer)" "$(field "$name" server_status)" \
    "$(field "$name" plan_reply)" "$(field "$name" mpc_reply)/$(field "$name" plan_feedback)" "$answer"
done
echo "server: requests received $received (expected 2: vehicle-a1's in fleet_a, vehicle-b1's in fleet_b)"
grep -i -m1 "not allowed by security" "$work/b1-plan-a.plan.err" | sed 's/^/vehicle-b1 asking in fleet_a: /' || true

check "a1-in-a readers" "$(field a1-in-a readers)" created
check "a1-in-a plan replies (vehicle-a1's)" "$(field a1-in-a plan_reply)" 1
check "b1-in-b readers" "$(field b1-in-b readers)" created
check "b1-in-b plan replies (its own only)" "$(field b1-in-b plan_reply)" 1
check "b1-in-a readers" "$(field b1-in-a readers)" refused
check "b1-in-a writer" "$(field b1-in-a writer)" refused
check "b1-in-a plan replies" "$(field b1-in-a plan_reply)" 0
check "b1-in-a heartbeats" "$(field b1-in-a server_status)" 0
check "b1-in-all readers" "$(field b1-in-all readers)" refused
check "b1-in-all plan replies" "$(field b1-in-all plan_reply)" 0
check "legacy readers" "$(field legacy readers)" created
check "legacy plan replies" "$(field legacy plan_reply)" 0
check "legacy heartbeats" "$(field legacy server_status)" 0
read -r servers answered _ <"$work/a1-plan-a.result"
check "vehicle-a1 servers in fleet_a" "$servers" 1
check "vehicle-a1 plan in fleet_a" "$answered" yes
read -r servers answered _ <"$work/b1-plan-b.result"
check "vehicle-b1 plan in fleet_b" "$answered" yes
read -r servers answered _ <"$work/b1-plan-a.result"
check "vehicle-b1 servers in fleet_a" "$servers" 0
check "vehicle-b1 plan in fleet_a" "$answered" no
check "server requests received" "$received" 2
check "server log: plans" "$(grep -c ' plan id=' "$work/server.log" || true)" 2
check "server log: plans in fleet_a" "$(grep -c ' plan id=.* partition=fleet_a' "$work/server.log" || true)" 1
[ $status -eq 0 ] || fail "see above"
echo "PASS"
