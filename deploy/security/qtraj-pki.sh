#!/usr/bin/env bash
# DDS Security material for qtraj with openssl: a fleet CA, identities, signed governance and
# permissions for Cyclone DDS 0.10's builtin plugins (deploy/security/README.md).
#
#   qtraj-pki.sh init DIR [--days N] [--domains MIN-MAX]   CA + governance (once per fleet operator)
#   qtraj-pki.sh server DIR NAME --domain N [--domain M ...] [--days N]
#                       [--partition P ...] [--default-partition]
#   qtraj-pki.sh client DIR NAME --domain N [--domain M ...] [--days N] [--partition P ...]
#                                      a vehicle or a ground station: key, certificate, permissions
#   qtraj-pki.sh show DIR                the identities, their domains, partitions and expiry
#
# --partition P limits the grant's topics to DDS partition P (repeat for several): a vehicle of
# fleet A gets --partition fleet_a and can then neither read nor write qtraj's topics outside it;
# the server gets every partition it serves (qtraj-server --partitions), and --default-partition
# if it serves the default partition too. Without --partition: the default partition only.
#
# DIR/ca/ca.pem               the CA certificate: identity CA and permissions CA of every participant
# DIR/ca/ca.key               the CA's private key: keep it offline, it is needed only to add members
# DIR/governance.p7s          the domain rules, signed by the CA (the same file on every participant)
# DIR/identities/NAME/        key.pem, cert.pem, permissions.xml, permissions.p7s of one participant
#
# Adding a vehicle is one `client` call; the server needs no change and no restart: it checks the
# vehicle's certificate and signed permissions against ca.pem at the handshake.
set -euo pipefail

die() { echo "qtraj-pki: $*" >&2; exit 2; }
usage() { sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }

# The subject of an identity: openssl form and the DDS Security permissions form.
subject_openssl() { echo "/C=XX/O=qtraj/OU=$1/CN=$2"; }
subject_dds() { echo "CN=$2,OU=$1,O=qtraj,C=XX"; }

iso_utc() { date -u -d "$1" +%Y-%m-%dT%H:%M:%S; }

sign_smime() {  # sign_smime DIR IN OUT: S/MIME (text/plain, detached) as DDS Security expects
  openssl smime -sign -text -in "$2" -out "$3" -signer "$1/ca/ca.pem" -inkey "$1/ca/ca.key"
}

check_name() {
  [[ "$1" =~ ^[A-Za-z0-9][A-Za-z0-9._-]{0,62}$ ]] || die "name '$1': letters, digits, . _ - only (at most 63)"
}

cmd_init() {
  local dir="$1"; shift
  local days=3650 domains="0-230"
  while [ $# -gt 0 ]; do
    case "$1" in
      --days) days="$2"; shift 2 ;;
      --domains) domains="$2"; shift 2 ;;
      *) die "init: unknown option $1" ;;
    esac
  done
  [[ "$domains" =~ ^([0-9]+)-([0-9]+)$ ]] || die "--domains MIN-MAX"
  local dmin="${BASH_REMATCH[1]}" dmax="${BASH_REMATCH[2]}"
  [ -e "$dir/ca/ca.key" ] && die "$dir already holds a CA (remove it to start over)"
  mkdir -p "$dir/ca" "$dir/identities"
  chmod 700 "$dir/ca"
  (umask 077; openssl ecparam -name prime256v1 -genkey -noout -out "$dir/ca/ca.key")
  openssl req -x509 -new -sha256 -key "$dir/ca/ca.key" -days "$days" -out "$dir/ca/ca.pem" \
    -subj "/C=XX/O=qtraj/CN=qtraj fleet CA" \
    -addext "basicConstraints=critical,CA:true" -addext "keyUsage=critical,digitalSignature,keyCertSign,cRLSign" 2>/dev/null
  # Domain rules: no unauthenticated participant, join access control, discovery and liveliness
  # encrypted; every qtraj topic with read and write access control and its data encrypted
  # (tasks and trajectories are private); any other topic denied unless a grant names it.
  cat > "$dir/governance.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range><min>$dmin</min><max>$dmax</max></id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>rt/qtraj/*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
  sign_smime "$dir" "$dir/governance.xml" "$dir/governance.p7s"
  echo "qtraj-pki: CA and governance in $dir (domains $dmin-$dmax); keep $dir/ca/ca.key offline"
}

# The topics each role writes and reads (server/service.cpp, client/qtraj_client.cpp).
server_publish=(plan_feedback plan_reply mpc_reply server_status)
server_subscribe=(plan_request plan_cancel mpc_open mpc_request)

topic_list() {
  local t
  for t in "$@"; do echo "            <topic>rt/qtraj/$t</topic>"; done
}

# <partitions> of a publish or subscribe rule: the names given, "" (an empty element) for the
# default partition; nothing at all (the default partition only) when none is given.
partition_list() {
  [ $# -gt 0 ] || return 0
  local p
  echo "          <partitions>"
  for p in "$@"; do echo "            <partition>$p</partition>"; done
  echo "          </partitions>"
}

cmd_identity() {
  local role="$1" dir="$2" name="$3"; shift 3
  local days=365 domains=() partitions=() default_partition=no
  while [ $# -gt 0 ]; do
    case "$1" in
      --domain) [[ "${2:-}" =~ ^[0-9]+$ ]] || die "--domain N"; domains+=("$2"); shift 2 ;;
      --days) days="$2"; shift 2 ;;
      --partition) check_name "${2:-}"; partitions+=("$2"); shift 2 ;;
      --default-partition)
        [ "$role" = server ] || die "--default-partition: for a server (a client uses one partition)"
        default_partition=yes; shift ;;
      *) die "$role: unknown option $1" ;;
    esac
  done
  check_name "$name"
  if [ "$default_partition" = yes ]; then
    [ ${#partitions[@]} -gt 0 ] || die "--default-partition: only with --partition (without, the grant is the default partition's)"
    partitions+=("")
  fi
  [ -e "$dir/ca/ca.key" ] || die "$dir has no CA (run: $0 init $dir)"
  [ ${#domains[@]} -gt 0 ] || die "$role $name: give the domain(s) it may join (--domain N)"
  local id="$dir/identities/$name"
  [ -e "$id/key.pem" ] && die "identity $name exists in $dir"
  mkdir -p "$id"
  (umask 077; openssl ecparam -name prime256v1 -genkey -noout -out "$id/key.pem")
  openssl req -new -sha256 -key "$id/key.pem" -subj "$(subject_openssl "$role" "$name")" -out "$id/cert.csr"
  local serial
  serial="0x$(openssl rand -hex 16)"
  openssl x509 -req -sha256 -in "$id/cert.csr" -CA "$dir/ca/ca.pem" -CAkey "$dir/ca/ca.key" \
    -set_serial "$serial" -days "$days" -out "$id/cert.pem" 2>/dev/null
  rm -f "$id/cert.csr"

  local pub sub
  if [ "$role" = server ]; then
    pub=("${server_publish[@]}"); sub=("${server_subscribe[@]}")
  else
    pub=("${server_subscribe[@]}"); sub=("${server_publish[@]}")
  fi
  local ids="" d
  for d in "${domains[@]}"; do ids+="<id>$d</id>"; done
  cat > "$id/permissions.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$name">
      <subject_name>$(subject_dds "$role" "$name")</subject_name>
      <validity>
        <not_before>$(iso_utc "-1 hour")</not_before>
        <not_after>$(iso_utc "+$days days")</not_after>
      </validity>
      <allow_rule>
        <domains>$ids</domains>
        <publish>
          <topics>
$(topic_list "${pub[@]}")
          </topics>
$(partition_list ${partitions[@]+"${partitions[@]}"})
        </publish>
        <subscribe>
          <topics>
$(topic_list "${sub[@]}")
          </topics>
$(partition_list ${partitions[@]+"${partitions[@]}"})
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  sign_smime "$dir" "$id/permissions.xml" "$id/permissions.p7s"
  local where="" p
  for p in ${partitions[@]+"${partitions[@]}"}; do where+="${where:+ }${p:-(default)}"; done
  where="${where:+partitions $where}"
  where="${where:-default partition}"
  echo "qtraj-pki: $role $name (domains ${domains[*]}, $where, $days days) in $id"
}

cmd_show() {
  local dir="$1" id
  for id in "$dir"/identities/*/; do
    [ -e "$id/cert.pem" ] || continue
    local parts
    parts="$(sed -n '/<publish>/,/<\/publish>/s:.*<partition>\(.*\)</partition>.*:\1:p' "$id/permissions.xml" |
      sed 's:^$:(default):' | paste -sd, -)"
    printf '%-24s %-40s domains %-12s partitions %-20s until %s\n' "$(basename "$id")" \
      "$(openssl x509 -in "$id/cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')" \
      "$(sed -n 's:.*<domains>\(.*\)</domains>.*:\1:p' "$id/permissions.xml" | sed 's:</id><id>:,:g; s:</\?id>::g')" \
      "${parts:-(default)}" \
      "$(openssl x509 -in "$id/cert.pem" -noout -enddate | sed 's/^notAfter=//')"
  done
}

[ $# -ge 2 ] || usage
command -v openssl >/dev/null || die "openssl is missing (apt-get install openssl)"
cmd="$1"; shift
case "$cmd" in
  init) cmd_init "$@" ;;
  server|client) [ $# -ge 2 ] || usage; cmd_identity "$cmd" "$@" ;;
  show) cmd_show "$1" ;;
  *) usage ;;
esac
