#!/usr/bin/env bash
# deploy/fastdds-profile.xml against the contract: well-formed; loopback-only transport (no
# builtin transports, whitelist 127.0.0.1 only, no multicast locator); for every topic named in
# idl/qtraj_dds.hpp a topic, data_writer and data_reader profile whose reliability, history,
# depth and durability are the ones idl/qtraj_dds.cpp sets for that topic's kind in
# server/service.cpp (request/reply, feedback, status).
#
#   fastdds_profile_test.sh SOURCE_DIR
set -euo pipefail
src="$1"
xml="$src/deploy/fastdds-profile.xml"
x() { xmllint --xpath "$1" "$xml" 2>/dev/null || true; }
fail=0
err() { echo "FAIL: $*" >&2; fail=1; }

xmllint --noout "$xml" || { echo "FAIL: $xml is not well-formed XML" >&2; exit 1; }
# xmllint's XPath needs the default namespace bound: strip it into a copy.
tmp="$(mktemp)"
trap 'rm -f "$tmp"' EXIT
sed 's/ xmlns="[^"]*"//' "$xml" >"$tmp"
xml="$tmp"

[ "$(x 'string(//participant/rtps/useBuiltinTransports)')" = false ] || err "builtin transports not disabled"
addrs="$(x '//transport_descriptor/interfaceWhiteList/address/text()')"
[ "$addrs" = 127.0.0.1 ] || err "interface whitelist is '$addrs', not 127.0.0.1 only"
[ "$(x 'count(//*[contains(local-name(), "ulticast")])')" = 0 ] || err "a multicast locator list is set"
for a in $(x '//locator/udpv4/address/text()'); do
  [ "$a" = 127.0.0.1 ] || err "locator address $a is not 127.0.0.1"
done

# The expected QoS of each kind, from idl/qtraj_dds.cpp.
cpp="$src/idl/qtraj_dds.cpp"
expect() {  # expect FUNCTION -> "HISTORY DEPTH DURABILITY"
  local body
  body="$(sed -n "/^void $1(/,/^}/p" "$cpp")"
  local hist depth dur
  hist="$(grep -o 'DDS_HISTORY_KEEP_[A-Z]*' <<<"$body" | sed 's/DDS_HISTORY_//')"
  depth="$(grep -o 'DDS_HISTORY_KEEP_[A-Z]*, *[0-9]*' <<<"$body" | grep -o '[0-9]*$')"
  dur="$(grep -o 'DDS_DURABILITY_[A-Z_]*' <<<"$body" | sed 's/DDS_DURABILITY_//')"
  grep -q DDS_RELIABILITY_RELIABLE <<<"$body" || { echo "BEST_EFFORT"; return; }
  [ "$hist" = KEEP_ALL ] && depth=-
  echo "$hist $depth $dur"
}
declare -A want=(
  [kRequestReply]="$(expect set_request_reply_qos)"
  [kFeedback]="$(expect set_feedback_qos)"
  [kStatus]="$(expect set_status_qos)"
)
# Topic constant -> kind, from the server's entity creation; constant -> name, from the header.
hpp="$src/idl/qtraj_dds.hpp"
printf '%-24s %-14s %-34s %s\n' topic kind "expected (history depth durability)" profile
checked=0
while read -r member kind; do
  checked=$((checked + 1))
  name="$(grep -o "$member = make(&[a-zA-Z_]*, t::k[A-Za-z]*)" "$cpp" | grep -o 't::k[A-Za-z]*' | sed 's/t:://')"
  topic="$(sed -n "s/.*$name = \"\([^\"]*\)\".*/\1/p" "$hpp")"
  [ -n "$topic" ] || { err "no topic name for $member"; continue; }
  w="${want[$kind]}"
  for role in topic data_writer data_reader; do
    p="//$role[@profile_name='$topic']"
    [ "$(x "count($p)")" = 1 ] || { err "$topic: no $role profile"; continue; }
    hist="$(x "string($p//historyQos/kind)")"
    depth="$(x "string($p//historyQos/depth)")"
    [ "$hist" = KEEP_ALL ] && depth=-
    got="$hist ${depth:-1}"
    if [ "$role" != topic ]; then
      [ "$(x "string($p/qos/reliability/kind)")" = RELIABLE ] || err "$topic $role: not RELIABLE"
      got="$got $(x "string($p/qos/durability/kind)")"
    else
      got="$got ${w##* }"
    fi
    [ "$got" = "$w" ] || err "$topic $role: $got, the code sets $w"
  done
  printf '%-24s %-14s %-34s %s\n' "$topic" "$kind" "$w" "$( [ $fail = 0 ] && echo ok || echo checked)"
done < <(grep -o '[a-z_]*_\(reader\|writer\) = make_\(reader\|writer\)([a-z]*, topics->[a-z_]*.get(), QosKind::k[A-Za-z]*' \
           "$src/server/service.cpp" | sed 's/.*topics->\([a-z_]*\)\.get(), QosKind::\(k[A-Za-z]*\)/\1 \2/' | sort -u)
n="$(grep -c ' = make(&' "$cpp")"
[ "$n" = 8 ] || err "the contract has $n topics; this test and the profile know 8"
[ "$checked" = 8 ] || err "found $checked topics with their QoS kind in server/service.cpp, not 8"
[ $fail = 0 ] && echo PASS
exit $fail
