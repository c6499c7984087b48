#!/bin/sh
# Runs every service fuzzer for SECONDS on its committed seed corpus (server/fuzz/corpus/NAME),
# from the repository root: server/fuzz/run_fuzzers.sh BUILD_DIR [SECONDS]   (default 60)
# New inputs go to a scratch corpus (the committed one stays as it is); a crash leaves its input
# as BUILD_DIR/fuzz/crash-* and makes the script exit non-zero. This is the bounded command a CI
# stage runs (build: server/fuzz/CMakeLists.txt).
set -u
build=${1:?usage: run_fuzzers.sh BUILD_DIR [SECONDS]}
seconds=${2:-60}
root=$(cd "$(dirname "$0")" && pwd)
status=0
for name in proto_request http_request calibration dataset_lists; do
  bin="$build/fuzz/${name}_fuzzer"
  if [ ! -x "$bin" ]; then
    echo "missing $bin" >&2
    status=1
    continue
  fi
  scratch="$build/fuzz/corpus_$name"
  mkdir -p "$scratch"
  echo "== $name: ${seconds} s"
  if ! "$bin" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
      -artifact_prefix="$build/fuzz/" "$scratch" "$root/corpus/$name" > "$build/fuzz/$name.log" 2>&1; then
    echo "FINDING in $name: see $build/fuzz/$name.log" >&2
    status=1
  fi
  grep -E "stat::number_of_executed_units|stat::peak_rss_mb|cov:" "$build/fuzz/$name.log" | tail -3
done
exit $status
