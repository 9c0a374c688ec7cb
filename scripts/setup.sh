#!/usr/bin/env bash
# Installs what is missing (Debian 12, as root), then configures and builds qtraj in build/.
# Used by the README's two commands and by CI. Idempotent.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
packages=(build-essential cmake pkg-config libeigen3-dev coinor-libipopt-dev libsundials-dev
  cyclonedds-dev cyclonedds-tools libcycloneddsidl0 libgtest-dev libgmock-dev libbenchmark-dev
  nlohmann-json3-dev libcli11-dev liburdfdom-dev liborocos-kdl-dev
  libddsc0debian openssl iproute2 iptables libxml2-utils python3 python3-matplotlib procps
  libfastrtps-dev libfastcdr-dev fastddsgen clang libclang-rt-14-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "qtraj setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${missing[@]}"
fi
# scripts/run-sanitized-tests.sh: the packages only (it builds build-asan/ itself).
[ "${QTRAJ_SETUP_PACKAGES_ONLY:-}" = 1 ] && exit 0
build="${QTRAJ_BUILD_DIR:-$here/build}"
werror=OFF
[ "${CI:-}" = "true" ] && werror=ON
launcher=()
# ccache when present (developers' machines): worktrees of one repository share objects.
if command -v ccache >/dev/null 2>&1; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$(dirname "$here")}"
fi
cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release -DQTRAJ_WERROR="$werror" "${launcher[@]}" >/dev/null
cmake --build "$build" -j"$(nproc)"
