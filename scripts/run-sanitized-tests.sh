#!/usr/bin/env bash
# The whole test suite under AddressSanitizer + UndefinedBehaviorSanitizer (issue 9): installs the
# packages (scripts/setup.sh), builds build-asan/ with -DQTRAJ_SANITIZE=ON (every program, the
# qtraj-server's qtraj-worker processes included), runs ctest there, and fails if any test fails
# or if any sanitizer report was written, by any process: reports go to files (log_path), so a
# child process whose exit status a test ignores (a worker, a server stopped by a signal) is
# caught too. UBSan, linked with ASan, writes to stderr whatever log_path says (GCC 12): its
# "runtime error:" lines are looked for in ctest's log and in the logs the tests keep (the
# servers' stderr, their workers' included). Leaks are checked (LeakSanitizer); scripts/sanitizer/lsan.supp suppresses leaks
# whose allocation stack lies entirely in third-party libraries, nothing of qtraj's.
#   QTRAJ_ASAN_BUILD_DIR   build folder (default build-asan/)
#   QTRAJ_ASAN_CTEST_ARGS  extra ctest arguments, e.g. "-R test_models" for a part of the suite
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
QTRAJ_SETUP_PACKAGES_ONLY=1 "$here/scripts/setup.sh"
build="${QTRAJ_ASAN_BUILD_DIR:-$here/build-asan}"
launcher=()
if command -v ccache >/dev/null 2>&1; then
  launcher=(-DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$(dirname "$here")}"
  # -g puts the compile directory in the debug info, so ccache would key on it and a fresh
  # clone (CI) would hit nothing: key without it (the debug info then names the first build's
  # folder, which only matters to a debugger).
  export CCACHE_NOHASHDIR=1
fi
# Benchmarks are built (a test uses one) but not run; warnings are not errors here: GCC's
# sanitizer instrumentation raises false -Wmaybe-uninitialized / -Wstringop-* (the normal build
# keeps -Werror in CI).
cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release -DQTRAJ_SANITIZE=ON -DQTRAJ_WERROR=OFF \
  -DCMAKE_C_COMPILER=gcc -DCMAKE_CXX_COMPILER=g++ "${launcher[@]}" >/dev/null
t0=$(date +%s)
cmake --build "$build" -j"$(nproc)"
t1=$(date +%s)

reports="$build/sanitizer-reports"
rm -rf "$reports"
mkdir -p "$reports"
find "$build" -name '*.log' ! -path '*/CMakeFiles/*' -delete  # last run's server logs
supp="$here/scripts/sanitizer"
common="log_path=$reports/report:log_exe_name=1:print_stacktrace=1:halt_on_error=1"
export ASAN_OPTIONS="$common:detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1:strict_init_order=1:detect_invalid_pointer_pairs=0"
export LSAN_OPTIONS="$common:suppressions=$supp/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="$common:suppressions=$supp/ubsan.supp"
export CYCLONEDDS_URI="file://$here/deploy/cyclonedds-loopback.xml"
# Sanitized code runs about 2-4x slower: tests that give a solve a time budget scale it by this
# (tests/dds/dds_test_util.hpp time_scale()); what they assert is unchanged.
export QTRAJ_TEST_TIME_SCALE="${QTRAJ_TEST_TIME_SCALE:-4}"
status=0
# shellcheck disable=SC2086
(cd "$build" && ctest --output-on-failure -j2 --timeout 1800 ${QTRAJ_ASAN_CTEST_ARGS:-}) || status=$?
t2=$(date +%s)
echo "qtraj sanitizers: build $((t1 - t0)) s, ctest $((t2 - t1)) s (ASan + UBSan, $(nproc) cores)"
shopt -s nullglob
found=("$reports"/report*)
while IFS= read -r f; do found+=("$f"); done < <(grep -rlI --include='*.log' -e 'runtime error:' \
  -e 'ERROR: AddressSanitizer' -e 'ERROR: LeakSanitizer' "$build" 2>/dev/null || true)
if [ ${#found[@]} -gt 0 ]; then
  echo "qtraj sanitizers: ${#found[@]} file(s) with sanitizer reports:" >&2
  for f in "${found[@]}"; do
    echo "==== $f" >&2
    head -c 20000 "$f" >&2
  done
  status=1
fi
[ "$status" -eq 0 ] && echo "qtraj sanitizers: clean"
exit "$status"
