#!/usr/bin/env bash
# MPC reply latency under packet loss (and duplication): for each loss rate, a network namespace
# of its own with only its loopback up, iptables dropping that share of the UDP packets on it
# (netem is not in every kernel; the statistic match is), and bench_dds_mpc_loss (a qtraj-server
# and one MPC session, one update every 0.2 s) run inside. Nothing leaves the namespace.
# Needs root (ip netns, iptables).
#
#   mpc_loss_sweep.sh BUILD_DIR|BENCH_EXE [--config CYCLONE_XML] [--losses "0 5 20 40"] [--dup PERCENT]
#                     [--updates N] [--timeout S] [--check]
#
# --config   the Cyclone configuration (default deploy/cyclonedds-loopback.xml)
# --dup      also duplicate this share of the packets (iptables TEE), on every row
# --check    exit 1 unless every row has answered == sent and 0 replies duplicated to the user,
#            and the drops really happened (not a timing assertion: the latencies are figures)
# Columns: updates sent, answered within the timeout, missed (timed out), replies the user got
# twice, late duplicates the client dropped, latency send to reply, updates later than the 0.2 s
# period, and the namespace's UDP packets, those dropped and those duplicated (TEE).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ $# -ge 1 ] || { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
build="$1"; shift
config="$here/deploy/cyclonedds-loopback.xml"
losses="0 5 20 40" dup=0 updates=60 timeout=5 check=0
while [ $# -gt 0 ]; do
  case "$1" in
    --config) config="$(realpath "$2")"; shift 2 ;;
    --losses) losses="$2"; shift 2 ;;
    --dup) dup="$2"; shift 2 ;;
    --updates) updates="$2"; shift 2 ;;
    --timeout) timeout="$2"; shift 2 ;;
    --check) check=1; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
bench="$build/bench/bench_dds_mpc_loss"
[ -f "$build" ] && bench="$build"  # or the benchmark executable itself (CTest passes it)
[ -x "$bench" ] || { echo "no $bench (cmake --build $build --target bench_dds_mpc_loss)" >&2; exit 2; }
if [ "$(id -u)" != 0 ] || ! command -v iptables >/dev/null || ! ip netns list >/dev/null 2>&1; then
  echo "SKIP: needs root, ip netns and iptables (scripts/setup.sh installs iproute2 and iptables)"
  exit 77
fi

ns=""
cleanup() { [ -n "$ns" ] && ip netns del "$ns" 2>/dev/null || true; }
trap cleanup EXIT INT TERM

prob() { awk -v p="$1" 'BEGIN { printf "%.4f", p / 100 }'; }

printf 'Cyclone configuration: %s; %s updates every 0.2 s per row, reply timeout %s s%s\n' \
  "${config#"$here"/}" "$updates" "$timeout" "$( [ "$dup" != 0 ] && echo ", $dup % duplication")"
printf '%6s %6s %9s %7s %9s %9s %9s %9s %9s %11s %9s %8s %7s\n' loss sent answered missed "dup user" \
  "dup drop" "p50 ms" "p99 ms" "max ms" "late >0.2 s" "udp pkts" dropped teed
status=0
for loss in $losses; do
  ns="qtraj-loss-$$-$loss"
  ip netns add "$ns"
  ip netns exec "$ns" ip link set lo up
  if [ "$loss" != 0 ]; then
    ip netns exec "$ns" iptables -A INPUT -i lo -p udp -m statistic --mode random \
      --probability "$(prob "$loss")" -j DROP
  fi
  ip netns exec "$ns" iptables -A INPUT -i lo -p udp -j ACCEPT  # counts what got through
  if [ "$dup" != 0 ]; then
    ip netns exec "$ns" iptables -t mangle -A PREROUTING -i lo -p udp -m statistic --mode random \
      --probability "$(prob "$dup")" -j TEE --gateway 127.0.0.1
  fi
  out="$(ip netns exec "$ns" env CYCLONEDDS_URI="file://$config" \
    "$bench" --updates "$updates" --timeout "$timeout" 2>/dev/null | tail -1)" || true
  # Packet counters: the loss and duplication really applied.
  counts="$(ip netns exec "$ns" iptables -L INPUT -v -n -x | awk '$3 == "DROP" {d += $1} $3 == "ACCEPT" {a += $1} END {printf "%d %d", d, a}')"
  teed="$(ip netns exec "$ns" iptables -t mangle -L PREROUTING -v -n -x | awk '$3 == "TEE" {t += $1} END {printf "%d", t}')"
  read -r dropped accepted <<<"$counts"
  ip netns del "$ns"
  ns=""
  declare -A f=()
  for kv in $out; do f[${kv%%=*}]="${kv#*=}"; done
  if [ -z "${f[sent]:-}" ]; then
    printf '%5s%% the benchmark failed\n' "$loss"
    status=1
    continue
  fi
  printf '%5s%% %6s %9s %7s %9s %9s %9s %9s %9s %11s %9s %8s %7s\n' "$loss" "${f[sent]}" "${f[answered]}" \
    "${f[missed]}" "${f[dup_user]}" "${f[dup_dropped]}" "${f[p50_ms]}" "${f[p99_ms]}" "${f[max_ms]}" "${f[late]}" \
    "$((dropped + accepted))" "$dropped" "$teed"
  if [ "$check" = 1 ] && { [ "${f[answered]}" != "${f[sent]}" ] || [ "${f[dup_user]}" != 0 ]; }; then
    echo "FAIL: at $loss % loss ${f[answered]} of ${f[sent]} answered, ${f[dup_user]} duplicated to the user" >&2
    status=1
  fi
  if [ "$check" = 1 ] && [ "$loss" != 0 ] && [ "$dropped" = 0 ]; then
    echo "FAIL: at $loss % loss no packet was dropped: the loss was not applied" >&2
    status=1
  fi
  unset f
done
exit $status
