#!/usr/bin/env bash
# Runs each libFuzzer target for a fixed time from the committed seeds and the crash
# regressions (a scratch copy: the committed corpus is never modified). Exit status non-zero
# if any target finds a crash, a sanitizer report, a leak, a timeout or an out-of-memory;
# the input that did it is saved under $OUT/artifacts/ (add it to tests/fuzz/regressions/).
# Usage: tests/fuzz/run_fuzzers.sh BUILD_DIR SECONDS_PER_TARGET [OUT]
# FUZZ_SEED (default 1) fixes libFuzzer's random seed so a CI run can be repeated; set it to 0
# for a fresh random seed each run (longer local campaigns).
set -euo pipefail
build=$1 seconds=$2 out=${3:-$build/fuzz-run}
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$out" && mkdir -p "$out/artifacts"
status=0
for target in scene exr; do
  corpus=$out/corpus-$target
  mkdir -p "$corpus"
  cp "$here/seeds/$target"/* "$here/regressions/$target"/* "$corpus"/ 2>/dev/null || true
  dict=()
  [ -f "$here/$target.dict" ] && dict=(-dict="$here/$target.dict")
  echo "fuzzing $target for ${seconds} s"
  if ! ASAN_OPTIONS=detect_leaks=1 "$build/tests/fuzz/${target}_fuzzer" "${dict[@]}" -max_total_time="$seconds" \
      -seed="${FUZZ_SEED:-1}" -timeout=10 -rss_limit_mb=3072 -print_final_stats=1 -artifact_prefix="$out/artifacts/$target-" "$corpus" \
      > "$out/$target.log" 2>&1; then
    echo "$target: FAILED (see $out/$target.log; the input is in $out/artifacts/)"
    tail -40 "$out/$target.log"
    status=1
  else
    grep -E "stat::number_of_executed_units|stat::peak_rss_mb|cov:" "$out/$target.log" | tail -3 || true
  fi
done
exit $status
