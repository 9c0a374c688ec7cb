#!/usr/bin/env bash
# A LAN deployment on simulated hosts: network namespaces of this test only, one bridge, addresses
# of the test's own 10.213.0.0/24, the shipped deploy/cyclonedds-lan.xml unchanged (multicast
# SPDP, unicast data). Each host names its own interface through QTRAJ_DDS_INTERFACE, which the
# LAN configuration reads, and every host's interface has another name, so nothing works unless
# the naming does; server 1 also has a decoy docker0 with an address of its own.
#
#   host      namespace     interface  address      runs
#   switch    qtd-PID-sw    br0        -            the bridge (and the hosts' veth peers)
#   server 1  qtd-PID-srv1  uplink0    10.213.0.11  qtraj-server --id srv-a
#   server 2  qtd-PID-srv2  lan1       10.213.0.12  qtraj-server --id srv-b
#   ground    qtd-PID-gcs   wlan0      10.213.0.21  qtraj status, qtraj plan
#   vehicle   qtd-PID-uav   radio0     10.213.0.31  qtraj mpc
#
# Checks: each server logs the interface it was told to bind; the ground station sees both
# servers and plans on each; the vehicle runs a closed MPC loop with every update answered; a
# plan running on one server whose server is killed (SIGKILL) is answered by the other (the
# same request, 2 attempts). Needs root (exit 77 otherwise). Nothing touches the machine's own
# interfaces: every link lives in the test's namespaces, which are deleted on exit.
#
#   netns_test.sh SOURCE_DIR QTRAJ QTRAJ_SERVER
set -euo pipefail
src="$(realpath "$1")"
qtraj="$(realpath "$2")"
server="$(realpath "$3")"
lan="$src/deploy/cyclonedds-lan.xml"
domain="${QTRAJ_NETNS_TEST_DOMAIN:-211}"
peers_index="${QTRAJ_NETNS_PEERS_INDEX:-9}"  # MaxAutoParticipantIndex of the multicast-free phase
window=5                                      # s of idle traffic counted per configuration
if [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null || ! command -v iptables >/dev/null ||
  ! ip netns list >/dev/null 2>&1; then
  echo "SKIP: needs root, ip netns and iptables (scripts/setup.sh installs iproute2 and iptables)"
  exit 77
fi

p="qtd-$$"
work="$(mktemp -d /tmp/qtraj-netns-test.XXXXXX)"
made=()
cleanup() {
  for ns in "${made[@]}"; do
    for pid in $(ip netns pids "$ns" 2>/dev/null); do kill -KILL "$pid" 2>/dev/null || true; done
  done
  for ns in "${made[@]}"; do ip netns del "$ns" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT INT TERM
fail() {
  echo "FAIL: $*" >&2
  for l in "$work"/*.log; do [ -f "$l" ] && sed "s|^|  $(basename "$l" .log): |" "$l" >&2; done
  exit 1
}

ip netns add "$p-sw"; made+=("$p-sw")
ip -n "$p-sw" link add br0 type bridge
ip -n "$p-sw" link set br0 up
declare -A ifname=([srv1]=uplink0 [srv2]=lan1 [gcs]=wlan0 [uav]=radio0)
declare -A addr=([srv1]=10.213.0.11 [srv2]=10.213.0.12 [gcs]=10.213.0.21 [uav]=10.213.0.31)
for h in srv1 srv2 gcs uav; do
  ns="$p-$h"
  ip netns add "$ns"; made+=("$ns")
  ip -n "$p-sw" link add "p-$h" type veth peer name "${ifname[$h]}" netns "$ns"
  ip -n "$p-sw" link set "p-$h" master br0 up
  ip -n "$ns" link set lo up
  ip -n "$ns" addr add "${addr[$h]}/24" dev "${ifname[$h]}"
  ip -n "$ns" link set "${ifname[$h]}" up
done
# The decoy: an interface with carrier and an address, as docker0 has with a container running
# (a veth pair inside server 1's namespace).
ip -n "$p-srv1" link add docker0 type veth peer name vethdecoy
ip -n "$p-srv1" addr add 172.17.0.1/16 dev docker0
ip -n "$p-srv1" link set vethdecoy up
ip -n "$p-srv1" link set docker0 up
echo "hosts: ${addr[srv1]} ${addr[srv2]} ${addr[gcs]} ${addr[uav]} on one bridge; decoy docker0 172.17.0.1 on srv1"

# on HOST CMD...: runs CMD in HOST's namespace with the LAN configuration and HOST's interface.
on() {
  local h="$1"
  shift
  ip netns exec "$p-$h" env -u CYCLONEDDS_URI QTRAJ_DDS_INTERFACE="${ifname[$h]}" "$@"
}
# start_server HOST ID CONFIG: a qtraj-server in HOST's namespace; $! is the server's own pid
# (ip and env exec it).
start_server() {
  ip netns exec "$p-$1" env -u CYCLONEDDS_URI QTRAJ_DDS_INTERFACE="${ifname[$1]}" "$server" \
    --cyclonedds-config "$3" --domain "$domain" --workers 1 --id "$2" >"$2.log" 2>&1 &
}
cd "$work"
start_server srv1 srv-a "$lan"
pid_a=$!
start_server srv2 srv-b "$lan"
pid_b=$!

# status_json HOST: the servers HOST sees (JSON).
status_json() { on "$1" "$qtraj" status --cyclonedds-config "$lan" --domain "$domain" --wait 3 --json 2>/dev/null || true; }
count() { python3 -c 'import json,sys; s=json.loads(sys.argv[1] or "[]"); print(sum(1 for x in s if x["server_id"] in sys.argv[2:]))' "$1" "${@:2}"; }
seen=0
for _ in $(seq 1 10); do
  seen="$(count "$(status_json gcs)" srv-a srv-b)"
  [ "$seen" = 2 ] && break
  sleep 0.5
done
[ "$seen" = 2 ] || fail "the ground station sees $seen of 2 servers"
echo "ground station (wlan0): qtraj status sees srv-a and srv-b"
grep -q "dds selected interfaces: ${ifname[srv1]} " srv-a.log || fail "srv-a did not bind ${ifname[srv1]}"
grep -q "dds selected interfaces: ${ifname[srv2]} " srv-b.log || fail "srv-b did not bind ${ifname[srv2]}"
grep -h "dds interfaces:\|dds selected interfaces:" srv-a.log | sed 's/^[^ ]* /  srv-a: /'

# Plans from the ground station, one on each server.
for s in srv-a srv-b; do
  out="$(on gcs "$qtraj" plan "$src/tests/dds/tasks/quick.json" -o "gcs-$s.json" --server "$s" \
    --cyclonedds-config "$lan" --domain "$domain" --no-progress 2>&1)" || fail "plan on $s: $out"
  grep -q "^server      $s " <<<"$out" || fail "plan not answered by $s: $out"
  grep -q "^status      OK" <<<"$out" || fail "plan on $s not OK: $out"
done
echo "ground station: quick.json planned on srv-a and on srv-b (OK)"

# A closed MPC loop from the vehicle: every update answered.
out="$(on uav "$qtraj" mpc "$src/tests/dds/tasks/mpc_quadrotor.json" -o uav-run.json --duration 2 \
  --session uav-1 --cyclonedds-config "$lan" --domain "$domain" --no-progress 2>&1)" || fail "mpc from the vehicle: $out"
python3 - uav-run.json <<'PY' || fail "the vehicle's MPC run: $out"
import json, sys
r = json.load(open(sys.argv[1]))
lat = r["latency_s"]
assert lat["count"] >= 5 and lat["missed"] == 0, lat
print("vehicle (radio0): qtraj mpc, %d updates, none missed, latency p50 %.1f ms p99 %.1f ms"
      % (lat["count"], 1e3 * lat["p50"], 1e3 * lat["p99"]))
PY

# udp_sent HOST SECONDS: UDP packets HOST sends in SECONDS (iptables counters), while idle.
udp_sent() {
  ip netns exec "$p-$1" iptables -Z OUTPUT
  sleep "$2"
  ip netns exec "$p-$1" iptables -L OUTPUT -v -n -x | awk '$3 == "ACCEPT" && ($4 == "udp" || $4 == "17") {n += $1} END {print n + 0}'
}
for h in srv1 srv2 gcs uav; do ip netns exec "$p-$h" iptables -A OUTPUT -p udp -j ACCEPT; done
idle_mc="$(udp_sent srv1 "$window")"

# Failover: a long plan from the ground station; the server running it is killed.
on gcs "$qtraj" plan "$src/tests/dds/tasks/slow.json" -o gcs-slow.json --time-budget 4 --retries 1 \
  --timeout 60 --cyclonedds-config "$lan" --domain "$domain" --no-progress >failover.out 2>&1 &
plan_pid=$!
# The server whose worker starts computing runs it (worker CPU time, read every 0.1 s: quicker
# than the heartbeat, so that the kill lands well inside the plan's 4 s budget).
cpu() { local t=0 w; for w in $(pgrep -P "$1"); do t=$((t + $(awk '{print $14 + $15}' "/proc/$w/stat" 2>/dev/null || echo 0))); done; echo "$t"; }
base_a="$(cpu "$pid_a")" base_b="$(cpu "$pid_b")"
victim=""
for _ in $(seq 1 100); do
  sleep 0.1
  if [ $(($(cpu "$pid_a") - base_a)) -ge 20 ]; then victim=srv-a; break; fi
  if [ $(($(cpu "$pid_b") - base_b)) -ge 20 ]; then victim=srv-b; break; fi
done
[ -n "$victim" ] || fail "the long plan never started on a server"
if [ "$victim" = srv-a ]; then kill -KILL "$pid_a"; other=srv-b; else kill -KILL "$pid_b"; other=srv-a; fi
echo "failover: the long plan runs on $victim; $victim killed (SIGKILL)"
rc=0
wait "$plan_pid" || rc=$?
out="$(cat failover.out)"
# TIME_LIMIT (exit 1) is the slow task's normal end: it only stops on its budget.
[ "$rc" = 0 ] || [ "$rc" = 1 ] || fail "the long plan after failover (exit $rc): $out"
grep -q "^server      $other  (request [^,]*, 2 attempts)" <<<"$out" || fail "not answered by $other on a second attempt: $out"
grep -q "^status      TIME_LIMIT" <<<"$out" || fail "the retried plan's status: $out"
echo "failover: answered by $other on the second attempt ($(grep '^status' <<<"$out" | cut -c13-40))"

# Without multicast (docs/deployment.md, section 7): multicast dropped in every namespace, the
# LAN configuration with AllowMulticast false and the four hosts as Peers (a generated copy).
if [ "$other" = srv-a ]; then kill -TERM "$pid_a"; wait "$pid_a" || true; else kill -TERM "$pid_b"; wait "$pid_b" || true; fi
for h in srv1 srv2 gcs uav; do
  ip netns exec "$p-$h" iptables -I OUTPUT 1 -d 224.0.0.0/4 -j DROP
done
peers="$work/cyclonedds-lan-peers.xml"
python3 - "$lan" "$peers" "$peers_index" "${addr[srv1]}" "${addr[srv2]}" "${addr[gcs]}" "${addr[uav]}" <<'PY'
import re, sys
s = open(sys.argv[1]).read()
s = s.replace("<AllowMulticast>spdp</AllowMulticast>", "<AllowMulticast>false</AllowMulticast>")
s = re.sub(r"<MaxAutoParticipantIndex>\d+</MaxAutoParticipantIndex>",
           "<MaxAutoParticipantIndex>%d</MaxAutoParticipantIndex>" % int(sys.argv[3]), s)
peers = "".join('<Peer address="%s"/>' % a for a in sys.argv[4:])
s = s.replace("<Discovery>", "<Discovery><Peers>%s</Peers>" % peers, 1)
assert "AllowMulticast>false" in s and "<Peers>" in s
open(sys.argv[2], "w").write(s)
PY
xmllint --noout "$peers"
start_server srv1 srv-c "$peers"
pid_c=$!
seen=0
for _ in $(seq 1 10); do
  seen="$(count "$(on gcs "$qtraj" status --cyclonedds-config "$peers" --domain "$domain" --wait 3 --json 2>/dev/null || true)" srv-c)"
  [ "$seen" = 1 ] && break
  sleep 0.5
done
[ "$seen" = 1 ] || fail "without multicast the ground station does not see srv-c"
out="$(on gcs "$qtraj" plan "$src/tests/dds/tasks/quick.json" -o gcs-peers.json --server srv-c \
  --cyclonedds-config "$peers" --domain "$domain" --no-progress 2>&1)" || fail "plan on srv-c without multicast: $out"
grep -q "^status      OK" <<<"$out" || fail "plan on srv-c without multicast: $out"
dropped="$(ip netns exec "$p-srv1" iptables -L OUTPUT -v -n -x | awk '$3 == "DROP" {n += $1} END {print n + 0}')"
grep -q "dds selected interfaces: ${ifname[srv1]}" srv-c.log || fail "srv-c did not bind ${ifname[srv1]}"
echo "without multicast (Peers, $dropped multicast packets dropped on srv1): status sees srv-c, plan OK"
idle_uc="$(udp_sent srv1 "$window")"
awk -v w="$window" -v mc="$idle_mc" -v uc="$idle_uc" -v i="$peers_index" 'BEGIN {
  printf "idle discovery traffic of one server (UDP packets sent, %d s): multicast SPDP %.1f/s; " \
         "Peers, 4 peers x %d ports, MaxAutoParticipantIndex %d: %.1f/s\n", w, mc / w, i + 1, i, uc / w }'
kill -TERM "$pid_c"
wait "$pid_c" || true
echo PASS
