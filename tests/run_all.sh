#!/usr/bin/env bash
# The whole test suite from a fresh Debian 12 machine, as root: installs what is missing, then
# three stages (this is what .ci/run calls):
#   1. Release build into build/ and every test with ctest.
#   2. AddressSanitizer + UBSan: a Debug build (at -O1, cmake/rgbd.cmake) with -DRGBD_SANITIZE=ON into
#      build-asan/ of the unit tests (the tests without a label; one excluded, see SANITIZE_EXCLUDE)
#      and of the server's integration tests (SANITIZE_INTEGRATION), run with ctest.
#      (Ceres's covariance used to report a bad-free here: Eigen's allocator mismatch under ASan,
#      fixed in cmake/rgbd.cmake, EIGEN_MALLOC_ALREADY_ALIGNED.)
#   3. Fuzzing: a clang build of the libFuzzer targets into build-fuzz/ (server/fuzz/CMakeLists.txt),
#      each run FUZZ_SECONDS (default 20) on its committed corpus (server/fuzz/run_fuzzers.sh);
#      FUZZ_NAMES picks them.
# Environment: BUILD_DIR, ASAN_BUILD_DIR, FUZZ_BUILD_DIR (build folders), JOBS, CMAKE_ARGS (stage 1),
# FUZZ_SECONDS, STAGES (default "release sanitize fuzz"; e.g. STAGES=release runs stage 1 only).
#   bash tests/run_all.sh
#   BUILD_DIR=build-asan CMAKE_ARGS="-DRGBD_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug" STAGES=release bash tests/run_all.sh
# Measured stage costs (CPU time, 2-core VM): docs/operations.md, "CI".
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
BUILD_DIR=${BUILD_DIR:-build}
ASAN_BUILD_DIR=${ASAN_BUILD_DIR:-build-asan}
FUZZ_BUILD_DIR=${FUZZ_BUILD_DIR:-build-fuzz}
JOBS=${JOBS:-$(nproc)}
FUZZ_SECONDS=${FUZZ_SECONDS:-20}
STAGES=${STAGES:-release sanitize fuzz}

# The pinned three.js the viewer embeds is fetched once (stage 1) and reused by the other builds.
reuse_three() {
  local tgz
  for tgz in "$BUILD_DIR"/_deps/npm/three-*.tgz; do
    if [ -f "$tgz" ]; then export RGBD_THREE_TGZ="$PWD/$tgz"; fi
  done
}

# Unit tests under the sanitizers. Excluded, for a reason outside this stage's reach:
#   worker/pipeline/pipeline_test: the whole pipeline on TUM frames; under ASan it runs past its
#     300 s timeout (it passes in stage 1, Release). Its stages' own tests run here.
# (At -O0 five more tests and one case were left out for time; at -O1 they take 24-77 s each and
# run, and depth_refinement_test found a read of frame -1 here the first time it ran.)
SANITIZE_LABELS_OUT='integration|e2e|python|browser|deploy'
# The integration tests that also run under the sanitizers: the real rgbd-server (ASan build) on
# loopback with the hostile-input, auth, limit, crash and restart tests, the HTTP gateway's
# hostile-client test (server_http_test), and the CLI against it.
# The ones that run whole reconstructions in a worker (client_worker, e2e_*, live) stay in stage 1:
# the pipeline in a Debug ASan build takes many minutes a job.
SANITIZE_INTEGRATION='^tests/integration/(server_capture_test|server_jobs_test|server_restart_test|client_upload_test|client_cli_test|server_trust_test|server_crash_test|server_ops_test|server_lifecycle_test|client_delete_test|server_http_test|server_inputs_test|client_inputs_test)$'
SANITIZE_EXCLUDE='^worker/pipeline/pipeline_test$'

# The fuzzers of the CI stage: every target. (calibration_fuzzer was left out while the reader was
# cv::FileStorage, whose YAML parser never returned on two inputs it found, kept in
# server/fuzz/findings/calibration; the reader is now common/dataset/document.h.)
FUZZ_NAMES=${FUZZ_NAMES:-proto_request http_request byte_ranges calibration dataset_lists dataset_layouts color_decode codec}

stage_release() {
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-}
  cmake --build "$BUILD_DIR" -j "$JOBS"
  ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS" --timeout 900
}

stage_sanitize() {
  reuse_three
  cmake -S . -B "$ASAN_BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DRGBD_SANITIZE=ON \
    -DRGBD_BUILD_BENCHMARKS=OFF
  # Only the test binaries this stage runs (ctest -N lists them; a test's target is its name).
  local targets
  targets=$( (ctest --test-dir "$ASAN_BUILD_DIR" -N -LE "$SANITIZE_LABELS_OUT" -E "$SANITIZE_EXCLUDE"
              ctest --test-dir "$ASAN_BUILD_DIR" -N -R "$SANITIZE_INTEGRATION") |
            sed -n 's/^ *Test *#[0-9]*: *//p' | xargs -n1 basename)
  # shellcheck disable=SC2086
  cmake --build "$ASAN_BUILD_DIR" -j "$JOBS" --target $targets
  ASAN_OPTIONS=abort_on_error=1:detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir "$ASAN_BUILD_DIR" --output-on-failure -j "$JOBS" --timeout 900 \
      -LE "$SANITIZE_LABELS_OUT" -E "$SANITIZE_EXCLUDE"
  ASAN_OPTIONS=abort_on_error=1:detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir "$ASAN_BUILD_DIR" --output-on-failure -j "$JOBS" --timeout 900 -R "$SANITIZE_INTEGRATION"
}

stage_fuzz() {
  reuse_three
  cmake -S . -B "$FUZZ_BUILD_DIR" -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
    -DCMAKE_BUILD_TYPE=RelWithDebInfo -DRGBD_BUILD_FUZZERS=ON -DRGBD_BUILD_TESTS=OFF \
    -DRGBD_BUILD_BENCHMARKS=OFF -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link,address,undefined"
  cmake --build "$FUZZ_BUILD_DIR" -j "$JOBS" --target proto_request_fuzzer http_request_fuzzer \
    byte_ranges_fuzzer calibration_fuzzer dataset_lists_fuzzer dataset_layouts_fuzzer color_decode_fuzzer codec_fuzzer
  sh server/fuzz/run_fuzzers.sh "$FUZZ_BUILD_DIR" "$FUZZ_SECONDS" $FUZZ_NAMES
}

for stage in $STAGES; do
  echo "=== stage: $stage ($(date -u +%H:%M:%S))"
  "stage_$stage"
done
