#!/usr/bin/env bash
# Installs the build and test dependencies from Debian 12's archive, only those that are missing.
# Usage (as root): deploy/install-deps.sh [--with-peers]
#   --with-peers also installs the comparison peers of the benchmarks (Open3D 0.16, matplotlib, COLMAP 3.8).
set -euo pipefail
PKGS=(
  build-essential cmake ninja-build pkg-config git curl ca-certificates python3
  libeigen3-dev libopencv-dev libceres-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libsqlite3-dev libdraco-dev libzstd-dev libxxhash-dev libabsl-dev libpng-dev libjpeg62-turbo-dev
  libdeflate-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev libssl-dev
  # The HTTP gateway's server (server/http: Boost.Beast + Asio, header-only); cpp-httplib is
  # only the tests' HTTP client now.
  libboost1.74-dev libcpp-httplib-dev
  # The Python example client and its test (client/python), the viewer's browser test
  # (server/api/viewer/browser_test.py: headless Chromium driven by playwright-core from npm).
  python3-grpcio python3-protobuf python3-xxhash chromium
  # deploy/deploy_test.py parses the Kubernetes, KEDA and compose YAML files.
  python3-yaml
  # tests/run_all.sh's fuzz stage: clang with libFuzzer and the sanitizer runtimes.
  clang libclang-rt-14-dev
)
# npm fetches the pinned three.js at configure time (server/api/viewer) and playwright-core for
# the browser test; the machine image may bring its own Node.js with npm, else Debian's.
if ! command -v npm >/dev/null 2>&1; then
  PKGS+=(npm)
fi
if [[ "${1:-}" == "--with-peers" ]]; then
  PKGS+=(python3-open3d python3-numpy python3-matplotlib colmap)  # colmap: tests/bench/colmap_baseline.py
fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "installing: ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
