#!/usr/bin/env bash
# Builds the C++ client (CMake, against the system gRPC and protobuf) and runs
# its smoke test and example (CTest) against a real lfd-server started here on
# a free loopback port with a temporary store.
set -euo pipefail
cd "$(dirname "$0")"
HERE=$PWD
ROOT="$(cd ../.. && pwd)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
BUILD="${LFD_CPP_BUILD:-$CARGO_TARGET_DIR/cpp-client}"
# the workspace's binaries as the suite's build step makes them (-p alone would
# unify dependency features differently and rebuild them)
(cd "$ROOT" && cargo build --locked --workspace --bins)
SERVER_BIN="$CARGO_TARGET_DIR/debug/lfd-server"

echo "c++ client: cmake configure + build in $BUILD"
cmake -S "$HERE" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >"$BUILD.configure.log" 2>&1 \
  || { cat "$BUILD.configure.log" >&2; exit 1; }
cmake --build "$BUILD" -j2

WORK=$(mktemp -d "${TMPDIR:-/tmp}/lfd-cpp.XXXXXX")
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$SERVER_BIN" --listen "127.0.0.1:$PORT" --store "$WORK/skills.redb" >"$WORK/server.log" 2>&1 &
SERVER_PID=$!
cleanup() {
  kill "$SERVER_PID" 2>/dev/null || true
  wait "$SERVER_PID" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT
for _ in $(seq 1 300); do
  if ! kill -0 "$SERVER_PID" 2>/dev/null; then
    cat "$WORK/server.log" >&2; echo "c++ client: lfd-server exited" >&2; exit 1
  fi
  python3 -c 'import socket, sys; socket.create_connection(("127.0.0.1", int(sys.argv[1])), 0.2)' "$PORT" 2>/dev/null && break
  sleep 0.1
done
echo "c++ client: ctest against lfd-server on 127.0.0.1:$PORT"
LFD_SERVER="127.0.0.1:$PORT" ctest --test-dir "$BUILD" --output-on-failure
