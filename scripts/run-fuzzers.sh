#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz in build-fuzz/ (clang, -fsanitize=fuzzer,address,
# undefined; QTRAJ_FUZZ=ON builds nothing else) and runs each for a bounded time over its corpus.
#
#   scripts/run-fuzzers.sh [seconds-per-target]   default 60; CI
#   scripts/run-fuzzers.sh --merge                minimise tests/fuzz/corpus/<target>/ with what
#                                                 the runs found (build-fuzz/corpus/<target>/)
#
# The repository's corpus (tests/fuzz/corpus/<target>/) is read, never written: new inputs go to
# build-fuzz/corpus/<target>/. A crash, leak, sanitizer report, timeout (10 s per input) or
# out-of-memory stops the target; its input is saved in build-fuzz/artifacts/<target>/ and the
# script exits nonzero after the other targets ran. Replay an input with
#   build-fuzz/tests/fuzz/fuzz_<target> <file>
# Environment: QTRAJ_FUZZ_TARGETS ("task request"), QTRAJ_FUZZ_JOBS (build jobs, 2),
# QTRAJ_FUZZ_BUILD_DIR (build-fuzz).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${QTRAJ_FUZZ_BUILD_DIR:-$here/build-fuzz}"
targets=(${QTRAJ_FUZZ_TARGETS:-task request})
merge=0
seconds=60
case "${1:-}" in
  --merge) merge=1 ;;
  "") ;;
  *[!0-9]*) echo "usage: $0 [seconds-per-target | --merge]" >&2; exit 2 ;;
  *) seconds="$1" ;;
esac

for tool in clang clang++; do
  command -v "$tool" >/dev/null || { echo "run-fuzzers: $tool not found (scripts/setup.sh installs clang)" >&2; exit 2; }
done
launcher=()
if command -v ccache >/dev/null 2>&1; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$(dirname "$here")}"
  export CCACHE_NOHASHDIR=1  # -g: without it a fresh clone (CI) would hit nothing in the cache
fi
# Assertions on (Eigen's index checks are findings too), optimised enough to run fast.
cmake -S "$here" -B "$build" -DQTRAJ_FUZZ=ON -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
  -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g" "${launcher[@]}" >/dev/null
cmake --build "$build" -j"${QTRAJ_FUZZ_JOBS:-2}" --target $(printf 'fuzz_%s ' "${targets[@]}") >/dev/null

export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:allocator_may_return_null=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
failed=()
for t in "${targets[@]}"; do
  exe="$build/tests/fuzz/fuzz_$t"
  seeds="$here/tests/fuzz/corpus/$t"
  grown="$build/corpus/$t"
  artifacts="$build/artifacts/$t"
  dict="$here/tests/fuzz/$t.dict"
  mkdir -p "$grown" "$artifacts"
  dict_opt=()
  [ -f "$dict" ] && dict_opt=(-dict="$dict")
  log="$build/fuzz-$t.log"
  if [ "$merge" = 1 ]; then
    # The seeds (tests/fuzz/make_seeds.py, seed-*) and the fewest other inputs that cover every
    # edge both folders cover (edges, not hit counts: a few hundred files, not thousands)
    # replace the repository's corpus.
    fresh="$build/merged/$t"
    rm -rf "$fresh" && mkdir -p "$fresh"
    cp "$seeds"/seed-* "$fresh"/
    "$exe" -merge=1 -use_counters=0 -max_len=8192 "$fresh" "$seeds" "$grown" >"$log" 2>&1 ||
      { echo "run-fuzzers: merge of $t failed, see $log" >&2; exit 1; }
    rm -f "$seeds"/* && cp "$fresh"/* "$seeds"/
    echo "fuzz_$t: corpus merged into $seeds: $(ls "$seeds" | wc -l) files, $(( $(du -sb "$seeds" | cut -f1) / 1024 )) KiB"
    continue
  fi
  rm -f "$artifacts"/*  # this run's findings only
  seed_opt=()  # QTRAJ_FUZZ_SEED: a fixed libFuzzer seed (CI: the same run each time)
  [ -n "${QTRAJ_FUZZ_SEED:-}" ] && seed_opt=(-seed="$QTRAJ_FUZZ_SEED")
  set +e
  "$exe" "$grown" "$seeds" "${dict_opt[@]}" "${seed_opt[@]}" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -max_len=8192 -print_final_stats=1 -artifact_prefix="$artifacts/" >"$log" 2>&1
  rc=$?
  set -e
  # Figures: executions, executions per second, edges covered, inputs in the corpus.
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | tail -1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  corp=$(sed -n 's/.* corp: \([0-9]*\/[0-9a-zA-Z]*\).*/\1/p' <<<"$last")
  echo "fuzz_$t: ${seconds}s, ${runs:-?} executions, ${rate:-?} exec/s, cov ${cov:-?} edges, ft ${ft:-?}," \
       "corpus ${corp:-?} (seeds $(ls "$seeds" | wc -l), grown $(ls "$grown" | wc -l)); log $log"
  if [ "$rc" -ne 0 ]; then
    failed+=("$t")
    echo "fuzz_$t: FAILED (exit $rc):" >&2
    grep -E 'ERROR: (libFuzzer|AddressSanitizer|LeakSanitizer)|runtime error:|==[0-9]+== *ERROR|Test unit written to|uncaught exception|threw' "$log" | head -20 >&2 || true
    ls -1 "$artifacts" | sed "s|^|  saved: $artifacts/|" >&2
  fi
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "run-fuzzers: findings in ${failed[*]}" >&2
  exit 1
fi
