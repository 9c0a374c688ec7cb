#!/usr/bin/env bash
# DDS Security end to end over loopback (deploy/security/README.md): a PKI made by qtraj-pki.sh in
# a temporary directory, a qtraj-server with the secure server configuration on its own domain,
# then five participants try to read its heartbeat (`qtraj status`) and to plan a task:
#   member      valid identity and grant                       -> 1 server, plan answered
#   unsecured   the plain loopback configuration               -> 0 servers, no answer
#   other-ca    identity and grant from another CA             -> 0 servers (handshake refused)
#   no-grant    valid identity, granted another domain only    -> 0 servers (cannot join)
#   forged      valid identity, grant signed by its own CA     -> 0 servers (remote check refuses)
# and the server must have received exactly the member's request. Prints the table.
#
#   dds_security_test.sh SOURCE_DIR QTRAJ QTRAJ_SERVER QTRAJ_WORKER
set -euo pipefail
src="$1" qtraj="$2" server_bin="$3" worker_bin="$4"
domain="${QTRAJ_SECURITY_TEST_DOMAIN:-196}"  # 196, 197: no other test uses them
other_domain=$((domain + 1))  # granted to no-grant; nobody joins it
pki="$src/deploy/security/qtraj-pki.sh"
client_cfg="$src/deploy/security/cyclonedds-secure-client.xml"
server_cfg="$src/deploy/security/cyclonedds-secure-server.xml"
task="$src/examples/paper/quadrotor_horizontal_10m.json"

work="$(mktemp -d /tmp/qtraj-security-test.XXXXXX)"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$server_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$server_pid" 2>/dev/null || true
  fi
  [ -n "${QTRAJ_KEEP_TEST_DIR:-}" ] || rm -rf "$work"
}
trap cleanup EXIT INT TERM

fail() { echo "FAIL: $*" >&2; [ -f "$work/server.log" ] && sed 's/^/  server: /' "$work/server.log" >&2; exit 1; }

# The fleet's PKI, and a second, unrelated one.
"$pki" init "$work/fleet" >/dev/null
"$pki" server "$work/fleet" server --domain "$domain" --domain "$other_domain" >/dev/null
"$pki" client "$work/fleet" member --domain "$domain" >/dev/null
"$pki" client "$work/fleet" nogrant --domain "$other_domain" >/dev/null
"$pki" init "$work/rogue" >/dev/null
"$pki" client "$work/rogue" intruder --domain "$domain" >/dev/null
# forged: the fleet CA's certificate for "nogrant", with a grant for $domain (and the governance)
# signed by the rogue CA, which its own configuration trusts as permissions CA: it starts, and the
# server must refuse it.
mkdir -p "$work/forged/identities/nogrant" "$work/forged/ca"
cp "$work/fleet/ca/ca.pem" "$work/forged/ca/ca.pem"
openssl smime -sign -text -in "$work/fleet/governance.xml" -out "$work/forged/governance.p7s" \
  -signer "$work/rogue/ca/ca.pem" -inkey "$work/rogue/ca/ca.key"
cp "$work/fleet/identities/nogrant/key.pem" "$work/fleet/identities/nogrant/cert.pem" "$work/forged/identities/nogrant/"
sed "s:<id>$other_domain</id>:<id>$domain</id>:" "$work/fleet/identities/nogrant/permissions.xml" \
  > "$work/forged/identities/nogrant/permissions.xml"
openssl smime -sign -text -in "$work/forged/identities/nogrant/permissions.xml" \
  -out "$work/forged/identities/nogrant/permissions.p7s" -signer "$work/rogue/ca/ca.pem" -inkey "$work/rogue/ca/ca.key"
cp "$work/rogue/ca/ca.pem" "$work/forged/ca/permissions_ca.pem"
sed 's:<PermissionsCA>file\:${QTRAJ_PKI\:-/etc/qtraj/pki}/ca/ca.pem:<PermissionsCA>file\:${QTRAJ_PKI}/ca/permissions_ca.pem:' \
  "$client_cfg" > "$work/forged/cyclonedds.xml"
grep -q permissions_ca.pem "$work/forged/cyclonedds.xml" || fail "could not make the forged configuration"

QTRAJ_PKI="$work/fleet" CYCLONEDDS_URI="file://$server_cfg" \
  "$server_bin" --domain "$domain" --id secure-server --workers 1 --worker-path "$worker_bin" \
  --heartbeat 0.25 >"$work/server.log" 2>&1 &
server_pid=$!

# run NAME PKI IDENTITY CONFIG: status then plan as that participant; one result line.
run() {
  local name="$1" pkidir="$2" ident="$3" cfg="$4" out="$work/$1"
  local env=(env CYCLONEDDS_URI="file://$cfg" QTRAJ_PKI="$pkidir" QTRAJ_IDENTITY="$ident")
  local st=0 servers joined=yes
  timeout 30 "${env[@]}" "$qtraj" status --domain "$domain" --wait 3 --json >"$out.status" 2>"$out.status.err" || st=$?
  servers=$(grep -c '"server_id"' "$out.status" || true)
  grep -q "dds_create_participant" "$out.status.err" && joined=no
  local pr=0
  timeout 60 "${env[@]}" "$qtraj" plan "$task" -o "$out.json" --domain "$domain" --no-progress \
    >"$out.plan" 2>"$out.plan.err" || pr=$?
  local answered=no
  [ "$pr" -eq 0 ] && [ -s "$out.json" ] && answered=yes
  echo "$name $joined $servers $answered $st $pr" >"$out.result"
}

run member "$work/fleet" member "$client_cfg"
read -r _ m_joined m_servers m_answered _ m_rc <"$work/member.result"
[ "$m_servers" = 1 ] || fail "the member sees $m_servers servers: $(cat "$work/member.status.err")"
[ "$m_answered" = yes ] || fail "the member's plan was not answered (rc $m_rc): $(cat "$work/member.plan.err")"
grep -q '"nodes"' "$work/member.json" || fail "the member's trajectory file has no nodes"

# The hostile participants at once (each waits for discovery timeouts).
hostile=()
run unsecured "$work/fleet" member "$src/deploy/cyclonedds-loopback.xml" & hostile+=($!)
run other-ca "$work/rogue" intruder "$client_cfg" & hostile+=($!)
run no-grant "$work/fleet" nogrant "$client_cfg" & hostile+=($!)
run forged "$work/forged" nogrant "$work/forged/cyclonedds.xml" & hostile+=($!)
wait "${hostile[@]}"

# What the server received, read by the member after the attacks.
QTRAJ_PKI="$work/fleet" QTRAJ_IDENTITY=member CYCLONEDDS_URI="file://$client_cfg" timeout 30 \
  "$qtraj" status --domain "$domain" --wait 3 --json >"$work/member-after.status" 2>&1 || true
received=$(grep -o '"requests_received": *[0-9]*' "$work/member-after.status" | grep -o '[0-9]*$' || echo "?")
# The server's own refusals: other-ca's certificate at the handshake, forged's permissions.
refused_cert=$(grep -c "Certificate not valid" "$work/server.log" || true)
refused_perm=$(grep -c "permissions from plugin" "$work/server.log" || true)

printf '\n%-12s %-30s %-7s %-13s %-13s\n' participant "identity / configuration" joined "servers read" "plan answered"
desc() {
  case "$1" in
    member) echo "fleet CA, granted" ;;
    unsecured) echo "none (loopback config)" ;;
    other-ca) echo "another CA, its grant" ;;
    no-grant) echo "fleet CA, other domain" ;;
    forged) echo "fleet CA, grant signed by own" ;;
  esac
}
status=0
for n in member unsecured other-ca no-grant forged; do
  read -r name joined servers answered _ _ <"$work/$n.result"
  printf '%-12s %-30s %-7s %-13s %-13s\n' "$name" "$(desc "$name")" "$joined" "$servers" "$answered"
  case "$n" in
    member) ;;
    *)
      [ "$servers" = 0 ] || { echo "FAIL: $n read $servers server heartbeats" >&2; status=1; }
      [ "$answered" = no ] || { echo "FAIL: $n got a plan answered" >&2; status=1; }
      ;;
  esac
done
echo "server: requests received $received (expected 1: the member's plan); refused: $refused_cert handshakes" \
  "(certificate not from the fleet CA), $refused_perm remote permissions (not signed by the fleet CA)"
[ "$refused_cert" -gt 0 ] || { echo "FAIL: the server logged no refused certificate (other-ca)" >&2; status=1; }
[ "$refused_perm" -gt 0 ] || { echo "FAIL: the server logged no refused permissions (forged)" >&2; status=1; }
[ "$received" = 1 ] || { echo "FAIL: the server received $received requests" >&2; status=1; }
[ "$(grep -c ' plan id=' "$work/server.log" || true)" = 1 ] || { echo "FAIL: the server log has not exactly 1 plan" >&2; status=1; }
[ $status -eq 0 ] || fail "see above"
echo "PASS"
