#!/bin/sh
# Runs every libFuzzer target for SECONDS on its committed seed corpus, from the repository root:
#   server/fuzz/run_fuzzers.sh BUILD_DIR [SECONDS] [NAME...]   (default 60 s, every fuzzer)
# Fuzzers and corpora: the service's (server/fuzz/corpus/NAME, or written from the text seeds
# server/fuzz/seeds/NAME.jsonl by seeds/write_seeds.py: byte_ranges), the Redwood / 7-Scenes readers
# (common/dataset/fuzz/corpus/dataset_layouts), the colour decoder
# (common/codec/fuzz/corpus/color_decode) and the depth decoders (codec_fuzzer,
# common/codec/fuzz/corpus/codec). New inputs go to a scratch corpus (the committed one
# stays as it is); a crash leaves its input as BUILD_DIR/fuzz/crash-* and makes the script exit
# non-zero. This is the bounded command the CI stage runs (tests/run_all.sh; build:
# server/fuzz/CMakeLists.txt).
set -u
build=${1:?usage: run_fuzzers.sh BUILD_DIR [SECONDS] [NAME...]}
seconds=${2:-60}
[ $# -ge 2 ] && shift 2 || shift $#
root=$(cd "$(dirname "$0")/../.." && pwd)
corpus_of() {
  case "$1" in
    dataset_layouts) echo "$root/common/dataset/fuzz/corpus/dataset_layouts" ;;
    color_decode) echo "$root/common/codec/fuzz/corpus/color_decode" ;;
    codec) echo "$root/common/codec/fuzz/corpus/codec" ;;
    *) echo "$root/server/fuzz/corpus/$1" ;;
  esac
}
names=${*:-proto_request http_request byte_ranges calibration dataset_lists dataset_layouts color_decode codec}
status=0
for name in $names; do
  bin="$build/fuzz/${name}_fuzzer"
  if [ ! -x "$bin" ]; then
    echo "missing $bin" >&2
    status=1
    continue
  fi
  scratch="$build/fuzz/corpus_$name"
  mkdir -p "$scratch"
  seeds=$(corpus_of "$name")
  # A fuzzer whose seeds are kept as text (server/fuzz/seeds/NAME.jsonl) gets its binary seed
  # corpus written here, so no binary file is committed for it.
  if [ -f "$root/server/fuzz/seeds/$name.jsonl" ]; then
    seeds="$build/fuzz/seeds_$name"
    python3 "$root/server/fuzz/seeds/write_seeds.py" "$name" "$root/server/fuzz/seeds/$name.jsonl" "$seeds" || status=1
  fi
  echo "== $name: ${seconds} s"
  if ! "$bin" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
      -artifact_prefix="$build/fuzz/" "$scratch" "$seeds" > "$build/fuzz/$name.log" 2>&1; then
    echo "FINDING in $name: see $build/fuzz/$name.log; its end:" >&2
    # The CI log is all a reader of a failed run gets: the report's stack and summary go there.
    grep -v -E "^#[0-9]+ +(NEW|REDUCE|pulse|INITED)" "$build/fuzz/$name.log" | tail -40 >&2
    status=1
  fi
  grep -E "stat::number_of_executed_units|stat::peak_rss_mb|cov:" "$build/fuzz/$name.log" | tail -3
done
exit $status
