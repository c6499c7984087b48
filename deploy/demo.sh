#!/usr/bin/env bash
# The main job end to end on the bundled sample, from a fresh Debian 12 machine, as root:
# installs what is missing, builds, starts rgbd-server with one local worker on loopback, uploads
# the TUM fr1/rpy sample with `rgbd upload`, waits for the job, fetches the artifacts and prints
# the ATE of the returned trajectory against the ground truth.
#   bash deploy/demo.sh [DATASET] [OUT_DIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
DATASET=${1:-$ROOT/../shared/data/tum/rgbd_dataset_freiburg1_rpy}
OUT=${2:-$ROOT/out/demo}
cd "$ROOT"
bash deploy/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$(nproc)" --target rgbd rgbd-server rgbd-worker
BIN=$ROOT/build/bin

WORK=$(mktemp -d)
SERVER_PID=
cleanup() { [ -n "$SERVER_PID" ] && kill "$SERVER_PID" 2>/dev/null && wait "$SERVER_PID" 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT
"$BIN/rgbd-server" --data "$WORK/data" --listen 127.0.0.1:0 --http 127.0.0.1:0 --workers 1 >"$WORK/server.out" 2>"$WORK/server.log" &
SERVER_PID=$!
for _ in $(seq 1 100); do grep -q '^listening grpc=' "$WORK/server.out" && break; sleep 0.1; done
LINE=$(grep -m1 '^listening grpc=' "$WORK/server.out") || { echo "server did not start:"; cat "$WORK/server.log"; exit 1; }
echo "$LINE"
export RGBD_SERVER=$(echo "$LINE" | sed -E 's/^listening grpc=([^ ]+).*/\1/')
export RGBD_TOKEN=$("$BIN/rgbd-server" token create --data "$WORK/data" --name demo --role client)

JOB=$("$BIN/rgbd" upload "$DATASET" --name demo --json | sed -E 's/.*"job": *"([^"]+)".*/\1/')
echo "job $JOB"
"$BIN/rgbd" watch "$JOB"
rm -rf "$OUT" && mkdir -p "$OUT"
"$BIN/rgbd" fetch "$JOB" --out "$OUT"
ls -l "$OUT"
echo "ATE of $OUT/trajectory.txt against $DATASET/groundtruth.txt:"
"$BIN/rgbd" eval --gt "$DATASET/groundtruth.txt" --est "$OUT/trajectory.txt"
