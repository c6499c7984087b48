#!/usr/bin/env bash
# The whole test suite from a fresh Debian 12 machine, as root: installs what is missing, builds
# (Release, Ninja, into build/) and runs every test with ctest. This is what .ci/run calls.
#   bash tests/run_all.sh            # everything
#   BUILD_DIR=build-asan CMAKE_ARGS="-DRGBD_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug" bash tests/run_all.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-}
cmake --build "$BUILD_DIR" -j "$JOBS"
cd "$BUILD_DIR"
ctest --output-on-failure -j "$JOBS" --timeout 900
